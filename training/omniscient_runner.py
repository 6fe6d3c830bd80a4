"""The omniscient reference episode: fly the true world's viewpoint tour, scan at each stop.

The evaluator's ``omniscient`` row is this runner, not the frontier-bound
``OmniscientSelector``: knowing the world, the reference plans on the *true* traversable map
and stops at its own viewpoints (a greedy set cover of the reachable free space, ordered by
nearest neighbour + 2-opt, ``flightstack.exploration.omniscient.plan_coverage_tour``). It
uses the same mapper, scans and termination rule as every other method (no reachable
frontier left in the robot's map), so its path length is a near-lower bound on theirs.
Viewpoints whose cells are already mostly known when their turn comes are skipped. When the
tour is flown and frontiers remain (the mapper saw less than the visibility model
predicted), a new tour of the still-unknown free cells is planned from there (up to 8
tours); whatever is left after that is finished with ``nearest_path``.
"""

from __future__ import annotations

import numpy as np

from flightstack.exploration.omniscient import (
    CoverageTour,
    OmniscientConfig,
    plan_coverage_tour,
)
from flightstack.exploration.selectors import UNKNOWN, NearestPathSelector
from flightstack.planning import traversable_mask
from training.env import FrontierSelectionEnv
from training.env_state import robot_cell


def config_for(env: FrontierSelectionEnv) -> OmniscientConfig:
    """The tour set-up for ``env``.

    A viewpoint must reveal at least as many cells as the smallest frontier the profile
    detects: a smaller pocket cannot keep the episode going anyway (this was the best of the
    settings tried on both profiles, see docs/reproduction.md).
    """
    return OmniscientConfig(
        coverage_target=1.0, done_fraction=0.9, min_gain_cells=env.config.frontier.min_cells
    )


def _fly(env: FrontierSelectionEnv, tour: CoverageTour, cfg: OmniscientConfig) -> tuple[bool, bool]:
    """Visit the tour's viewpoints in order, skipping those already seen."""
    true_states = np.where(env.true_occupied(), 1, 0).astype(np.int8)
    spec, planner = env.grid_spec, env.config.planner
    terminated, truncated = not env.has_reachable_frontier, False
    for cell, assigned in zip(tour.viewpoints, tour.assigned, strict=True):
        if terminated or truncated:
            break
        known = env.episode.grid.states().ravel()[assigned] != UNKNOWN
        if assigned.size and known.mean() >= cfg.done_fraction:
            continue
        trav = traversable_mask(true_states, spec, planner, robot_cell(spec, env.pose))
        _, _, terminated, truncated, _ = env.step_to_cell((int(cell[0]), int(cell[1])), trav)
    return terminated, truncated


def run_omniscient(
    env: FrontierSelectionEnv,
    rng: np.random.Generator,
    cfg: OmniscientConfig | None = None,
    max_plans: int = 8,
) -> tuple[bool, bool]:
    """Finish the current episode of ``env`` with the reference; returns (terminated, truncated).

    The tour is planned from what the map already knows; when it is flown and frontiers
    remain, a new tour of the still-unknown free cells is planned (at most ``max_plans``).
    """
    cfg = cfg if cfg is not None else config_for(env)
    terminated, truncated = not env.has_reachable_frontier, False
    for _ in range(max_plans):
        if terminated or truncated:
            break
        tour = plan_coverage_tour(
            env.true_occupied(),
            env.grid_spec,
            robot_cell(env.grid_spec, env.pose),
            env.config.planner,
            env.config.sensor_range_m,
            cfg,
            seen=env.grid_states() != UNKNOWN,
        )
        if tour.viewpoints.shape[0] == 0:
            break
        terminated, truncated = _fly(env, tour, cfg)
    finisher = NearestPathSelector()
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.run_selector(finisher, rng)
    return terminated, truncated
