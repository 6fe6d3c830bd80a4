# ruff: noqa: T201 (a command-line script: it prints its table)
"""Print the Markdown table and summary of an acceptance run (``docs/acceptance.md``'s format).

    python scripts/acceptance_table.py runs/NAME/acceptance.json
    python scripts/acceptance_table.py runs/A/acceptance.json runs/B/acceptance.json ...

Reads what ``scripts/sitl_acceptance.py`` wrote; computes nothing the run did not record
except the summary figures (pass count, mean and range of the path ratio, extremes). Given
several runs of one selector it prints each run's summary and then the pooled figures of the
path criterion: how many rows and whole runs pass, and how far the flights sit from the env,
split into a per-world offset (the mean log ratio of a seed's flights) and each flight's
spread around it.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sitl_acceptance import (  # a sibling script, not a package
    PATH_TOLERANCE,
    env_self_agreement,
    path_ok,
    verdict,
)

HEADER = (
    "| link | seed | landed | reason | coverage | collisions | explored m | env m (median of 8) "
    "| env range | ratio | airframe env m | ratio | flight s | wall s | in-flight p99 ms "
    "| verdict |"
)


def _row(r: dict[str, Any]) -> str:
    """One table row of a mission record."""
    env = r.get("env_paths_m") or []
    span = f"{min(env):.1f}-{max(env):.1f}" if env else "-"
    fails = verdict(r)
    cells = [
        r["link"],
        str(r["seed"]),
        str(bool(r.get("landed"))),
        str(r.get("termination_reason")),
        f"{100 * (r.get('coverage') or 0.0):.1f} %",
        str(r.get("collisions")),
        f"{r.get('exploration_path_m') or 0.0:.1f}",
        f"{r.get('env_path_m') or 0.0:.1f}",
        span,
        f"{r.get('profile_path_ratio') or 0.0:.2f}",
        f"{r.get('vehicle_env_path_m') or 0.0:.1f}",
        f"{r.get('vehicle_path_ratio') or 0.0:.2f}",
        f"{r.get('flight_time_s') or 0.0:.0f}",
        f"{r.get('wall_time_s') or 0.0:.1f}",
        f"{r['latency_ms']['total_ms']['p99']:.1f}" if r.get("latency_ms") else "-",
        "pass" if not fails else "; ".join(fails),
    ]
    return "| " + " | ".join(cells) + " |"


def summary(rows: list[dict[str, Any]]) -> str:
    """The figures quoted under a table."""
    ratios = [r["path_ratio"] for r in rows if r.get("path_ratio") is not None]
    passing = sum(not verdict(r) for r in rows)
    explored = [r.get("exploration_path_m") or 0.0 for r in rows]
    p99 = [r["latency_ms"]["total_ms"]["p99"] for r in rows if r.get("latency_ms")]
    within, total = env_self_agreement(rows)
    return (
        f"{passing}/{len(rows)} rows pass; path ratio mean {statistics.mean(ratios):.3f}, "
        f"range {min(ratios):.2f}-{max(ratios):.2f}; "
        f"explored mean {statistics.mean(explored):.1f} m; "
        f"coverage >= {100 * min(r.get('coverage') or 0.0 for r in rows):.1f} %; "
        f"collisions {sum(r.get('collisions') or 0 for r in rows)}; "
        f"wall <= {max(r.get('wall_time_s') or 0.0 for r in rows):.1f} s; "
        f"decisions {min(r.get('decisions') or 0 for r in rows)}-"
        f"{max(r.get('decisions') or 0 for r in rows)}; "
        f"in-flight p99 {min(p99):.1f}-{max(p99):.1f} ms; "
        f"the env's own draws within 15 % of their median {within}/{total}"
    )


@dataclass(frozen=True)
class Pooled:
    """The path criterion over several runs of one selector.

    Ratios are flown exploration path / the env's median path of the same seed; the spread
    figures are root mean squares of natural-log ratios (0.05 is about 5 %).

    Attributes:
        selector: The selector every row flew.
        rows_within: Rows whose path ratio is within ``PATH_TOLERANCE``.
        rows: Rows with a path ratio.
        runs_whole: Runs in which every row passes the path criterion.
        runs: Runs pooled.
        rms_log_ratio: Over all rows.
        offset_rms: Over seeds, of each seed's mean log ratio (the per-world offset).
        offset_min: The most negative per-world offset and its seed.
        offset_max: The most positive per-world offset and its seed.
        spread_rms: Over all rows, of the log ratio less its seed's offset.
        env_within: The env's own draws within the tolerance of their seed's median.
        env_draws: The env's draws counted (once per seed).
    """

    selector: str
    rows_within: int
    rows: int
    runs_whole: int
    runs: int
    rms_log_ratio: float
    offset_rms: float
    offset_min: tuple[float, int]
    offset_max: tuple[float, int]
    spread_rms: float
    env_within: int
    env_draws: int


def _rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else float("nan")


def pooled(runs: list[list[dict[str, Any]]]) -> Pooled:
    """The pooled path figures of ``runs`` (each the rows of one acceptance.json).

    Raises:
        ValueError: No row with a path ratio, or rows of different selectors (a pool of
            the policy's and Nearest's flights would mix two yardsticks).
    """
    rows = [r for run in runs for r in run]
    selectors = sorted({str(r.get("selector")) for r in rows})
    if len(selectors) > 1:
        raise ValueError(f"the runs flew different selectors: {', '.join(selectors)}")
    ratios = [r for r in rows if r.get("path_ratio") is not None]
    if not ratios:
        raise ValueError("no row has a path ratio (did the env reference run?)")
    logs = [math.log(r["path_ratio"]) for r in ratios]
    by_seed: dict[int, list[float]] = {}
    for r, x in zip(ratios, logs, strict=True):
        by_seed.setdefault(int(r["seed"]), []).append(x)
    offsets = {seed: statistics.mean(xs) for seed, xs in by_seed.items()}
    residuals = [x - offsets[int(r["seed"])] for r, x in zip(ratios, logs, strict=True)]
    low = min(offsets, key=lambda s: offsets[s])
    high = max(offsets, key=lambda s: offsets[s])
    whole = sum(all(path_ok(r.get("path_ratio")) for r in run) for run in runs)
    env_within, env_draws = env_self_agreement(rows)
    return Pooled(
        selector=selectors[0],
        rows_within=sum(path_ok(r["path_ratio"]) for r in ratios),
        rows=len(ratios),
        runs_whole=whole,
        runs=len(runs),
        rms_log_ratio=_rms(logs),
        offset_rms=_rms(list(offsets.values())),
        offset_min=(offsets[low], low),
        offset_max=(offsets[high], high),
        spread_rms=_rms(residuals),
        env_within=env_within,
        env_draws=env_draws,
    )


def format_pooled(p: Pooled) -> str:
    """The pooled figures in one paragraph."""
    tol = f"{PATH_TOLERANCE:.0%}"
    return (
        f"{p.selector}, {p.runs} runs: {p.rows_within}/{p.rows} rows within {tol} of the env; "
        f"every row in {p.runs_whole}/{p.runs} runs; rms of ln(ratio) {p.rms_log_ratio:.3f}; "
        f"per-world offset rms {p.offset_rms:.3f} ({p.offset_min[0]:+.3f} seed "
        f"{p.offset_min[1]} .. {p.offset_max[0]:+.3f} seed {p.offset_max[1]}); "
        f"spread around it {p.spread_rms:.3f}; "
        f"the env's own draws within {tol} of their median {p.env_within}/{p.env_draws}"
    )


def _read(path: Path) -> list[dict[str, Any]]:
    try:
        rows = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"cannot read the acceptance run {path}: {e}") from e
    if not isinstance(rows, list):
        raise SystemExit(f"{path} is not an acceptance.json (a list of rows)")
    return rows


def main(argv: list[str] | None = None) -> int:
    """Print the table of one acceptance.json, or the pooled figures of several."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("acceptance", type=Path, nargs="+", help="acceptance.json of a run")
    args = p.parse_args(argv)
    runs = [_read(path) for path in args.acceptance]
    if len(runs) == 1:
        rows = runs[0]
        print(HEADER)
        print("|" + "---|" * HEADER.count(" | ") + "---|")
        for r in rows:
            print(_row(r))
        print()
        print(summary(rows))
        return 0
    try:
        figures = pooled(runs)
    except ValueError as e:
        print(f"acceptance_table: {e}", file=sys.stderr)
        return 2
    for path, rows in zip(args.acceptance, runs, strict=True):
        print(f"{path}: {summary(rows)}")
    print(format_pooled(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
