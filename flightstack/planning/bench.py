"""Planner benchmark on synthetic half-explored pole maps; prints measured figures.

Run: ``python -m flightstack.planning.bench [--repeats N] [--seed S]``. One core, wall-clock
``time.perf_counter``; the first (compiling) call is excluded. The map is a forest of random
poles (0.25 m radius, 0.1 poles per m², i.e. 40 poles in 20x20 m), known within 3 m of
random scan points plus a chain of scan points along the diagonal, until half of it is known.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from flightstack.core.types import GridSpec
from flightstack.mapping import CellState
from flightstack.planning.astar import astar, distance_field
from flightstack.planning.config import PlannerConfig
from flightstack.planning.inflation import traversable_mask
from flightstack.planning.planner import plan
from flightstack.planning.shortcut import shortcut


def synthetic_map(
    side_cells: int,
    rng: np.random.Generator,
    *,
    resolution_m: float = 0.1,
    poles_per_m2: float = 0.1,
    pole_radius_m: float = 0.25,
    sensor_range_m: float = 3.0,
    known_fraction: float = 0.5,
) -> tuple[npt.NDArray[np.int8], GridSpec]:
    """A half-explored pole forest as an int8 ``CellState`` grid.

    Args:
        side_cells: Grid side, cells.
        rng: Source of randomness.
        resolution_m: Cell side, m.
        poles_per_m2: Pole density, 1/m².
        pole_radius_m: Pole radius, m.
        sensor_range_m: Radius of the known disc around each scan point, m.
        known_fraction: Stop adding scan points once this fraction is known.

    Returns:
        (states, spec) with the grid's lower-left corner at the world origin.
    """
    spec = GridSpec(0.0, 0.0, resolution_m, side_cells, side_cells)
    side_m = spec.width_m
    poles = rng.uniform(0.0, side_m, size=(round(poles_per_m2 * side_m**2), 2))
    pole_mask = np.zeros(spec.shape, dtype=bool)
    rows, cols = spec.world_to_cell(poles[:, 0], poles[:, 1])
    pole_mask[np.clip(rows, 0, side_cells - 1), np.clip(cols, 0, side_cells - 1)] = True
    pole_dist_m = ndimage.distance_transform_edt(~pole_mask) * resolution_m
    occupied = pole_dist_m <= pole_radius_m
    chain = np.linspace(0.5, side_m - 0.5, max(2, int(side_m / 2.0)))
    scan_xy = [np.stack([chain, chain], axis=1) + rng.normal(0.0, 0.5, size=(chain.size, 2))]
    seen = np.zeros(spec.shape, dtype=bool)
    while True:
        pts = np.clip(np.concatenate(scan_xy), 0.0, side_m - 1e-6)
        seen[:] = False
        r, c = spec.world_to_cell(pts[:, 0], pts[:, 1])
        seen[r, c] = True
        known = ndimage.distance_transform_edt(~seen) * resolution_m <= sensor_range_m
        if known.mean() >= known_fraction:
            break
        scan_xy.append(rng.uniform(0.0, side_m, size=(max(1, int(side_m / 20.0)), 2)))
    states = np.full(spec.shape, CellState.UNKNOWN, dtype=np.int8)
    states[known] = CellState.FREE
    states[known & occupied] = CellState.OCCUPIED
    return states, spec


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # compile / warm caches
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _corner_cells(states: npt.NDArray[np.int8], spec: GridSpec) -> tuple[tuple[int, int], ...]:
    trav = traversable_mask(states, spec, PlannerConfig())
    free = np.argwhere(trav)
    start = free[np.argmin(free.sum(axis=1))]
    field = distance_field(trav, (int(start[0]), int(start[1])))
    reach = np.argwhere(np.isfinite(field))
    goal = reach[np.argmax(reach.sum(axis=1))]
    return (int(start[0]), int(start[1])), (int(goal[0]), int(goal[1]))


def bench_size(side_cells: int, resolution_m: float, repeats: int, seed: int) -> dict[str, float]:
    """Median timings (ms) of the planner pieces on one synthetic map of the given side."""
    states, spec = synthetic_map(side_cells, np.random.default_rng(seed), resolution_m=resolution_m)
    config = PlannerConfig()
    start, goal = _corner_cells(states, spec)
    start_xy, goal_xy = spec.center_of(*start), spec.center_of(*goal)
    trav = traversable_mask(states, spec, config, start_cell=start)
    cells = astar(trav, start, goal)
    path = plan(states, spec, start_xy, goal_xy, config)
    return {
        "path_m": path.length_m,
        "traversable_mask": _median_ms(
            lambda: traversable_mask(states, spec, config, start_cell=start), repeats
        ),
        "astar": _median_ms(lambda: astar(trav, start, goal), repeats),
        "astar_uniform": _median_ms(lambda: astar(trav, start, goal, uniform_cost=True), repeats),
        "plan": _median_ms(lambda: plan(states, spec, start_xy, goal_xy, config), repeats),
        "distance_field": _median_ms(lambda: distance_field(trav, start), repeats),
        "shortcut": _median_ms(lambda: shortcut(cells, trav), repeats),
    }


_SCENARIOS = (
    ("200@0.1m", 200, 0.1),  # the paper's 20x20 m arena
    ("1000@0.1m", 1000, 0.1),  # a 100x100 m forest, same pole density
    ("1000@0.02m", 1000, 0.02),  # the 20x20 m arena at 5x the resolution
)


def main() -> None:
    """Print the benchmark table: medians in ms, and each large map's ratio to the 200x200."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--repeats",
        type=int,
        default=30,
        help="timed runs of each case, a count (default: %(default)s)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="world seed, an integer (default: %(default)s)"
    )
    args = parser.parse_args()
    results = [bench_size(n, res, args.repeats, args.seed) for _, n, res in _SCENARIOS]
    head = "".join(f"{name:>13s}" for name, _, _ in _SCENARIOS)
    print(f"{'':18s}{head}" + "".join(f"{'x ' + name:>14s}" for name, _, _ in _SCENARIOS[1:]))
    for key in results[0]:
        values = [r[key] for r in results]
        ratios = "".join(f"{v / values[0]:13.1f}x" for v in values[1:])
        unit = "m" if key == "path_m" else "ms"
        print(f"{key + ' (' + unit + ')':18s}" + "".join(f"{v:13.3f}" for v in values) + ratios)


if __name__ == "__main__":
    main()
