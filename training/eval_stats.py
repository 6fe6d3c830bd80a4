"""Statistics and tables of a paired evaluation: episodes.csv, summary.json, summary.md.

Per density and method: the mean total path length (m), the sample standard deviation
(ddof = 1, as the paper), a 95 % confidence interval of the mean (Student t), the ratio to
Nearest's mean and the p-value of Welch's unequal-variance t-test against Nearest (the
paper's comparison; scipy). Because every method runs on the same worlds and starts, the
markdown table also gives the paired mean difference to Nearest and its paired t-test,
which is the stronger test for this design.

The paper's Table 3 (mean, std in m; truncated to 2 decimals as printed) is kept here so
that ``summary.md`` can put it beside ours for the ``paper`` profile.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Final

import numpy as np
from scipy import stats

from flightstack.core.errors import ConfigError

# Paper Table 3: method -> density -> (mean, std), metres.
PAPER_TABLE3: Final[dict[str, dict[str, tuple[float, float]]]] = {
    "random": {"low": (311.32, 35.92), "medium": (311.83, 48.10), "high": (320.51, 44.33)},
    "ig": {"low": (211.58, 25.47), "medium": (214.98, 24.68), "high": (210.27, 38.34)},
    "nearest": {"low": (128.33, 11.32), "medium": (123.14, 12.41), "high": (131.63, 9.97)},
    "hybrid75": {"low": (157.19, 15.92), "medium": (154.02, 12.76), "high": (165.12, 12.62)},
    "hybrid50": {"low": (148.86, 13.07), "medium": (147.83, 14.80), "high": (147.45, 14.83)},
    "hybrid25": {"low": (137.85, 11.90), "medium": (139.77, 11.48), "high": (142.05, 14.82)},
    "tare": {"low": (134.99, 11.13), "medium": (133.30, 9.84), "high": (135.29, 14.66)},
    "policy": {"low": (113.42, 8.74), "medium": (117.98, 6.98), "high": (119.02, 6.44)},
}
PAPER_LABELS: Final[dict[str, str]] = {
    "random": "Random",
    "nearest": "Nearest Frontier",
    "nearest_path": "Nearest by path (ours)",
    "ig": "Information Gain",
    "hybrid75": "Hybrid 75-25",
    "hybrid50": "Hybrid 50-50",
    "hybrid25": "Hybrid 25-75",
    "tare": "TARE Local",
    "omniscient": "Omniscient (reference)",
    "policy": "Ours (policy)",
    "ig_ref": "Information Gain, reference code",
    "hybrid75_ref": "Hybrid 75-25, reference code",
    "hybrid50_ref": "Hybrid 50-50, reference code",
    "hybrid25_ref": "Hybrid 25-75, reference code",
    "tare_ref": "TARE Local, reference code",
}
DENSITY_POLES: Final[dict[str, int]] = {"low": 20, "medium": 40, "high": 80}
BASELINE: Final[str] = "nearest"


@dataclass(frozen=True)
class EpisodeRow:
    """One row of episodes.csv: one method on one seeded world.

    Attributes:
        method: Selector name.
        density: ``low``, ``medium`` or ``high``.
        episode: Episode index k within the density.
        seed: The episode seed (same for every method: the paired design).
        n_poles: Poles in the world.
        path_length_m: Total planned path length, m.
        steps: Decisions taken (failed choices included).
        failed_steps: Choices the planner could not reach (``paper`` profile only).
        known_fraction: Final fraction of known cells.
        terminated: True when no reachable frontier was left.
        truncated: True when the step cap ended the episode.
        wall_s: Wall time of the episode, s.
    """

    method: str
    density: str
    episode: int
    seed: int
    n_poles: int
    path_length_m: float
    steps: int
    failed_steps: int
    known_fraction: float
    terminated: bool
    truncated: bool
    wall_s: float


CSV_COLUMNS: Final[tuple[str, ...]] = tuple(f.name for f in fields(EpisodeRow))


def write_episodes_csv(path: Path, rows: Iterable[EpisodeRow]) -> None:
    """Write the rows, sorted by (density, method, episode), with a header."""
    ordered = sorted(rows, key=lambda r: (r.density, r.method, r.episode))
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(CSV_COLUMNS))
        writer.writeheader()
        for row in ordered:
            writer.writerow(asdict(row))


def read_episodes_csv(path: Path) -> list[EpisodeRow]:
    """Read episodes.csv back into rows (types restored)."""
    out: list[EpisodeRow] = []
    with path.open(newline="", encoding="utf-8") as fh:
        for rec in csv.DictReader(fh):
            out.append(
                EpisodeRow(
                    method=rec["method"],
                    density=rec["density"],
                    episode=int(rec["episode"]),
                    seed=int(rec["seed"]),
                    n_poles=int(rec["n_poles"]),
                    path_length_m=float(rec["path_length_m"]),
                    steps=int(rec["steps"]),
                    failed_steps=int(rec["failed_steps"]),
                    known_fraction=float(rec["known_fraction"]),
                    terminated=rec["terminated"] == "True",
                    truncated=rec["truncated"] == "True",
                    wall_s=float(rec["wall_s"]),
                )
            )
    return out


def _none_if_nan(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def describe(values: Sequence[float]) -> dict[str, Any]:
    """Mean, sample std (ddof 1; 0 for one value), n and the 95 % t interval of the mean."""
    a = np.asarray(values, dtype=np.float64)
    n = int(a.size)
    if n == 0:
        raise ConfigError("cannot describe an empty sample")
    mean = float(a.mean())
    std = float(a.std(ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else 0.0
    return {"mean": mean, "std": std, "n": n, "ci95": [mean - half, mean + half]}


def welch_p(a: Sequence[float], b: Sequence[float]) -> float | None:
    """Two-sided p-value of Welch's t-test (None when undefined, e.g. zero variance)."""
    if len(a) < 2 or len(b) < 2:
        return None
    result = stats.ttest_ind(np.asarray(a), np.asarray(b), equal_var=False)
    return _none_if_nan(float(result.pvalue))


