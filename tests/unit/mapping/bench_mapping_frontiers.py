"""Benchmark of scan integration and frontier detection (a script, not a test).

Run: ``python tests/unit/mapping/bench_mapping_frontiers.py`` (one core is enough). Prints
p50/p90 over a few hundred runs after warm-up, measured with ``time.perf_counter``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from flightstack.core.types import GridSpec, Pose, RangeScan
from flightstack.exploration.frontiers import FrontierConfig, detect_frontiers
from flightstack.mapping import MapperConfig, OccupancyGrid


def cast_to_poles(
    poles_xy: np.ndarray, radius_m: float, origin_xy: tuple[float, float], angles: np.ndarray
) -> np.ndarray:
    """Distance along each world-frame ray to the first pole surface (inf = none)."""
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    rel = poles_xy - np.asarray(origin_xy)
    b = d @ rel.T
    c = np.sum(rel * rel, axis=1) - radius_m**2
    disc = b * b - c
    t = b - np.sqrt(np.maximum(disc, 0.0))
    t = np.where((disc >= 0.0) & (t > 0.0), t, np.inf)
    return np.asarray(t.min(axis=1))


def lidar_scan(poles: np.ndarray, pose: Pose, rng: np.random.Generator) -> RangeScan:
    angles = np.linspace(-np.pi, np.pi, 720)
    dist = cast_to_poles(poles, 0.25, pose.xy, angles + pose.yaw)
    dist = dist + rng.normal(0.0, 0.01, dist.shape)
    return RangeScan.from_readings(angles, dist, 30.0, 0.04)


def half_explored(rng: np.random.Generator, scans: int = 10) -> tuple[OccupancyGrid, Pose]:
    poles = rng.uniform(-10.0, 10.0, (40, 2))
    grid = OccupancyGrid(GridSpec.centered(20.0, 0.1), MapperConfig.for_profile("default"))
    pose = Pose(0.0, 0.0)
    for _ in range(scans):
        while True:
            xy = rng.uniform(-8.0, 8.0, 2)
            if np.min(np.hypot(*(poles - xy).T)) > 1.0:
                break
        pose = Pose(float(xy[0]), float(xy[1]))
        grid.integrate(lidar_scan(poles, pose, rng), pose)
    return grid, pose


def timeit(fn: Callable[[], object], runs: int) -> tuple[float, float]:
    for _ in range(20):
        fn()
    samples = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    ms = np.array(samples) * 1e3
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 90))


def main() -> None:
    rng = np.random.default_rng(7)
    angles = np.linspace(-np.pi, np.pi, 720)
    open_scan = RangeScan.from_readings(angles, np.full(720, np.inf), 3.0)
    for label, spec in (
        ("200x200 @0.10 m", GridSpec.centered(20.0, 0.1)),
        ("1000x1000 @0.02 m", GridSpec.centered(20.0, 0.02)),
        ("2000x2000 @0.01 m", GridSpec.centered(20.0, 0.01)),
    ):
        grid = OccupancyGrid(spec, MapperConfig())
        p50, p90 = timeit(lambda g=grid: g.integrate(open_scan, Pose(0.1, 0.2, yaw=0.3)), 300)
        print(f"integrate 720-beam 3 m scan, {label}: p50 {p50:.3f} ms, p90 {p90:.3f} ms")
    paper = OccupancyGrid(GridSpec.centered(20.0, 0.1), MapperConfig.for_profile("paper"))
    p50, p90 = timeit(lambda: paper.integrate(open_scan, Pose(0.1, 0.2)), 300)
    print(f"integrate, paper profile (3 fusions), 200x200: p50 {p50:.3f} ms, p90 {p90:.3f} ms")
    grid, pose = half_explored(rng)
    states = grid.states()
    for profile in ("paper", "default", "arena"):
        cfg = FrontierConfig.for_profile(profile)
        found = detect_frontiers(states, grid.spec, cfg, robot_xy=pose.xy)
        p50, p90 = timeit(
            lambda c=cfg: detect_frontiers(states, grid.spec, c, robot_xy=pose.xy), 300
        )
        print(
            f"detect_frontiers {profile}, half-explored 200x200 (known "
            f"{grid.known_fraction():.2f}, {len(found)} frontiers): p50 {p50:.3f} ms, "
            f"p90 {p90:.3f} ms"
        )
    p50, p90 = timeit(grid.states, 300)
    print(f"states() snapshot (cached per version): p50 {p50 * 1e3:.2f} us")


if __name__ == "__main__":
    main()
