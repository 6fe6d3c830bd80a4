r"""Paired evaluation of frontier selectors: the paper's Table 3 and Fig. 10-11.

Usage::

    python -m training.evaluate --methods all --profile paper --densities low,medium,high \\
        --episodes 100 --seed 0 --workers 2 --out runs/eval_paper [--model model.onnx]

Paired design: episode ``k`` of density ``d`` runs on the world and start of seed
``episode_seed(S, d, k)``, a function of the base seed, the density and ``k`` only, so every
method sees exactly the same worlds (inside ``training.seeds.EVALUATION``). Each episode is
one process-pool task (``--workers``) or one Ray task (``--ray ADDRESS``, optional extra).

Outputs in ``--out``: ``episodes.csv`` (one row per method x episode), ``summary.json``
(``{density: {method: {mean, std, n, ci95, ratio_to_nearest, p_vs_nearest}}}``, metres),
``summary.md`` (Table 3 layout, the paper's numbers beside ours for ``--profile paper``),
``curves.json`` (explored fraction against distance per episode), ``trajectories.json``
(episode 0 of each density, every method), ``run.json`` (the methods, model, policy view
count, seeds and wall time of the run) and the PNG figures of ``training.eval_plots``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Final

import numpy as np
from tqdm import tqdm

from flightstack.core.errors import ConfigError
from flightstack.core.profiles import check_density, check_profile
from flightstack.exploration.observation import DEFAULT_VIEWS, check_views
from flightstack.policy.registry import REFERENCE_NAMES, SELECTOR_NAMES
from training import cluster, eval_plots
from training.eval_stats import (
    method_order,
    paired_vs_nearest,
    summarise,
    summary_markdown,
    write_episodes_csv,
)
from training.eval_tasks import (
    EpisodeOutcome,
    EvalTask,
    episode_seed,
    make_tasks,
    run_episode,
    run_task,
)

__all__ = [
    "EpisodeOutcome",
    "EvalTask",
    "episode_seed",
    "main",
    "make_tasks",
    "run_episode",
    "run_local",
    "run_ray",
    "run_task",
]

HEURISTICS: Final[tuple[str, ...]] = tuple(n for n in SELECTOR_NAMES if n != "policy")


def run_local(
    tasks: Sequence[EvalTask], workers: int, timeout_s: float, progress: bool = True
) -> list[EpisodeOutcome]:
    """Run the tasks in this process (``workers <= 1``) or a spawn-based process pool.

    Returns:
        The outcomes in the order of ``tasks``, whatever order they finished in.
    """
    bar = tqdm(total=len(tasks), desc="episodes", disable=not progress, file=sys.stderr)
    if workers <= 1:
        out: list[EpisodeOutcome] = []
        for t in tasks:
            out.append(run_task(t))
            bar.update()
        bar.close()
        return out
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(run_task, t): i for i, t in enumerate(tasks)}
        done: dict[int, EpisodeOutcome] = {}
        for fut in as_completed(futures, timeout=timeout_s):
            done[futures[fut]] = fut.result()
            bar.update()
    bar.close()
    return [done[i] for i in range(len(tasks))]


def run_ray(
    tasks: Sequence[EvalTask], address: str, timeout_s: float, progress: bool = True
) -> list[EpisodeOutcome]:
    """One Ray task per episode on the cluster at ``address`` (``training.cluster``).

    Returns:
        The outcomes in the order of ``tasks`` (as ``run_local``).
    """
    # A worker's current directory is not ours: the model path it is given is absolute.
    absolute = [
        dataclasses.replace(t, model_path=str(Path(t.model_path).resolve())) if t.model_path else t
        for t in tasks
    ]
    return cluster.ray_map(run_task, absolute, address, timeout_s, progress, desc="episodes")


def _best_method(summary: dict[str, dict[str, dict[str, Any]]]) -> str | None:
    """The method (not Nearest, not the omniscient reference) with the lowest mean."""
    means: dict[str, list[float]] = {}
    for methods in summary.values():
        for m, e in methods.items():
            means.setdefault(m, []).append(e["mean"])
    ranked = sorted(
        (float(np.mean(v)), m) for m, v in means.items() if m not in ("nearest", "omniscient")
    )
    return ranked[0][1] if ranked else None


def _trajectories(outcomes: Iterable[EpisodeOutcome]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for o in outcomes:
        if o.trajectory is None or o.world is None:
            continue
        rec = out.setdefault(o.row.density, {**o.world, "paths": {}, "lengths": {}})
        rec["paths"][o.row.method] = o.trajectory
        rec["lengths"][o.row.method] = o.row.path_length_m
    return out


def _curves(outcomes: Iterable[EpisodeOutcome]) -> dict[str, dict[str, list[Any]]]:
    out: dict[str, dict[str, list[Any]]] = {}
    for o in sorted(outcomes, key=lambda o: o.row.episode):
        out.setdefault(o.row.density, {}).setdefault(o.row.method, []).append(list(o.curve))
    return out


def write_outputs(
    outcomes: Sequence[EpisodeOutcome], out_dir: Path, profile: str, plots: bool = True
) -> dict[str, dict[str, dict[str, Any]]]:
    """Write every output file; returns the summary."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [o.row for o in outcomes]
    write_episodes_csv(out_dir / "episodes.csv", rows)
    summary = summarise(rows)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    md = summary_markdown(summary, paired_vs_nearest(rows), profile=profile)
    (out_dir / "summary.md").write_text(md, encoding="utf-8")
    curves = _curves(outcomes)
    trajectories = _trajectories(outcomes)
    (out_dir / "curves.json").write_text(json.dumps(curves), encoding="utf-8")
    (out_dir / "trajectories.json").write_text(json.dumps(trajectories), encoding="utf-8")
    if plots:
        eval_plots.plot_path_length_bars(summary, out_dir / "path_length_bars.png")
        eval_plots.plot_coverage(curves, out_dir / "coverage_vs_distance.png")
        best = _best_method(summary)
        shown = [m for m in (best, "nearest") if m is not None]
        eval_plots.plot_trajectories(trajectories, shown, out_dir / "trajectories.png")
    return summary


