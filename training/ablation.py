"""Attention-vs-concat ablation metrics from SB3 training logs (paper §5.6, Table 4).

``python -m training.ablation runs/main runs/concat --out docs/ablation [--max-steps N]``

Reads each run directory's ``logs/progress.csv`` (SB3's CSV logger; a cell is empty on rows
where its key was not logged), ``run_config.json`` (``policy.variant``, ``train.seed``,
``train.total_steps``) and, when the run has finished, ``summary.json``. All runs are cut to
one step budget (``--max-steps``, by default the smallest last ``time/total_timesteps`` of the
runs) so that a run that is shorter or still training is compared fairly, and the six metrics
of Table 4 are computed on what is left:

1. reward peak: max of ``rollout/ep_rew_mean``;
2. reward std over the last 25 % of training: rows whose ``time/total_timesteps`` is at least
   0.75 x the run's last kept ``time/total_timesteps``;
3. std over the last 25 % of ``train/loss`` after min-max normalisation to [0, 1] over the whole
   (budget-cut) run;
4. the same for ``train/value_loss``;
5. residual std of the normalised ``train/loss`` around its rolling mean (window 10, trailing:
   the mean of the current and the 9 previous logged values, the ``pandas.rolling(10).mean()``
   convention; the first 9 values, which have no full window, are left out);
6. mean absolute step-to-step difference of the normalised ``train/loss``.

Every std is the population std (``ddof=0``). The metrics are pure functions on numpy arrays;
a series is the rows where both the step and the value are finite, in log order. Writes
``ablation.json``, ``ablation.md`` (Table 4's layout, the paper's numbers as reference columns)
and ``ablation_curves.png`` into ``--out``, and prints the markdown table.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

STEP_KEY = "time/total_timesteps"
ELAPSED_KEY = "time/time_elapsed"
REWARD_KEY = "rollout/ep_rew_mean"
LOSS_KEY = "train/loss"
VALUE_LOSS_KEY = "train/value_loss"
PATH_KEY = "eval/mean_path_m"
REQUIRED_KEYS = (STEP_KEY, REWARD_KEY, LOSS_KEY, VALUE_LOSS_KEY)
LAST_FRACTION = 0.25
WINDOW = 10

METRIC_NAMES = {
    "reward_peak": "Reward Peak (ep_rew_mean)",
    "reward_std_last": "Reward Std (last 25% of training)",
    "train_loss_std_last": "Std Norm Last 25% of Train Loss (normalized)",
    "value_loss_std_last": "Std Norm Last 25% of Value Loss (normalized)",
    "train_loss_residual_std": "Residual Std of Normalized Train Loss (w=10)",
    "train_loss_mean_abs_diff": "Mean Abs Diff of Normalized Train Loss",
}
CONVENTIONS = {
    "last_fraction": LAST_FRACTION,
    "rolling_window": WINDOW,
    "rolling": "trailing, full windows only",
    "std_ddof": 0,
    "normalisation": "min-max over the budget-cut run",
}
PAPER_TABLE4 = {
    "No Attention": (-5.1341, 0.1180, 0.0987, 0.00667, 0.1011, 0.0958),
    "Attention": (-4.2172, 0.0291, 0.00693, 0.00089, 0.0190, 0.0116),
}


def reward_peak(values: FloatArray) -> float:
    """Largest finite value of a series (Table 4, row 1); NaN when it has none."""
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else math.nan


def last_fraction_mask(
    steps: FloatArray, last_step: float, fraction: float = LAST_FRACTION
) -> BoolArray:
    """Rows in the last ``fraction`` of training.

    Args:
        steps: Env steps of each row, shape (n,).
        last_step: The run's last env step (of the whole run, not of this series).
        fraction: Share of training at the end, in (0, 1].

    Returns:
        Boolean mask, shape (n,): ``steps >= (1 - fraction) * last_step``.

    Raises:
        ConfigError: If ``fraction`` is outside (0, 1].
    """
    if not 0.0 < fraction <= 1.0:
        raise ConfigError(f"fraction must be in (0, 1], got {fraction}")
    return np.asarray(steps >= (1.0 - fraction) * last_step, dtype=np.bool_)


def minmax_normalise(values: FloatArray) -> FloatArray:
    """Map a series linearly onto [0, 1] (min -> 0, max -> 1); a constant series maps to 0."""
    if values.size == 0:
        return values.astype(np.float64)
    low, high = float(values.min()), float(values.max())
    if high == low:
        return np.zeros_like(values, dtype=np.float64)
    return np.asarray((values - low) / (high - low), dtype=np.float64)


def std_last_fraction(
    steps: FloatArray, values: FloatArray, last_step: float, fraction: float = LAST_FRACTION
) -> float:
    """Population std of the values in the last ``fraction`` of training (NaN if none).

    Args:
        steps: Env steps of each value, shape (n,).
        values: The series, shape (n,).
        last_step: The run's last env step.
        fraction: Share of training at the end, in (0, 1].
    """
    selected = values[last_fraction_mask(steps, last_step, fraction)]
    return float(selected.std()) if selected.size else math.nan


def rolling_mean(
    values: FloatArray, window: int, min_periods: int | None = None, centred: bool = False
) -> FloatArray:
    """Rolling mean; trailing: entry i averages ``values[i - window + 1 : i + 1]``.

    Args:
        values: The series, shape (n,).
        window: Window length in samples, >= 1.
        min_periods: Fewest samples a window cut by either end of the series may hold; default
            ``window``. Entries with fewer are NaN.
        centred: Average ``values[i - window // 2 : i - window // 2 + window]`` instead (the
            pandas ``center=True`` window; used for plots, which a trailing mean makes lag).

    Raises:
        ConfigError: If ``window`` or ``min_periods`` is out of range.
    """
    need = window if min_periods is None else min_periods
    if window < 1 or not 1 <= need <= window:
        raise ConfigError(f"need 1 <= min_periods <= window, got {need}, {window}")
    sums = np.concatenate(([0.0], np.cumsum(values, dtype=np.float64)))
    start = np.arange(values.size) - (window // 2 if centred else window - 1)
    lo = np.clip(start, 0, values.size)
    hi = np.clip(start + window, 0, values.size)
    counts = hi - lo
    means = (sums[hi] - sums[lo]) / np.maximum(counts, 1)
    return np.where(counts >= need, means, np.nan)


def residual_std(values: FloatArray, window: int = WINDOW) -> float:
    """Population std of a series minus its trailing rolling mean (full windows only; row 5).

    The caller normalises first (Table 4 uses the min-max normalised train loss).
    Returns NaN when the series is shorter than ``window``.
    """
    if values.size < window:
        return math.nan
    residuals = (values - rolling_mean(values, window))[window - 1 :]
    return float(residuals.std())


def mean_abs_diff(values: FloatArray) -> float:
    """Mean of ``|values[i + 1] - values[i]|`` (row 6); NaN for fewer than two values."""
    return float(np.abs(np.diff(values)).mean()) if values.size >= 2 else math.nan


@dataclass(frozen=True)
class Progress:
    """The columns of one SB3 ``progress.csv``.

    Attributes:
        path: The file they were read from (named in errors).
        columns: Key -> one float64 value per logged row, NaN where the cell was empty.
    """

    path: Path
    columns: Mapping[str, FloatArray]

    @property
    def steps(self) -> FloatArray:
        """``time/total_timesteps`` of each row, env steps."""
        return self.columns[STEP_KEY]

    @property
    def last_step(self) -> float:
        """The largest logged env step; NaN for a file without rows."""
        return reward_peak(self.steps)

    def series(self, key: str) -> tuple[FloatArray, FloatArray]:
        """(steps, values) of the rows where both are finite, in log order; empty if no column."""
        values = self.columns.get(key, np.full(self.steps.size, np.nan))
        keep = np.isfinite(self.steps) & np.isfinite(values)
        return self.steps[keep], values[keep]

    def up_to(self, max_steps: float) -> Progress:
        """The rows logged at or before ``max_steps`` env steps."""
        keep = self.steps <= max_steps
        return Progress(self.path, {k: v[keep] for k, v in self.columns.items()})


def _cell(text: str, path: Path, line: int) -> float:
    if not text.strip():
        return math.nan
    try:
        return float(text)
    except ValueError as e:
        raise ConfigError(f"{path}:{line}: not a number: {text!r}") from e


def load_progress(path: Path, required: Sequence[str] = REQUIRED_KEYS) -> Progress:
    """Read an SB3 ``progress.csv``; empty cells become NaN.

    A last line without its newline (the logger was writing it) is ignored, and short rows
    are padded with NaN, so the file of a run that is still training can be read.

    Raises:
        ConfigError: If the file is missing, lacks one of ``required``, has a row longer than
            its header or a cell that is not a number; the message names the file.
    """
    if not path.is_file():
        raise ConfigError(f"{path}: no such progress file")
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    if len(lines) > 1 and not text.endswith("\n"):
        lines = lines[:-1]
    rows = list(csv.reader(lines))
    header = rows[0] if rows else []
    missing = [key for key in required if key not in header]
    if missing:
        raise ConfigError(f"{path}: missing column(s) {', '.join(missing)}")
    table = np.full((len(rows) - 1, len(header)), np.nan)
    for i, row in enumerate(rows[1:]):
        if len(row) > len(header):
            raise ConfigError(f"{path}:{i + 2}: {len(row)} cells for {len(header)} columns")
        table[i, : len(row)] = [_cell(cell, path, i + 2) for cell in row]
    return Progress(path, {key: table[:, j].copy() for j, key in enumerate(header)})


@dataclass(frozen=True)
class RunMetrics:
    """Table 4's metrics and the run's validation path over one step budget.

    Attributes:
        reward_peak .. train_loss_mean_abs_diff: Table 4's rows, see the module docstring.
        steps: Last kept ``time/total_timesteps``, env steps.
        wall_s: ``time/time_elapsed`` at that row, s (None if not logged).
        best_path_m: Smallest ``eval/mean_path_m``, m (None without a validation).
        best_path_step: Env step of that validation.
        last_path_m: The last validation's mean path, m.
    """

    reward_peak: float
    reward_std_last: float
    train_loss_std_last: float
    value_loss_std_last: float
    train_loss_residual_std: float
    train_loss_mean_abs_diff: float
    steps: int
    wall_s: float | None
    best_path_m: float | None
    best_path_step: int | None
    last_path_m: float | None


def compute_metrics(progress: Progress, window: int = WINDOW) -> RunMetrics:
    """Table 4's metrics of one (already budget-cut) run."""
    last = progress.last_step
    reward_steps, reward = progress.series(REWARD_KEY)
    loss_steps, loss = progress.series(LOSS_KEY)
    value_steps, value = progress.series(VALUE_LOSS_KEY)
    norm_loss = minmax_normalise(loss)
    _, elapsed = progress.series(ELAPSED_KEY)
    path_steps, path = progress.series(PATH_KEY)
    best = int(np.argmin(path)) if path.size else None
    return RunMetrics(
        reward_peak=reward_peak(reward),
        reward_std_last=std_last_fraction(reward_steps, reward, last),
        train_loss_std_last=std_last_fraction(loss_steps, norm_loss, last),
        value_loss_std_last=std_last_fraction(value_steps, minmax_normalise(value), last),
        train_loss_residual_std=residual_std(norm_loss, window),
        train_loss_mean_abs_diff=mean_abs_diff(norm_loss),
        steps=int(last) if math.isfinite(last) else 0,
        wall_s=float(elapsed[-1]) if elapsed.size else None,
        best_path_m=None if best is None else float(path[best]),
        best_path_step=None if best is None else int(path_steps[best]),
        last_path_m=float(path[-1]) if path.size else None,
    )


