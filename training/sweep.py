r"""Training sweeps on a Ray cluster with Ray Tune: many ``training.train`` runs, one table.

Usage::

    python -m training.sweep --config sweep.toml --out runs/sweeps [--ray ADDRESS] [--resume]

The TOML file names the sweep and its trials (every key but the four sweep settings is a
``TrainConfig`` or ``PpoConfig`` field, as in ``training.config``)::

    name = "lr_seed"        # folder under --out
    max_failures = 3        # restarts of a trial whose node or process died
    cpus_per_trial = 1      # CPUs a trial holds (its torch threads unless [fixed] says)
    samples = 1             # repeats of the whole grid

    [fixed]                 # the same for every trial
    profile = "default"
    total_steps = 200000
    eval_every = 10240

    [grid]                  # lists: every combination is one trial
    seed = [0, 1, 2]
    learning_rate = [3e-4, 1e-4]
    ent_coef = [0.0, 0.01]
    augment_views = [0, 8]
    init_from = ["", "checkpoints/shipped/weights_fp16.pt"]   # "" = from scratch

Each trial trains in ``<out>/<name>/runs/<trial id>`` with its checkpoints and validation
(``training.sweep_trial``); a trial whose node dies resumes from its last checkpoint on
another node; a sweep interrupted as a whole (Ctrl-C, a lost head) goes on with
``--resume``. At the end ``results.csv`` and ``results.md`` in ``<out>/<name>`` list every
trial (its parameters, status, steps, restarts, best and last validation), best first.
Relative paths in the file (``init_from``) are relative to the current directory.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import sys
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from ray import tune

from flightstack.core.errors import ConfigError
from training import cluster
from training.sweep_trial import PPO_KEYS, TRAIN_KEYS, run_trial, train_config

_SETTINGS: Final[frozenset[str]] = frozenset(
    {"name", "max_failures", "cpus_per_trial", "samples", "fixed", "grid"}
)
#: The table's columns after the trial id and its grid parameters.
RESULT_COLUMNS: Final[tuple[str, ...]] = (
    "status",
    "steps",
    "restarts",
    "best_return",
    "best_path_m",
    "best_at_steps",
    "last_return",
    "last_path_m",
    "run_dir",
)


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file, checked.

    Attributes:
        name: Experiment name (its folder under ``--out``).
        fixed: Settings shared by every trial.
        grid: Setting name -> the values to try; the trials are the cross product.
        max_failures: Restarts allowed per trial (lost node, crashed worker).
        cpus_per_trial: CPUs each trial holds.
        samples: Repeats of the grid.
    """

    name: str
    fixed: dict[str, Any]
    grid: dict[str, list[Any]]
    max_failures: int = 3
    cpus_per_trial: int = 1
    samples: int = 1

    def trials(self) -> list[dict[str, Any]]:
        """Every trial's parameters (one grid repeat), in grid order."""
        keys = list(self.grid)
        return [
            {**self.fixed, **dict(zip(keys, values, strict=True))}
            for values in itertools.product(*(self.grid[k] for k in keys))
        ]


def _absolute_init(value: Any) -> Any:
    if isinstance(value, str) and value:
        path = Path(value).expanduser().resolve()
        if not path.is_file():
            raise ConfigError(f"sweep: init_from {value!r} does not exist")
        return str(path)
    return value


def load_spec(path: Path) -> SweepSpec:
    """Read and check a sweep file; every trial's ``TrainConfig`` is built once as a check.

    Raises:
        ConfigError: Unreadable file, unknown keys, bad values, or an empty grid entry.
    """
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"--config {path}: {e}") from e
    unknown = sorted(set(data) - _SETTINGS)
    if unknown:
        raise ConfigError(f"--config {path}: unknown top-level key(s) {unknown}")
    fixed = dict(data.get("fixed", {}))
    grid = {k: v if isinstance(v, list) else [v] for k, v in data.get("grid", {}).items()}
    for key in [*fixed, *grid]:
        if key not in TRAIN_KEYS | PPO_KEYS:
            raise ConfigError(f"--config {path}: {key!r} is not a training setting")
    if any(not v for v in grid.values()):
        raise ConfigError(f"--config {path}: a [grid] entry has no values")
    if "init_from" in fixed:
        fixed["init_from"] = _absolute_init(fixed["init_from"])
    if "init_from" in grid:
        grid["init_from"] = [_absolute_init(v) for v in grid["init_from"]]
    spec = SweepSpec(
        name=str(data.get("name", path.stem)),
        fixed=fixed,
        grid=grid,
        max_failures=int(data.get("max_failures", 3)),
        cpus_per_trial=int(data.get("cpus_per_trial", 1)),
        samples=int(data.get("samples", 1)),
    )
    if spec.cpus_per_trial < 1 or spec.samples < 1 or spec.max_failures < 0:
        raise ConfigError(f"--config {path}: cpus_per_trial, samples >= 1; max_failures >= 0")
    spec.fixed.setdefault("threads", spec.cpus_per_trial)
    for params in spec.trials():
        train_config(params, Path("check"), resume=False)
    return spec


def _trainable(exp_dir: Path, cpus: int) -> Any:
    fn = tune.with_parameters(run_trial, sweep_dir=str(exp_dir))
    return tune.with_resources(fn, {"cpu": cpus})