def write_run_record(
    args: argparse.Namespace, methods: Sequence[str], densities: Sequence[str], wall_s: float
) -> None:
    """``run.json``: what was evaluated and how (the model, its view count, the seeds)."""
    record = {
        "methods": list(methods),
        "densities": list(densities),
        "episodes": args.episodes,
        "seed": args.seed,
        "profile": args.profile,
        "model": args.model,
        "policy_views": args.policy_views if "policy" in methods else None,
        "max_steps": args.max_steps,
        "arena_side_m": args.arena_side_m,
        "workers": None if args.ray else args.workers,
        "ray": args.ray,
        "wall_s": wall_s,
    }
    (args.out / "run.json").write_text(json.dumps(record, indent=2), encoding="utf-8")


def _methods(text: str, model: str | None) -> list[str]:
    if text == "all":
        names = list(HEURISTICS) + (["policy"] if model else [])
    else:
        names = [m.strip() for m in text.split(",") if m.strip()]
    known = SELECTOR_NAMES + REFERENCE_NAMES
    for m in names:
        if m not in known:
            raise ConfigError(f"unknown method {m!r}; expected 'all' or some of {known}")
    if "policy" in names and not model:
        raise ConfigError("method 'policy' needs --model PATH")
    return method_order(dict.fromkeys(names))


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(
        prog="python -m training.evaluate", description=__doc__.split("\n")[0]
    )
    p.add_argument(
        "--methods", default="all", help="comma list of methods, or 'all' (default: %(default)s)"
    )
    p.add_argument(
        "--profile", default="default", help="paper | default | arena (default: %(default)s)"
    )
    p.add_argument(
        "--densities",
        default="low,medium,high",
        help="comma list of densities (default: %(default)s)",
    )
    p.add_argument(
        "--episodes", type=int, default=100, help="episodes per density (default: %(default)s)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="base seed of the paired worlds (default: %(default)s)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="worker processes, 1 = in-process (default: %(default)s)",
    )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument(
        "--model",
        default=None,
        help="ONNX model for the 'policy' method (default: none; 'all' then omits policy)",
    )
    p.add_argument(
        "--policy-views",
        type=int,
        default=DEFAULT_VIEWS,
        help="symmetric views the policy averages over: 1, 2, 4 or 8 (default: %(default)s)",
    )
    p.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="decision cap per episode, steps (default: the profile's)",
    )
    p.add_argument(
        "--arena-side-m",
        type=float,
        default=None,
        help="rescale the profile's forest to this side at the same pole density, m "
        "(default: the profile's)",
    )
    p.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run one Ray task per episode instead of the process pool: 'local' (a private "
        "one-node Ray for this run), 'auto' (the cluster this machine joined) or the head's "
        "HOST:PORT (default: none, --workers processes)",
    )
    p.add_argument(
        "--timeout-s",
        type=float,
        default=6 * 3600.0,
        help="wall-clock cap, s (default: %(default)s)",
    )
    p.add_argument("--no-plots", action="store_true", help="write the tables only, no figures")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None, printer: Callable[[str], None] = print) -> int:
    """Run the evaluation described by ``argv``; returns the exit status."""
    args = parse_args(argv)
    profile = check_profile(args.profile)
    densities = [check_density(d.strip()) for d in args.densities.split(",") if d.strip()]
    methods = _methods(args.methods, args.model)
    if args.episodes < 1:
        raise ConfigError("--episodes must be >= 1")
    tasks = make_tasks(
        methods,
        densities,
        args.episodes,
        args.seed,
        profile,
        max_steps=args.max_steps,
        model_path=args.model,
        policy_views=check_views(args.policy_views),
        arena_side_m=args.arena_side_m,
    )
    start = time.perf_counter()
    if args.ray:
        outcomes = run_ray(tasks, args.ray, args.timeout_s, not args.no_progress)
    else:
        outcomes = run_local(tasks, args.workers, args.timeout_s, not args.no_progress)
    wall = time.perf_counter() - start
    write_outputs(outcomes, args.out, profile, plots=not args.no_plots)
    write_run_record(args, methods, densities, wall)
    printer((args.out / "summary.md").read_text(encoding="utf-8"))
    where = f"Ray cluster {args.ray}" if args.ray else f"{args.workers} workers"
    printer(
        f"{len(tasks)} episodes ({len(methods)} methods x {len(densities)} densities x "
        f"{args.episodes}) in {wall:.1f} s wall on {where}; wrote {args.out}"
    )
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except ConfigError as e:  # bad input: one line, no traceback
        sys.stderr.write(f"training.evaluate: {e}\n")
        sys.exit(2)