@dataclass(frozen=True)
class Run:
    """One training run directory as read from disk.

    Attributes:
        run_dir: The directory.
        variant: ``policy.variant`` of ``run_config.json`` ("attention" or "concat").
        seed: ``train.seed``; planned_steps: ``train.total_steps`` (None if absent).
        summary: ``summary.json`` of a finished run, None while it is still training.
        progress: Its ``logs/progress.csv``.
    """

    run_dir: Path
    variant: str
    seed: int | None
    planned_steps: int | None
    summary: Mapping[str, Any] | None
    progress: Progress


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise ConfigError(f"{path}: cannot read JSON ({e})") from e
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a JSON object")
    return data


def load_run(run_dir: Path) -> Run:
    """Read a run directory; ``summary.json`` is optional, the other two files are not.

    Raises:
        ConfigError: If ``run_config.json`` or ``logs/progress.csv`` is missing or malformed.
    """
    config = _read_json(run_dir / "run_config.json")
    train = config.get("train", {})
    summary_path = run_dir / "summary.json"
    return Run(
        run_dir=run_dir,
        variant=str(config.get("policy", {}).get("variant", train.get("variant", "unknown"))),
        seed=train.get("seed"),
        planned_steps=train.get("total_steps"),
        summary=_read_json(summary_path) if summary_path.is_file() else None,
        progress=load_progress(run_dir / "logs" / "progress.csv"),
    )


