"""Exploration demo: greedy nearest-frontier exploration with teleport and lidar, one process.

``python -m training.demo --profile default --density medium --seed 0 --out DIR``

It proves the shared core end to end before any vehicle is involved: the world and the lidar
come from the emulator package (``sim_hil``), and every decision runs through the same mapping,
frontier, selection and planning code the training env and the executive use. It lives in
``training`` (it was ``flightstack.demo``) because that is the package allowed to use both the
emulator and the flight stack, as the training env does. It writes ``DIR/demo.png`` (final
map, trajectory, frontiers) and ``DIR/demo.json`` and prints coverage and path length.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightstack.core.profiles import DENSITIES, PROFILES
from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.exploration.frontiers import FrontierConfig, detect_frontiers
from flightstack.mapping import MapperConfig, OccupancyGrid
from flightstack.planning import PlannerConfig, astar, traversable_mask
from sim_hil.sensors import Lidar, LidarConfig
from sim_hil.world import World, world_for_seed

RESOLUTION_M = 0.1


@dataclass
class DemoResult:
    """What one demo episode produced.

    Attributes:
        path_length_m: Sum of planned path lengths, m.
        known_fraction: Fraction of grid cells known at the end.
        steps: Number of frontier decisions.
        trajectory: Visited (x, y) positions, m.
        wall_s: Wall time of the episode, s.
    """

    path_length_m: float = 0.0
    known_fraction: float = 0.0
    steps: int = 0
    trajectory: list[tuple[float, float]] = field(default_factory=list)
    wall_s: float = 0.0


def _load_sim(profile: str, density: str, seed: int) -> tuple[World, Lidar]:
    """The seed's world and the profile's lidar."""
    return world_for_seed(profile, density, seed), Lidar(LidarConfig.for_profile(profile))


def _nearest(frontiers: list[Frontier], pose: Pose) -> int:
    """Index of the frontier goal nearest to the pose (Euclidean, the paper's Eq. 4)."""
    d = [math.hypot(f.goal_xy[0] - pose.x, f.goal_xy[1] - pose.y) for f in frontiers]
    return int(np.argmin(d))


def _path_length_m(cells: np.ndarray, spec: GridSpec) -> float:
    """Metric length of a cell path, m."""
    if len(cells) < 2:
        return 0.0
    steps = np.diff(cells.astype(np.float64), axis=0)
    return float(np.hypot(steps[:, 0], steps[:, 1]).sum() * spec.resolution_m)


def run_demo(
    profile: str, density: str, seed: int, max_steps: int = 400
) -> tuple[DemoResult, OccupancyGrid, list[Frontier], World]:
    """Explore one seeded world greedily until no reachable frontier is left.

    Args:
        profile: ``paper``, ``default`` or ``arena``.
        density: ``low``, ``medium`` or ``high``.
        seed: World seed.
        max_steps: Decision cap.

    Returns:
        The result, the final grid, the frontiers left and the world.
    """
    t0 = time.perf_counter()
    world, lidar = _load_sim(profile, density, seed)
    rng = np.random.default_rng(seed)
    spec: GridSpec = world.grid_spec(RESOLUTION_M)
    grid = OccupancyGrid(spec, MapperConfig.for_profile(profile))
    fcfg = FrontierConfig.for_profile(profile)
    pcfg = PlannerConfig.for_profile(profile)
    pose = Pose(world.start.x, world.start.y, world.start.z, world.start.yaw)
    result = DemoResult(trajectory=[pose.xy])
    frontiers: list[Frontier] = []
    blocked_goals: set[tuple[int, int]] = set()
    while result.steps < max_steps:
        grid.integrate(lidar.scan(world, pose, rng), pose)
        states = grid.states()
        start = spec.cell_of(pose.x, pose.y)
        trav = traversable_mask(states, spec, pcfg, start_cell=start)
        frontiers = detect_frontiers(states, spec, fcfg, robot_xy=pose.xy, traversable=trav)
        frontiers = [f for f in frontiers if f.goal_cell not in blocked_goals]
        if not frontiers:
            break
        goal = frontiers[_nearest(frontiers, pose)]
        cells = astar(
            trav,
            start,
            goal.goal_cell,
            uniform_cost=pcfg.uniform_cost,
            allow_corner_cutting=pcfg.allow_corner_cutting,
        )
        if len(cells) < 2:
            blocked_goals.add(goal.goal_cell)
            continue
        result.path_length_m += _path_length_m(cells, spec)
        pose = Pose(goal.goal_xy[0], goal.goal_xy[1], pose.z, pose.yaw)
        result.trajectory.append(pose.xy)
        result.steps += 1
    result.known_fraction = grid.known_fraction()
    result.wall_s = time.perf_counter() - t0
    return result, grid, frontiers, world


def save_png(
    path: Path,
    grid: OccupancyGrid,
    result: DemoResult,
    frontiers: list[Frontier],
    world: World,
    title: str,
) -> None:
    """Write the final map with the trajectory, the remaining frontiers and the true poles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    spec = grid.spec
    states = grid.states()
    image = np.full((*states.shape, 3), 0.55)
    image[states == 0] = (1.0, 1.0, 1.0)
    image[states == 1] = (0.1, 0.1, 0.1)
    extent = (
        spec.origin_x,
        spec.origin_x + spec.width_m,
        spec.origin_y,
        spec.origin_y + spec.height_m,
    )
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.imshow(image, origin="lower", extent=extent, interpolation="nearest")
    for px, py in world.poles_xy:
        ax.add_patch(Circle((px, py), world.pole_radius_m, fill=False, color="tab:green", lw=0.8))
    traj = np.asarray(result.trajectory)
    ax.plot(traj[:, 0], traj[:, 1], "-o", color="tab:red", ms=3, lw=1.2, label="trajectory")
    if frontiers:
        fx = [f.goal_xy[0] for f in frontiers]
        fy = [f.goal_xy[1] for f in frontiers]
        ax.plot(fx, fy, "x", color="tab:blue", label="frontiers left")
    ax.set_title(title)
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the process exit code."""
    parser = argparse.ArgumentParser(prog="python -m training.demo", description=__doc__)
    parser.add_argument(
        "--profile",
        choices=PROFILES,
        default="default",
        help="world and sensor profile (default: %(default)s)",
    )
    parser.add_argument(
        "--density", choices=DENSITIES, default="medium", help="pole density (default: %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=0, help="world seed (default: %(default)s)")
    parser.add_argument(
        "--max-steps", type=int, default=400, help="decision cap (default: %(default)s)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("out/demo"),
        help="folder for demo.png and demo.json (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    result, grid, frontiers, world = run_demo(args.profile, args.density, args.seed, args.max_steps)
    args.out.mkdir(parents=True, exist_ok=True)
    title = (
        f"{args.profile}/{args.density} seed {args.seed}: {result.steps} steps, "
        f"{result.path_length_m:.1f} m, known {100 * result.known_fraction:.1f}%"
    )
    save_png(args.out / "demo.png", grid, result, frontiers, world, title)
    summary = {
        "profile": args.profile,
        "density": args.density,
        "seed": args.seed,
        "steps": result.steps,
        "path_length_m": round(result.path_length_m, 3),
        "known_fraction": round(result.known_fraction, 4),
        "frontiers_left": len(frontiers),
        "wall_s": round(result.wall_s, 3),
        "trajectory": [[round(x, 3), round(y, 3)] for x, y in result.trajectory],
    }
    (args.out / "demo.json").write_text(json.dumps(summary, indent=1))
    print(
        f"steps {result.steps}  path length {result.path_length_m:.2f} m  "
        f"known {100 * result.known_fraction:.2f}%  frontiers left {len(frontiers)}  "
        f"wall {result.wall_s:.2f} s  -> {args.out / 'demo.png'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
