"""Learning curves of a training run: episode return and validation path length.

``python -m training.plot_run runs/NAME --out models/learning_curve.png``

Reads the run's ``logs/progress.csv`` (SB3's CSV logger: ``rollout/ep_rew_mean`` per
rollout, ``eval/mean_path_m`` at each validation) and writes one PNG with both, against env
steps.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def _series(rows: list[dict[str, str]], key: str) -> tuple[list[float], list[float]]:
    """(steps, values) of the rows where ``key`` has a value."""
    steps: list[float] = []
    values: list[float] = []
    for row in rows:
        value = row.get(key, "")
        if value:
            steps.append(float(row["time/total_timesteps"]))
            values.append(float(value))
    return steps, values


def plot_run(run_dir: Path, out: Path) -> None:
    """Write the learning-curve PNG of ``run_dir`` to ``out``."""
    with (run_dir / "logs" / "progress.csv").open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    steps, ret = _series(rows, "rollout/ep_rew_mean")
    top.plot(steps, ret, color="tab:blue")
    top.set_ylabel("mean episode return")
    top.grid(alpha=0.3)
    steps, path = _series(rows, "eval/mean_path_m")
    bottom.plot(steps, path, "o-", color="tab:red")
    bottom.set_ylabel("validation path length [m]")
    bottom.set_xlabel("env steps")
    bottom.grid(alpha=0.3)
    fig.suptitle(f"training run {run_dir.name}")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="python -m training.plot_run", description=__doc__)
    parser.add_argument("run_dir", type=Path, help="run directory of training.train")
    parser.add_argument("--out", type=Path, required=True, help="output PNG path")
    args = parser.parse_args(argv)
    plot_run(args.run_dir, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