def run_labels(runs: Sequence[Run]) -> list[str]:
    """Column labels: the variant, with the directory name added where variants repeat."""
    variants = [run.variant for run in runs]
    return [
        v if variants.count(v) == 1 else f"{v} ({run.run_dir.name})"
        for v, run in zip(variants, runs, strict=True)
    ]


def _fmt(value: float | None, spec: str = ".4g") -> str:
    return "—" if value is None or not math.isfinite(value) else format(value, spec)


def _finite_or_none(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def _whole_run(run: Run) -> dict[str, Any]:
    summary = run.summary or {}
    return {
        "finished": run.summary is not None,
        "logged_steps": _finite_or_none(run.progress.last_step),
        "planned_steps": run.planned_steps,
        **{k: summary.get(k) for k in ("steps", "wall_s", "steps_per_s", "best_validation_return")},
    }


def report_json(runs: Sequence[Run], metrics: Sequence[RunMetrics], budget: dict[str, Any]) -> str:
    """The ``ablation.json`` text: budget, conventions, per-run metrics and the paper's."""
    entries = [
        {
            "label": label,
            "run_dir": str(run.run_dir),
            "variant": run.variant,
            "seed": run.seed,
            "whole_run": _whole_run(run),
            "at_budget": {k: _finite_or_none(v) for k, v in dataclasses.asdict(m).items()},
        }
        for label, run, m in zip(run_labels(runs), runs, metrics, strict=True)
    ]
    paper = {
        name: dict(zip(METRIC_NAMES, vals, strict=True)) for name, vals in PAPER_TABLE4.items()
    }
    doc = {"budget": budget, "conventions": CONVENTIONS, "runs": entries, "paper_table4": paper}
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


def _whole_run_cell(run: Run) -> str:
    if run.summary is None:
        planned = "?" if run.planned_steps is None else str(run.planned_steps)
        return f"running: {_fmt(run.progress.last_step, '.0f')} of {planned} logged"
    return (
        f"{_fmt(run.summary.get('steps'), '.0f')} steps, {_fmt(run.summary.get('wall_s'), '.0f')} s"
    )


def report_markdown(runs: Sequence[Run], metrics: Sequence[RunMetrics], note: str) -> str:
    """Table 4's layout: one column per run, then the paper's two columns for reference."""
    cols = [*run_labels(runs), *(f"paper: {name}" for name in PAPER_TABLE4)]
    lines = [note, "", "| Metric | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    dash = ["—"] * len(PAPER_TABLE4)
    for i, (key, name) in enumerate(METRIC_NAMES.items()):
        ours = [_fmt(getattr(m, key)) for m in metrics]
        paper = [format(vals[i], "g") for vals in PAPER_TABLE4.values()]
        lines.append(f"| {name} | " + " | ".join(ours + paper) + " |")
    extra = {
        "Steps at budget": [str(m.steps) for m in metrics],
        "Wall time at budget [s]": [_fmt(m.wall_s, ".0f") for m in metrics],
        "Whole run (summary.json)": [_whole_run_cell(r) for r in runs],
        "Best validation mean path [m] (@ step)": [
            "—" if m.best_path_m is None else f"{m.best_path_m:.2f} (@ {m.best_path_step})"
            for m in metrics
        ],
        "Last validation mean path [m]": [_fmt(m.last_path_m, ".2f") for m in metrics],
    }
    lines += [f"| {name} | " + " | ".join(cells + dash) + " |" for name, cells in extra.items()]
    return "\n".join(lines) + "\n"


def plot_curves(
    runs: Sequence[Run], progresses: Sequence[Progress], budget_steps: float, out: Path
) -> None:
    """2x2 PNG: return, train loss, value loss, validation path vs env steps; raw + rolling."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [
        (REWARD_KEY, "mean episode return"),
        (LOSS_KEY, "train loss"),
        (VALUE_LOSS_KEY, "value loss"),
        (PATH_KEY, "validation mean path [m]"),
    ]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for ax, (key, ylabel) in zip(axes.flat, panels, strict=True):
        for i, (label, progress) in enumerate(zip(run_labels(runs), progresses, strict=True)):
            steps, values = progress.series(key)
            color = f"C{i}"
            marker = "." if key == PATH_KEY else None
            ax.plot(steps, values, color=color, alpha=0.3, lw=0.8, marker=marker)
            smooth = rolling_mean(values, WINDOW, min_periods=1, centred=True)
            ax.plot(
                steps,
                smooth,
                color=color,
                lw=1.8,
                label=label,
            )
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("env steps")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(
        f"ablation at {budget_steps:.0f} env steps "
        f"(faint: raw; solid: centred rolling mean, w={WINDOW})"
    )
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def choose_budget(runs: Sequence[Run], max_steps: int | None) -> tuple[float, str]:
    """The step budget and a sentence saying where it came from and what it cuts."""
    lasts = [run.progress.last_step for run in runs]
    if max_steps is not None:
        budget, source = float(max_steps), "set by --max-steps"
    else:
        budget = min(lasts)
        source = "default: the smallest last total_timesteps of the runs; set --max-steps to change"
    if not math.isfinite(budget):
        raise ConfigError("a run's progress.csv has no rows yet")
    note = f"Budget: {budget:.0f} env steps ({source})."
    short = [f"{r.run_dir} ends at {s:.0f}" for r, s in zip(runs, lasts, strict=True) if s < budget]
    if short:
        note += " Shorter than the budget: " + "; ".join(short) + "."
    return budget, note


def run_ablation(run_dirs: Sequence[Path], out: Path, max_steps: int | None = None) -> str:
    """Compare the runs over one budget, write the three files into ``out``; returns the table.

    Raises:
        ConfigError: If fewer than two runs are given, ``max_steps`` < 1, or a run is unreadable.
    """
    if len(run_dirs) < 2:
        raise ConfigError("an ablation needs at least two run directories")
    if max_steps is not None and max_steps < 1:
        raise ConfigError(f"--max-steps must be >= 1, got {max_steps}")
    runs = [load_run(d) for d in run_dirs]
    budget, note = choose_budget(runs, max_steps)
    progresses = [run.progress.up_to(budget) for run in runs]
    metrics = [compute_metrics(p) for p in progresses]
    out.mkdir(parents=True, exist_ok=True)
    budget_doc = {"max_steps": int(budget), "from_cli": max_steps is not None, "note": note}
    (out / "ablation.json").write_text(report_json(runs, metrics, budget_doc), encoding="utf-8")
    table = report_markdown(runs, metrics, note)
    (out / "ablation.md").write_text(table, encoding="utf-8")
    plot_curves(runs, progresses, budget, out / "ablation_curves.png")
    return table


def main(argv: Sequence[str] | None = None, printer: Callable[[str], None] = print) -> int:
    """Command-line entry point; prints the markdown table."""
    parser = argparse.ArgumentParser(prog="python -m training.ablation", description=__doc__)
    parser.add_argument("run_dirs", type=Path, nargs="+", help="two or more run directories")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="env-step budget of all runs, steps (default: the shortest run's last step)",
    )
    args = parser.parse_args(argv)
    printer(run_ablation(args.run_dirs, args.out, args.max_steps))
    return 0


if __name__ == "__main__":
    sys.exit(main())
