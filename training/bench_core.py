"""Benchmark of the exploration core on one core: integrate, frontiers, encode, plan.

``python -m training.bench_core [--json] [--repeats N]`` (it was ``flightstack.bench``; it
builds its map from the emulator's world and lidar, which only ``training`` may combine with
the flight stack)

The map is realistic: a seeded 40-pole 20x20 m forest (profile ``default``, density
``medium``), explored by greedy nearest-frontier stops with the 720-beam lidar until about half
of it is known. The same scans at the same poses are integrated at 200x200 (0.1 m cells) and
at 1000x1000 (0.02 m cells), so the 1000 figure shows how each stage scales with resolution
on one map (25x the cells, 5x the cells per beam). Stages:

* ``integrate_ms``: one 720-beam, 3 m scan into the grid;
* ``frontiers_ms``: frontier detection (clusters, split, goals) given the traversable mask;
* ``traversable_ms``: obstacle inflation and the traversable mask;
* ``encode_ms``: the 5-channel observation and features at the policy's 200x200 input;
* ``plan_ms``: A* between the two known free cells farthest apart (corner to corner).

The process pins itself to one CPU and numba to one thread before timing.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from flightstack.core.types import GridSpec, Pose, RangeScan
from flightstack.exploration.frontiers import FrontierConfig, detect_frontiers
from flightstack.exploration.observation import ObservationSpec, encode
from flightstack.mapping import MapperConfig, OccupancyGrid
from flightstack.planning import PlannerConfig, astar, traversable_mask
from training.demo import _load_sim, _nearest

TARGETS_200_MS = {"integrate_ms": 1.0, "frontiers_ms": 2.0, "encode_ms": 2.0, "plan_ms": 5.0}
SCALE_LIMIT = 30.0


def _pin_one_core() -> None:
    """Run on a single CPU so the figures mean 'one core'."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):
        pass


def _half_explored(
    seed: int,
) -> tuple[OccupancyGrid, list[tuple[Pose, RangeScan]], Any, Any]:
    """Explore the seeded medium world greedily at 0.1 m until about half of it is known.

    Returns:
        The 200x200 grid, the (pose, scan) pairs that built it, the world and the lidar.
    """
    world, lidar = _load_sim("default", "medium", seed)
    spec = GridSpec.centered(world.arena_side_m, 0.1)
    grid = OccupancyGrid(spec, MapperConfig.for_profile("default"))
    fcfg = FrontierConfig.for_profile("default")
    pcfg = PlannerConfig.for_profile("default")
    rng = np.random.default_rng(seed)
    pose = Pose(world.start.x, world.start.y, world.start.z)
    history: list[tuple[Pose, RangeScan]] = []
    for _ in range(60):
        scan = lidar.scan(world, pose, rng)
        history.append((pose, scan))
        grid.integrate(scan, pose)
        if grid.known_fraction() >= 0.5:
            break
        states = grid.states()
        start = spec.cell_of(pose.x, pose.y)
        trav = traversable_mask(states, spec, pcfg, start_cell=start)
        frontiers = detect_frontiers(states, spec, fcfg, robot_xy=pose.xy, traversable=trav)
        if not frontiers:
            break
        goal = frontiers[_nearest(frontiers, pose)]
        pose = Pose(goal.goal_xy[0], goal.goal_xy[1], pose.z)
    return grid, history, world, lidar


def _rasterise(cells: int, history: list[tuple[Pose, RangeScan]], side_m: float) -> OccupancyGrid:
    """The same scans, at the same poses, integrated into a ``cells`` x ``cells`` grid."""
    grid = OccupancyGrid(
        GridSpec.centered(side_m, side_m / cells), MapperConfig.for_profile("default")
    )
    for pose, scan in history:
        grid.integrate(scan, pose)
    return grid


def _timeit(fn: Callable[[], object], repeats: int) -> dict[str, float]:
    """p50 and p99 of ``fn`` in milliseconds after two warm-up calls."""
    fn()
    fn()
    samples = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples[i] = (time.perf_counter() - t0) * 1e3
    return {
        "p50": round(float(np.percentile(samples, 50)), 4),
        "p99": round(float(np.percentile(samples, 99)), 4),
    }