def make_tuner(spec: SweepSpec, out: Path, resume: bool, timeout_s: float | None) -> Any:
    """A new ``Tuner`` for ``spec`` under ``out``, or the interrupted one (``resume``).

    Raises:
        ConfigError: ``resume`` with nothing to resume, or a new sweep over an old one.
    """
    exp_dir = (out / spec.name).resolve()
    trainable = _trainable(exp_dir, spec.cpus_per_trial)
    exists = tune.Tuner.can_restore(str(exp_dir))
    if resume:
        if not exists:
            raise ConfigError(f"--resume: no sweep to resume in {exp_dir}")
        return tune.Tuner.restore(str(exp_dir), trainable, resume_errored=True)
    if exists:
        raise ConfigError(f"{exp_dir} holds a sweep already: --resume it, or pick another --out")
    space = {k: tune.grid_search(v) for k, v in spec.grid.items()}
    return tune.Tuner(
        trainable,
        param_space={**spec.fixed, **space},
        tune_config=tune.TuneConfig(num_samples=spec.samples, time_budget_s=timeout_s),
        run_config=tune.RunConfig(
            name=spec.name,
            storage_path=str(exp_dir.parent),
            failure_config=tune.FailureConfig(max_failures=spec.max_failures),
            checkpoint_config=tune.CheckpointConfig(num_to_keep=2),
            verbose=0,
        ),
    )


def result_rows(results: Any, grid_keys: Sequence[str], exp_dir: Path) -> list[dict[str, Any]]:
    """One row per trial of a Tune ``ResultGrid``, the best validation return first."""
    rows = []
    for result in results:
        metrics = result.metrics or {}
        trial = str(metrics.get("trial_id", Path(result.path).name))
        row: dict[str, Any] = {"trial": trial}
        row.update({k: (result.config or {}).get(k) for k in grid_keys})
        status = "error" if result.error is not None else "done"
        if status == "done" and not metrics.get("finished"):
            status = "unfinished"
        row.update({k: metrics.get(k) for k in RESULT_COLUMNS})
        row["status"] = status
        row["restarts"] = metrics.get("restarts", 0)
        row["run_dir"] = str(exp_dir / "runs" / trial)
        rows.append(row)
    return sorted(rows, key=_best_first)


def _best_first(row: dict[str, Any]) -> float:
    best = row.get("best_return")
    return -float(best) if best is not None else math.inf


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, str) and "/" in value and Path(value).name.endswith(".pt"):
        return Path(value).name
    return "" if value is None else str(value)


def write_table(rows: Sequence[dict[str, Any]], exp_dir: Path) -> tuple[Path, Path]:
    """``results.csv`` (full values) and ``results.md`` (rounded) in ``exp_dir``."""
    columns = list(rows[0]) if rows else ["trial", *RESULT_COLUMNS]
    csv_path, md_path = exp_dir / "results.csv", exp_dir / "results.md"
    with csv_path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    shown = [c for c in columns if c != "run_dir"]
    lines = ["| " + " | ".join(shown) + " |", "|" + "---|" * len(shown)]
    lines += ["| " + " | ".join(_cell(r.get(c)) for c in shown) + " |" for r in rows]
    md_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return csv_path, md_path


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(prog="python -m training.sweep", description=__doc__.split("\n")[0])
    p.add_argument("--config", type=Path, required=True, help="the sweep's TOML file")
    p.add_argument(
        "--out", type=Path, default=Path("runs/sweeps"), help="sweeps folder (default: %(default)s)"
    )
    p.add_argument(
        "--ray",
        default="local",
        metavar="ADDRESS",
        help="'local' (a private one-node Ray for this sweep; the default), 'auto' (the "
        "cluster this machine joined) or the head's HOST:PORT (default: %(default)s)",
    )
    p.add_argument(
        "--resume", action="store_true", help="go on with the interrupted sweep of this name"
    )
    p.add_argument(
        "--timeout-s",
        type=float,
        default=None,
        help="stop starting and running trials after this wall time, s (default: none)",
    )
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None, printer: Callable[[str], None] = print) -> int:
    """Run (or resume) the sweep; 0 when every trial finished."""
    args = parse_args(argv)
    try:
        spec = load_spec(args.config)
        exp_dir = (args.out / spec.name).resolve()
        with cluster.connect(args.ray):
            tuner = make_tuner(spec, args.out, args.resume, args.timeout_s)
            results = tuner.fit()
    except ConfigError as e:
        printer(f"training.sweep: {e}")
        return 2
    rows = result_rows(results, list(spec.grid), exp_dir)
    csv_path, md_path = write_table(rows, exp_dir)
    printer(md_path.read_text(encoding="utf-8"))
    done = sum(r["status"] == "done" for r in rows)
    restarts = sum(int(r["restarts"] or 0) for r in rows)
    printer(f"{done}/{len(rows)} trials finished ({restarts} restarts); wrote {csv_path}")
    if any(r["status"] == "unfinished" for r in rows):
        printer(f"go on with: python -m training.sweep --config {args.config} --out {args.out} "
                f"--ray {args.ray} --resume")  # fmt: skip
    return 0 if done == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
