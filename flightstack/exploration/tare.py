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
from flightstack.exploration.cover import SetSystem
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
class _Local:
    """The local window: its slices, traversable mask and the robot's field inside it."""

    win: tuple[slice, slice]
    origin: IntArray  # (2,) global (row, col) of the window's first cell
    trav: BoolArray  # window traversable mask
    robot_field: FloatArray  # window distance field from the robot, cells

    def to_local(self, cells: IntArray) -> IntArray:
        return cells - self.origin

    def field_at(self, field: FloatArray, cells: IntArray) -> FloatArray:
        """``field`` at global ``cells`` (inf outside the window)."""
        loc = self.to_local(cells)
        rows, cols = field.shape
        inside = (loc[:, 0] >= 0) & (loc[:, 0] < rows) & (loc[:, 1] >= 0) & (loc[:, 1] < cols)
        out = np.full(cells.shape[0], np.inf)
        out[inside] = field[loc[inside, 0], loc[inside, 1]]
        return out


def _local(ctx: SelectionContext, half_m: float) -> _Local:
    h = math.ceil(half_m / ctx.spec.resolution_m)
    r, c = ctx.robot_cell
    rs = slice(max(r - h, 0), min(r + h + 1, ctx.spec.rows))
    cs = slice(max(c - h, 0), min(c + h + 1, ctx.spec.cols))
    origin = np.array([rs.start, cs.start], dtype=np.int64)
    trav = np.ascontiguousarray(ctx.traversable_mask[rs, cs])
    start = (r - rs.start, c - cs.start)
    trav[start] = True
    cut = ctx.planner_config.allow_corner_cutting
    field = distance_field(trav, start, allow_corner_cutting=cut)
    return _Local((rs, cs), origin, trav, field)


def _candidates(ctx: SelectionContext, loc: _Local, n: int) -> IntArray:
    """Reachable frontier goals in the window, then ``n`` sampled reachable free cells."""
    ok = np.isfinite(loc.robot_field) & loc.trav & (ctx.states[loc.win] == 0)
    goals = ctx.goal_cells[np.isfinite(loc.field_at(loc.robot_field, ctx.goal_cells))]
    goal_local = loc.to_local(goals)
    ok[goal_local[:, 0], goal_local[:, 1]] = False
    flat = np.flatnonzero(ok)
    pick = ctx.rng.choice(flat, size=min(n, flat.size), replace=False) if flat.size else flat
    sampled = np.stack(np.unravel_index(np.sort(pick), ok.shape), axis=1) + loc.origin
    return np.concatenate([goals.reshape(-1, 2), sampled.reshape(-1, 2)]).astype(np.int64)


def _sets(ctx: SelectionContext, loc: _Local, cells: IntArray) -> tuple[SetSystem, int]:
    """Eq. 8 visibility sets of the window's unseen cells; and how many are coverable."""
    unseen = np.zeros(ctx.spec.shape, dtype=np.bool_)
    unseen[loc.win] = ctx.states[loc.win] == UNKNOWN
    kernel = make_kernel(ctx.sensor_range_m, ctx.spec.resolution_m)
    indptr, flat = visible_sets(ctx.states == OCCUPIED, unseen, cells, kernel)
    coverable = np.zeros(ctx.spec.rows * ctx.spec.cols, dtype=np.bool_)
    coverable[flat] = True
    return SetSystem(indptr, flat, coverable.size), int(coverable.sum())


def _euclid_tour_cost(robot: tuple[int, int], cells: IntArray) -> float:
    pts = np.vstack([np.array(robot, dtype=np.float64), cells.astype(np.float64)])
    cost = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    return tour_cost(cost, solve_open_tour(cost))


def grasp(
    sets: SetSystem,
    n_coverable: int,
    cells: IntArray,
    robot: tuple[int, int],
    cfg: TareConfig,
    rng: np.random.Generator,
) -> tuple[IntArray, float]:
    """Eq. 9: the best of ``grasp_iterations`` constructions and its covered fraction.

    A construction that reaches the coverage target beats one that does not; among those
    that do, the shortest Euclidean tour wins; among those that do not, the best coverage.
    """
    need = math.ceil(cfg.coverage_target * n_coverable)
    best: IntArray = np.zeros(0, dtype=np.int64)
    best_key, best_frac = (math.inf, math.inf), 0.0
    for it in range(cfg.grasp_iterations):
        draws = np.zeros(cfg.max_viewpoints) if it == 0 else rng.random(cfg.max_viewpoints)
        cover = sets.cover(
            need=need,
            min_gain=cfg.min_gain_cells,
            max_sets=cfg.max_viewpoints,
            rcl_size=cfg.rcl_size,
            draws=draws,
        )
        if cover.chosen.size == 0:
            continue
        frac = cover.covered / n_coverable
        reached = cover.covered >= need
        cost = _euclid_tour_cost(robot, cells[cover.chosen]) if reached else -frac
        key = (0.0 if reached else 1.0, cost)
        if key < best_key:
            best, best_key, best_frac = cover.chosen, key, frac
    return best, best_frac


def _planner_matrix(ctx: SelectionContext, loc: _Local, nodes: IntArray) -> FloatArray:
    """Pairwise planner distances (m) between nodes (the robot first), inside the window."""
    cut = ctx.planner_config.allow_corner_cutting
    local = loc.to_local(nodes)
    fields = [loc.robot_field] + [
        distance_field(loc.trav, (int(r), int(c)), allow_corner_cutting=cut) for r, c in local[1:]
    ]
    out = np.stack([f[local[:, 0], local[:, 1]] for f in fields]) * ctx.spec.resolution_m
    return np.minimum(out, out.T)


def plan_local_tour(ctx: SelectionContext, cfg: TareConfig) -> TarePlan | None:
    """Run steps 1-5 above; None when the window has nothing worth a viewpoint."""
    require_frontiers(ctx)
    loc = _local(ctx, cfg.window_half_m)
    cells = _candidates(ctx, loc, cfg.n_samples)
    if cells.shape[0] == 0:
        return None
    sets, n_coverable = _sets(ctx, loc, cells)
    if n_coverable == 0:
        return None
    chosen, frac = grasp(sets, n_coverable, cells, ctx.robot_cell, cfg, ctx.rng)
    if chosen.size == 0:
        return None
    nodes = np.vstack([np.array([ctx.robot_cell], dtype=np.int64), cells[chosen]])
    cost = _planner_matrix(ctx, loc, nodes)
    order = solve_open_tour(cost)
    tour = nodes[order]
    first = (int(tour[1, 0]), int(tour[1, 1]))
    return TarePlan(
        viewpoints=tour[1:],
        tour_cells=tour,
        tour_length_m=tour_cost(cost, order),
        covered_fraction=frac,
        frontier_index=_frontier_near(ctx, loc, first),
    )


def _frontier_near(ctx: SelectionContext, loc: _Local, cell: tuple[int, int]) -> int:
    """The frontier whose goal is nearest ``cell``, among the reachable ones.

    Reachable inside the window if any frontier is, else anywhere.
    """
    x, y = ctx.spec.center_of(*cell)
    d = np.hypot(ctx.goals_xy[:, 0] - x, ctx.goals_xy[:, 1] - y)
    reachable = np.isfinite(loc.field_at(loc.robot_field, ctx.goal_cells))
    if not reachable.any():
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