def _corner_cells(trav: np.ndarray) -> tuple[tuple[int, int], tuple[int, int]]:
    """The traversable cells nearest the lower-left and upper-right grid corners."""
    rows, cols = np.nonzero(trav)
    s = rows + cols
    lo, hi = int(np.argmin(s)), int(np.argmax(s))
    return (int(rows[lo]), int(cols[lo])), (int(rows[hi]), int(cols[hi]))


def bench_size(
    cells: int, repeats: int, explored: tuple[OccupancyGrid, list[tuple[Pose, RangeScan]], Any, Any]
) -> dict[str, Any]:
    """Time every stage on the half-explored map rasterised at ``cells`` x ``cells``."""
    _, history, world, lidar = explored
    grid = _rasterise(cells, history, world.arena_side_m)
    pose = history[-1][0]
    seed = 3
    spec = grid.spec
    fcfg = FrontierConfig.for_profile("default")
    pcfg = PlannerConfig.for_profile("default")
    scan = lidar.scan(world, pose, np.random.default_rng(seed))
    scratch = grid.copy()
    states = grid.states()
    start = spec.cell_of(pose.x, pose.y)
    trav = traversable_mask(states, spec, pcfg, start_cell=start)
    frontiers = detect_frontiers(states, spec, fcfg, robot_xy=pose.xy, traversable=trav)
    obs_spec = ObservationSpec()
    # Corner to corner within the robot's connected free space.
    from scipy import ndimage

    labels, _ = ndimage.label(trav, structure=np.ones((3, 3)))
    component = labels == labels[start]
    a, b = _corner_cells(component)
    plan_cells = astar(trav, a, b)
    out: dict[str, Any] = {
        "integrate_ms": _timeit(lambda: scratch.integrate(scan, pose), repeats),
        "traversable_ms": _timeit(
            lambda: traversable_mask(states, spec, pcfg, start_cell=start), repeats
        ),
        "frontiers_ms": _timeit(
            lambda: detect_frontiers(states, spec, fcfg, robot_xy=pose.xy, traversable=trav),
            repeats,
        ),
        "encode_ms": _timeit(lambda: encode(states, spec, frontiers, pose, obs_spec), repeats),
        "plan_ms": _timeit(lambda: astar(trav, a, b), max(10, repeats // 4)),
        "known_fraction": round(grid.known_fraction(), 3),
        "frontiers": len(frontiers),
        "plan_cells": len(plan_cells),
    }
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the figures (or one JSON object with ``--json``)."""
    parser = argparse.ArgumentParser(prog="python -m training.bench_core", description=__doc__)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--repeats",
        type=int,
        default=200,
        help="timed runs of each stage, a count (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    _pin_one_core()
    explored = _half_explored(seed=3)
    result = {str(n): bench_size(n, args.repeats, explored) for n in (200, 1000)}
    if args.json:
        print(json.dumps(result))
        return 0
    small, large = result["200"], result["1000"]
    print(
        f"{'stage':<16}{'200 p50':>10}{'200 p99':>10}{'1000 p50':>11}{'1000 p99':>11}"
        f"{'ratio':>8}{'target200':>11}"
    )
    for key in ("integrate_ms", "traversable_ms", "frontiers_ms", "encode_ms", "plan_ms"):
        ratio = large[key]["p50"] / max(small[key]["p50"], 1e-9)
        target = TARGETS_200_MS.get(key)
        print(
            f"{key:<16}{small[key]['p50']:>10.3f}{small[key]['p99']:>10.3f}"
            f"{large[key]['p50']:>11.3f}{large[key]['p99']:>11.3f}{ratio:>8.1f}"
            f"{'' if target is None else f'<= {target}':>11}"
        )
    print(
        f"map: known {small['known_fraction']:.2f} / {large['known_fraction']:.2f}, "
        f"frontiers {small['frontiers']} / {large['frontiers']}, "
        f"plan cells {small['plan_cells']} / {large['plan_cells']}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
