"""Benchmark: ``FrontierSelection-v0`` steps per second on one core, per density.

Usage::

    python -m training.bench_env [--profile default] [--steps 400] [--json]

A step is the whole decision: plan to the chosen frontier, teleport, lidar scan, map update,
traversable mask and components, frontier detection and encoding. Actions are drawn
uniformly among the valid slots (``action_masks``) with a seeded generator; resets are not
timed. ``--json`` prints one object ``{"low": x, "medium": y, "high": z}`` (steps/s).
The target is >= 300 steps/s at 200x200.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence

import numpy as np

from flightstack.core.profiles import DENSITIES
from training.env import FrontierSelectionEnv


def bench_density(profile: str, density: str, steps: int, seed: int) -> dict[str, float]:
    """Time ``steps`` env steps on ``density``; returns steps/s and the per-step time."""
    env = FrontierSelectionEnv(profile=profile, density=density)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    for _ in range(5):  # warm-up: compile and fill caches
        env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
    env.reset(seed=seed + 1)
    timed = 0.0
    done = 0
    episode = 1
    while done < steps:
        action = int(rng.choice(np.flatnonzero(env.action_masks())))
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        timed += time.perf_counter() - start
        done += 1
        if terminated or truncated:
            episode += 1
            env.reset(seed=seed + episode)
    return {"steps_per_s": done / timed, "ms_per_step": 1e3 * timed / done, "episodes": episode}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print the figures."""
    p = argparse.ArgumentParser(prog="python -m training.bench_env", description=__doc__)
    p.add_argument(
        "--profile", default="default", help="paper | default | arena (default: %(default)s)"
    )
    p.add_argument(
        "--steps", type=int, default=400, help="timed env steps per density (default: %(default)s)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the worlds and actions (default: %(default)s)"
    )
    p.add_argument("--json", action="store_true", help="print only {density: steps/s}")
    args = p.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as specified
    results = {d: bench_density(args.profile, d, args.steps, args.seed) for d in DENSITIES}
    if args.json:
        print(json.dumps({d: round(r["steps_per_s"], 1) for d, r in results.items()}))
        return 0
    print(f"FrontierSelection-v0, profile {args.profile}, 200x200 map, one core")
    for d, r in results.items():
        print(f"  {d:>6}: {r['steps_per_s']:7.1f} steps/s ({r['ms_per_step']:.2f} ms/step)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