def paired(a: Sequence[float], b: Sequence[float]) -> tuple[float, float | None]:
    """Mean of ``a - b`` over paired episodes and the paired t-test p-value."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    diff = float((x - y).mean())
    if x.size < 2 or np.allclose(x, y):
        return diff, None
    return diff, _none_if_nan(float(stats.ttest_rel(x, y).pvalue))


def _by_cell(rows: Iterable[EpisodeRow]) -> dict[str, dict[str, dict[int, float]]]:
    table: dict[str, dict[str, dict[int, float]]] = {}
    for r in rows:
        table.setdefault(r.density, {}).setdefault(r.method, {})[r.episode] = r.path_length_m
    return table


def summarise(rows: Iterable[EpisodeRow]) -> dict[str, dict[str, dict[str, Any]]]:
    """The summary.json structure: density -> method -> statistics (path lengths, m).

    Each entry holds ``mean``, ``std``, ``n``, ``ci95`` ([lo, hi]), ``ratio_to_nearest``
    (mean / Nearest's mean) and ``p_vs_nearest`` (Welch); the last two are null when Nearest
    was not evaluated or the test is undefined.
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for density, methods in _by_cell(rows).items():
        base = list(methods[BASELINE].values()) if BASELINE in methods else None
        base_mean = float(np.mean(base)) if base else None
        out[density] = {}
        for method, eps in methods.items():
            values = [eps[k] for k in sorted(eps)]
            entry = describe(values)
            ratio = entry["mean"] / base_mean if base_mean else None
            entry["ratio_to_nearest"] = ratio
            entry["p_vs_nearest"] = welch_p(values, base) if base else None
            out[density][method] = entry
    return out


def paired_vs_nearest(
    rows: Iterable[EpisodeRow],
) -> dict[str, dict[str, tuple[float, float | None]]]:
    """Density -> method -> (mean paired difference to Nearest, m; paired t-test p)."""
    out: dict[str, dict[str, tuple[float, float | None]]] = {}
    for density, methods in _by_cell(rows).items():
        if BASELINE not in methods:
            continue
        base = methods[BASELINE]
        out[density] = {}
        for method, eps in methods.items():
            common = sorted(set(eps) & set(base))
            if common:
                out[density][method] = paired([eps[k] for k in common], [base[k] for k in common])
    return out


def paper_reference(method: str, density: str) -> tuple[float, float] | None:
    """The paper's (mean, std) for a method (``*_ref`` variants share their base's row)."""
    return PAPER_TABLE3.get(method.removesuffix("_ref"), {}).get(density)


def _fmt_p(p: float | None) -> str:
    if p is None:
        return "-"
    return f"{p:.1e}" if p < 1e-3 else f"{p:.3f}"


def density_order(densities: Iterable[str]) -> list[str]:
    """Densities sorted low, medium, high (unknown names last)."""
    order = list(DENSITY_POLES)
    return sorted(densities, key=lambda d: order.index(d) if d in order else len(order))


def method_order(methods: Iterable[str]) -> list[str]:
    """Methods in the order of the paper's Table 3 (then ours, unknown names last)."""
    order = list(PAPER_LABELS)
    return sorted(methods, key=lambda m: order.index(m) if m in order else len(order))


def summary_markdown(
    summary: Mapping[str, Mapping[str, Mapping[str, Any]]],
    paired_stats: Mapping[str, Mapping[str, tuple[float, float | None]]],
    *,
    profile: str,
    title: str = "Exploration performance (total path length, m)",
) -> str:
    """A Table-3-like markdown table; with the paper's numbers when ``profile == 'paper'``.

    Args:
        summary: ``summarise`` output.
        paired_stats: ``paired_vs_nearest`` output.
        profile: The evaluated profile.
        title: Heading of the table.

    Returns:
        Markdown text: one table of means and stds, one of the statistics against Nearest.
    """
    densities = density_order(summary)
    methods = method_order({m for d in densities for m in summary[d]})
    lines = [f"## {title}", "", f"Profile `{profile}`; mean ± sample std (n).", ""]
    lines += _means_table(summary, densities, methods, with_paper=profile == "paper")
    lines += ["", "## Against Nearest", ""]
    lines += _stats_table(summary, paired_stats, densities, methods)
    return "\n".join(lines) + "\n"


def _row_md(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _means_table(
    summary: Mapping[str, Mapping[str, Mapping[str, Any]]],
    densities: Sequence[str],
    methods: Sequence[str],
    *,
    with_paper: bool,
) -> list[str]:
    head = ["Method"]
    for d in densities:
        poles = DENSITY_POLES.get(d)
        label = f"{poles} poles" if poles else d
        head += [f"{label} ours", f"{label} paper", "ours/paper"] if with_paper else [label]
    lines = [_row_md(head), "|" + "---|" * len(head)]
    for m in methods:
        cells = [PAPER_LABELS.get(m, m)]
        for d in densities:
            e = summary[d].get(m)
            cells.append(f"{e['mean']:.2f} ± {e['std']:.2f} ({e['n']})" if e else "-")
            if with_paper:
                ref = paper_reference(m, d)
                cells.append(f"{ref[0]:.2f} ± {ref[1]:.2f}" if ref else "-")
                cells.append(f"{e['mean'] / ref[0]:.3f}" if e and ref else "-")
        lines.append(_row_md(cells))
    return lines


def _stats_table(
    summary: Mapping[str, Mapping[str, Mapping[str, Any]]],
    paired_stats: Mapping[str, Mapping[str, tuple[float, float | None]]],
    densities: Sequence[str],
    methods: Sequence[str],
) -> list[str]:
    keys = ("ratio", "Welch p", "paired Δ m", "paired p")
    head = ["Method"] + [f"{d}: {k}" for d in densities for k in keys]
    lines = [_row_md(head), "|" + "---|" * len(head)]
    for m in methods:
        cells = [PAPER_LABELS.get(m, m)]
        for d in densities:
            e = summary[d].get(m, {})
            ratio = e.get("ratio_to_nearest")
            diff, pp = paired_stats.get(d, {}).get(m, (math.nan, None))
            cells += [
                f"{ratio:.3f}" if ratio is not None else "-",
                _fmt_p(e.get("p_vs_nearest")),
                f"{diff:+.2f}" if math.isfinite(diff) else "-",
                _fmt_p(pp),
            ]
        lines.append(_row_md(cells))
    return lines
