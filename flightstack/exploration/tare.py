"""TARE's local planner as the paper describes it (Eq. 8-10), on a 2D occupancy grid.

C. Cao, H. Zhu, H. Choset, J. Zhang, "TARE: A Hierarchical Framework for Efficiently
Exploring Complex 3D Environments", RSS 2021 (the local layer), in the paper's form:

1. sample candidate viewpoints ``v`` among the known-free, reachable cells of a square
   local window around the robot (plus the reachable frontier goals in it);
2. ``score(v)`` = the unseen (unknown) cells of the window visible from ``v`` within the
   sensor range, occluded by occupied cells (Eq. 8);
3. GRASP (Eq. 9): several greedy-randomised constructions, each adding, from a restricted
   candidate list of the best marginal gains, one viewpoint at a time until the coverage
   target is met; the construction whose tour is shortest wins (the first construction is
   the pure greedy one);
4. order the chosen viewpoints into an open tour from the robot with nearest neighbour +
   2-opt on planner distances inside the window (Eq. 10); the first stop is ``tau_1``;
5. go to the frontier whose goal is nearest ``tau_1``.

When the window holds no unseen cell worth a viewpoint, TARE's global layer takes over;
here that is the nearest frontier by planner distance (our ``nearest_path``).

The reference code's "TARE" is none of this (a 6 m bonus on Hybrid 25-75, reference_spec.md
section 7); ``docs/reproduction.md`` compares both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError
from flightstack.exploration.selectors import (
    OCCUPIED,
    UNKNOWN,
    NearestPathSelector,
    SelectionContext,
    path_distances_m,
    require_frontiers,
)
from flightstack.exploration.tour import solve_open_tour, tour_cost
from flightstack.exploration.visibility import make_kernel, visible_sets
from flightstack.planning import distance_field

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class TareConfig:
    """Parameters of the local planner.

    Attributes:
        window_half_m: Half side of the square local planning window, m (the reference's
            6 m horizon).
        n_samples: Candidate viewpoints sampled in the window per decision.
        grasp_iterations: GRASP constructions per decision (the first is pure greedy).
        rcl_size: Size of GRASP's restricted candidate list.
        coverage_target: Fraction of the coverable unseen cells the subset must see.
        max_viewpoints: Cap on the subset size.
        min_gain_cells: A viewpoint must add at least this many unseen cells.
    """

    window_half_m: float = 6.0
    n_samples: int = 120
    grasp_iterations: int = 8
    rcl_size: int = 4
    coverage_target: float = 0.95
    max_viewpoints: int = 12
    min_gain_cells: int = 10

    def __post_init__(self) -> None:
        """Validate the fields."""
        if not (math.isfinite(self.window_half_m) and self.window_half_m > 0):
            raise ConfigError(f"TareConfig.window_half_m must be > 0, got {self.window_half_m}")
        for name in ("n_samples", "grasp_iterations", "rcl_size", "max_viewpoints"):
            if getattr(self, name) < 1:
                raise ConfigError(f"TareConfig.{name} must be >= 1")
        if not 0.0 < self.coverage_target <= 1.0:
            raise ConfigError("TareConfig.coverage_target must be in (0, 1]")
        if self.min_gain_cells < 1:
            raise ConfigError("TareConfig.min_gain_cells must be >= 1")


@dataclass(frozen=True, eq=False)
class TarePlan:
    """One local plan.

    Attributes:
        viewpoints: (k, 2) chosen viewpoint cells (row, col), in tour order.
        tour_cells: (k + 1, 2) the tour: the robot's cell, then ``viewpoints``.
        tour_length_m: Planner length of the open tour, m.
        covered_fraction: Fraction of the coverable unseen cells the subset sees.
        frontier_index: The frontier chosen for the first stop.
    """

    viewpoints: IntArray
    tour_cells: IntArray
    tour_length_m: float
    covered_fraction: float
    frontier_index: int


@dataclass(frozen=True, eq=False)
class _Coverage:
    cells: IntArray  # (m, 2) candidate viewpoints
    owner: IntArray  # candidate index of each visibility entry
    ids: IntArray  # compact unseen-cell id of each entry
    n_targets: int


def _window(ctx: SelectionContext, half_m: float) -> tuple[slice, slice]:
    h = math.ceil(half_m / ctx.spec.resolution_m)
    r, c = ctx.robot_cell
    rs = slice(max(r - h, 0), min(r + h + 1, ctx.spec.rows))
    cs = slice(max(c - h, 0), min(c + h + 1, ctx.spec.cols))
    return rs, cs


def _candidates(ctx: SelectionContext, win: tuple[slice, slice], n: int) -> IntArray:
    ok = np.zeros(ctx.spec.shape, dtype=np.bool_)
    reach = np.isfinite(ctx.robot_distance_field) & ctx.traversable_mask & (ctx.states == 0)
    ok[win] = reach[win]
    goals = [
        cell
        for cell in map(tuple, ctx.goal_cells)
        if ctx.spec.contains_cell(*cell)
        and np.isfinite(ctx.robot_distance_field[cell])
        and ok[cell]
    ]
    for cell in goals:
        ok[cell] = False
    flat = np.flatnonzero(ok)
    pick = ctx.rng.choice(flat, size=min(n, flat.size), replace=False) if flat.size else flat
    sampled = np.stack(np.unravel_index(np.sort(pick), ctx.spec.shape), axis=1)
    return np.concatenate([np.array(goals, dtype=np.int64).reshape(-1, 2), sampled]).astype(
        np.int64
    )


def _coverage(ctx: SelectionContext, win: tuple[slice, slice], cells: IntArray) -> _Coverage:
    unseen = np.zeros(ctx.spec.shape, dtype=np.bool_)
    unseen[win] = ctx.states[win] == UNKNOWN
    kernel = make_kernel(ctx.sensor_range_m, ctx.spec.resolution_m)
    indptr, flat = visible_sets(ctx.states == OCCUPIED, unseen, cells, kernel)
    owner = np.repeat(np.arange(cells.shape[0], dtype=np.int64), np.diff(indptr))
    uniq, ids = np.unique(flat, return_inverse=True)
    return _Coverage(cells, owner, ids.astype(np.int64), int(uniq.size))


def _construct(cov: _Coverage, cfg: TareConfig, rng: np.random.Generator, greedy: bool) -> IntArray:
    covered = np.zeros(cov.n_targets, dtype=np.bool_)
    chosen: list[int] = []
    n_cand = cov.cells.shape[0]
    while len(chosen) < cfg.max_viewpoints:
        gains = np.bincount(cov.owner, weights=~covered[cov.ids], minlength=n_cand)
        good = np.flatnonzero(gains >= cfg.min_gain_cells)
        if good.size == 0:
            break
        rcl = good[np.argsort(-gains[good], kind="stable")[: cfg.rcl_size]]
        pick = int(rcl[0]) if greedy else int(rng.choice(rcl))
        chosen.append(pick)
        covered[cov.ids[cov.owner == pick]] = True
        if covered.sum() >= cfg.coverage_target * cov.n_targets:
            break
    return np.array(chosen, dtype=np.int64)


def _coverage_of(cov: _Coverage, chosen: IntArray) -> float:
    seen = np.unique(cov.ids[np.isin(cov.owner, chosen)])
    return seen.size / cov.n_targets if cov.n_targets else 1.0


def _euclid_tour_cost(robot: tuple[int, int], cells: IntArray) -> float:
    pts = np.vstack([np.array(robot, dtype=np.float64), cells.astype(np.float64)])
    cost = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    return tour_cost(cost, solve_open_tour(cost))


def grasp(
    cov: _Coverage, robot: tuple[int, int], cfg: TareConfig, rng: np.random.Generator
) -> IntArray:
    """Eq. 9: the candidate indices of the best of ``grasp_iterations`` constructions."""
    best: IntArray = np.zeros(0, dtype=np.int64)
    best_key = (math.inf, math.inf)
    for it in range(cfg.grasp_iterations):
        chosen = _construct(cov, cfg, rng, greedy=it == 0)
        if chosen.size == 0:
            continue
        reached = _coverage_of(cov, chosen) >= cfg.coverage_target - 1e-9
        cost = _euclid_tour_cost(robot, cov.cells[chosen])
        key = (0.0 if reached else 1.0, cost if reached else -_coverage_of(cov, chosen))
        if key < best_key:
            best, best_key = chosen, key
    return best


def _planner_matrix(ctx: SelectionContext, win: tuple[slice, slice], nodes: IntArray) -> FloatArray:
    """Pairwise planner distances (m) between nodes, paths kept inside the window."""
    trav = np.ascontiguousarray(ctx.traversable_mask[win])
    local = nodes - np.array([win[0].start, win[1].start], dtype=np.int64)
    cut = ctx.planner_config.allow_corner_cutting
    n = nodes.shape[0]
    out = np.zeros((n, n))
    for i in range(n):
        field = distance_field(trav, (int(local[i, 0]), int(local[i, 1])), allow_corner_cutting=cut)
        out[i] = field[local[:, 0], local[:, 1]] * ctx.spec.resolution_m
    return np.minimum(out, out.T)


def plan_local_tour(ctx: SelectionContext, cfg: TareConfig) -> TarePlan | None:
    """Run steps 1-5 above; None when the window has nothing worth a viewpoint."""
    require_frontiers(ctx)
    win = _window(ctx, cfg.window_half_m)
    cells = _candidates(ctx, win, cfg.n_samples)
    if cells.shape[0] == 0:
        return None
    cov = _coverage(ctx, win, cells)
    chosen = grasp(cov, ctx.robot_cell, cfg, ctx.rng)
    if chosen.size == 0:
        return None
    nodes = np.vstack([np.array([ctx.robot_cell], dtype=np.int64), cov.cells[chosen]])
    cost = _planner_matrix(ctx, win, nodes)
    order = solve_open_tour(cost)
    tour = nodes[order]
    first = tour[1]
    return TarePlan(
        viewpoints=tour[1:],
        tour_cells=tour,
        tour_length_m=tour_cost(cost, order),
        covered_fraction=_coverage_of(cov, chosen),
        frontier_index=_frontier_near(ctx, (int(first[0]), int(first[1]))),
    )


def _frontier_near(ctx: SelectionContext, cell: tuple[int, int]) -> int:
    x, y = ctx.spec.center_of(*cell)
    d = np.hypot(ctx.goals_xy[:, 0] - x, ctx.goals_xy[:, 1] - y)
    reachable = np.isfinite(path_distances_m(ctx))
    if reachable.any():
        d = np.where(reachable, d, np.inf)
    return int(np.argmin(d))


@dataclass
class TareLocalSelector:
    """Frontier selection by TARE's local viewpoint tour (Eq. 8-10)."""

    config: TareConfig
    name: str = "tare"

    def plan(self, ctx: SelectionContext) -> TarePlan | None:
        """The local plan for this decision (None: the global fallback applies)."""
        return plan_local_tour(ctx, self.config)

    def select(self, ctx: SelectionContext) -> int:
        """Return the frontier nearest the tour's first stop (or the nearest by path)."""
        plan = self.plan(ctx)
        if plan is None:
            return NearestPathSelector().select(ctx)
        return plan.frontier_index
