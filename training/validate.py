r"""Compare exported models on the validation worlds: the model selection step.

Usage::

    python -m training.validate models/frontier_policy.onnx runs/NAME/eval_81920.onnx \\
        --worlds 300 --views 2 --workers 2 --out runs/NAME/validation.json

Every model runs the same worlds: the first ``--worlds`` seeds of
``training.seeds.VALIDATION`` after ``--skip`` (never trained on, never used by the final
evaluation; skip a run's own validation worlds to compare a snapshot picked on them), the
density cycling low / medium / high with the seed, the default profile's env, the
evaluator's episode (``training.evaluate.run_episode``), one world and model per task of a
process pool (``--workers``) or of a Ray cluster (``--ray ADDRESS``). It prints each
model's mean total path (m), per density too, and the paired difference to the first model
with its standard error, so a checkpoint is chosen here and scored on the test worlds only
once. ``--baseline nearest`` (or any heuristic of the registry) runs that selector on the
same worlds and reports each model's mean path as a ratio of the baseline's, overall and per
density: the figure the project's targets are stated in (e.g. at most 0.88x Nearest).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.core.errors import ConfigError, PolicyError
from flightstack.core.profiles import DENSITIES, check_profile
from flightstack.exploration.observation import DEFAULT_VIEWS, check_views
from training.evaluate import HEURISTICS, EvalTask, run_local, run_ray
from training.seeds import validation_seeds


def density_of(seed: int) -> str:
    """The density a validation world is run at (cycling with the seed)."""
    return DENSITIES[seed % len(DENSITIES)]


def make_tasks(
    models: Sequence[Path],
    worlds: int,
    views: int,
    profile: str = "default",
    baseline: str | None = None,
    skip: int = 0,
) -> list[EvalTask]:
    """One policy episode per (world, model), world-major so a partial run stays paired.

    With ``baseline`` (a heuristic's registry name) each world also gets one episode of that
    selector, after the models' episodes of the world. ``skip``: leave out the first
    validation worlds (``validation_seeds``).
    """
    tasks: list[EvalTask] = []
    for k, seed in enumerate(validation_seeds(worlds, skip)):
        tasks += [
            EvalTask(
                "policy",
                density_of(seed),
                k,
                seed,
                profile,
                model_path=str(model),
                policy_views=views,
            )
            for model in models
        ]
        if baseline is not None:
            tasks.append(EvalTask(baseline, density_of(seed), k, seed, profile))
    return tasks


def by_density(values: Sequence[float], seeds: Sequence[int]) -> dict[str, float]:
    """Mean of ``values`` per density of their validation worlds, m."""
    return {
        d: float(np.mean([v for v, s in zip(values, seeds, strict=True) if density_of(s) == d]))
        for d in DENSITIES
        if any(density_of(s) == d for s in seeds)
    }


def paired(a: Sequence[float], b: Sequence[float]) -> tuple[float, float]:
    """Mean and standard error of ``b - a`` over paired episodes, m."""
    d = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
    se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else math.nan
    return float(d.mean()), se


def summarise(
    models: Sequence[Path],
    seeds: Sequence[int],
    paths: dict[str, list[float]],
    baseline: tuple[str, list[float]] | None = None,
) -> dict[str, Any]:
    """The JSON summary: per-model paths, means, per-density means and paired differences.

    Args:
        models: The models, the first being the base of the paired differences.
        seeds: The validation worlds, in episode order.
        paths: Total path per model (its ``str``) and world, m.
        baseline: The baseline selector's name and its path per world, m; each model then
            gets ``ratio_to_baseline`` (its mean over the baseline's) and per density.
    """
    first = str(models[0])
    out: dict[str, Any] = {"seeds": list(seeds), "densities": [density_of(s) for s in seeds]}
    base_density: dict[str, float] = {}
    if baseline is not None:
        name, base_paths = baseline
        base_density = by_density(base_paths, seeds)
        out["baseline"] = {
            "method": name,
            "path_m": base_paths,
            "mean_path_m": float(np.mean(base_paths)),
            "mean_path_m_by_density": base_density,
        }
    rows = {}
    for model in map(str, models):
        diff, se = paired(paths[first], paths[model])
        row: dict[str, Any] = {
            "path_m": paths[model],
            "mean_path_m": float(np.mean(paths[model])),
            "mean_path_m_by_density": by_density(paths[model], seeds),
            "paired_diff_to_first_m": diff,
            "paired_diff_se_m": se,
        }
        if baseline is not None:
            row["ratio_to_baseline"] = row["mean_path_m"] / out["baseline"]["mean_path_m"]
            row["ratio_to_baseline_by_density"] = {
                d: v / base_density[d] for d, v in row["mean_path_m_by_density"].items()
            }
        rows[model] = row
    out["models"] = rows
    return out


def report(summary: dict[str, Any], printer: Callable[[str], None] = print) -> None:
    """Print one line per model (and one for the baseline, when there is one)."""
    base = summary.get("baseline")
    if base is not None:
        dens = " / ".join(f"{v:.2f}" for v in base["mean_path_m_by_density"].values())
        printer(f"baseline {base['method']}: mean {base['mean_path_m']:.2f} m ({dens})")
    for model, row in summary["models"].items():
        dens = " / ".join(f"{v:.2f}" for v in row["mean_path_m_by_density"].values())
        line = (
            f"{model}: mean {row['mean_path_m']:.2f} m ({dens}), "
            f"vs first {row['paired_diff_to_first_m']:+.2f} +- {row['paired_diff_se_m']:.2f} m"
        )
        if base is not None:
            ratios = " / ".join(f"{v:.3f}" for v in row["ratio_to_baseline_by_density"].values())
            line += f", {row['ratio_to_baseline']:.3f}x {base['method']} ({ratios})"
        printer(line)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line."""
    parser = argparse.ArgumentParser(
        prog="python -m training.validate", description=__doc__.split("\n")[0]
    )
    parser.add_argument("models", type=Path, nargs="+", help="ONNX models; the first is the base")
    parser.add_argument(
        "--worlds", type=int, default=300, help="validation worlds (default: %(default)s)"
    )
    parser.add_argument(
        "--skip",
        type=int,
        default=0,
        help="leave out the first validation worlds, e.g. a run's own --eval-episodes that a "
        "snapshot was picked on (default: %(default)s)",
    )
    parser.add_argument(
        "--views",
        type=int,
        default=DEFAULT_VIEWS,
        help="symmetric views the policy averages: 1, 2, 4 or 8 (default: %(default)s)",
    )
    parser.add_argument(
        "--profile", default="default", help="paper | default | arena (default: %(default)s)"
    )
    parser.add_argument(
        "--baseline",
        default=None,
        metavar="METHOD",
        help="also run this heuristic (e.g. nearest) on the same worlds and report each "
        "model's path as a ratio of its path (default: none)",
    )
    parser.add_argument(
        "--workers", type=int, default=1, help="worker processes (default: %(default)s)"
    )
    parser.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run one Ray task per (world, model) episode instead of --workers processes: "
        "'local', 'auto' or the head's HOST:PORT (training.cluster; default: none)",
    )
    parser.add_argument(
        "--timeout-s", type=float, default=7200.0, help="wall-clock cap, s (default: %(default)s)"
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="write the JSON summary here (default: print only)"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None, printer: Callable[[str], None] = print) -> int:
    """Command-line entry point; returns the exit status."""
    args = parse_args(argv)
    start = time.perf_counter()
    try:
        check_profile(args.profile)
        check_views(args.views, "--views")
        missing = [str(m) for m in args.models if not m.is_file()]
        if missing:
            raise ConfigError(f"no such model: {', '.join(missing)}")
        if len(set(map(str, args.models))) != len(args.models):
            raise ConfigError("a model is named twice")
        if args.baseline is not None and args.baseline not in HEURISTICS:
            raise ConfigError(
                f"--baseline must be one of {', '.join(sorted(HEURISTICS))}, got {args.baseline!r}"
            )
        seeds = validation_seeds(args.worlds, args.skip)
        tasks = make_tasks(
            args.models, args.worlds, args.views, args.profile, args.baseline, args.skip
        )
        if args.ray:
            outcomes = run_ray(tasks, args.ray, args.timeout_s, progress=not args.no_progress)
        else:
            outcomes = run_local(tasks, args.workers, args.timeout_s, not args.no_progress)
    except (ConfigError, PolicyError) as e:
        printer(f"validate: {e}")
        return 1
    paths: dict[str, list[float]] = {str(m): [math.nan] * len(seeds) for m in args.models}
    base_paths = [math.nan] * len(seeds)
    for task, outcome in zip(tasks, outcomes, strict=True):
        if task.method == "policy":
            paths[str(task.model_path)][task.episode] = outcome.row.path_length_m
        else:
            base_paths[task.episode] = outcome.row.path_length_m
    baseline = (args.baseline, base_paths) if args.baseline is not None else None
    summary = summarise(args.models, seeds, paths, baseline)
    summary.update(
        views=args.views, profile=args.profile, skip=args.skip, wall_s=time.perf_counter() - start
    )
    summary["ray"] = args.ray
    report(summary, printer)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(summary, indent=1))
        printer(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
