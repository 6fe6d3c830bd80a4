"""An omniscient reference: follow a near-optimal viewpoint tour of the *true* world.

This is not a method a robot can run; it gives the near-lower bound the learned policy and
the heuristics are compared against. It needs the real obstacles, which flightstack never
imports: the caller rasterises them onto the map's grid and passes them as
``SelectionContext.true_occupied``.

Plan (once per world, on the first decision):

1. the true traversable mask (the planner's inflation applied to the real poles) and the
   free cells of the robot's free-space component, which are the cells to be seen;
2. candidate viewpoints on a lattice of reachable cells; each sees the target cells within
   the sensor range by line of sight through the true obstacles;
3. greedy set cover (ln n-approximate, Chvatal 1979) of the coverable targets, starting from
   what the first scan already saw;
4. an open tour through the cover from the start, nearest neighbour + 2-opt on true planner
   distances.

Each decision then takes the first tour viewpoint whose assigned cells are not yet mostly
known in the robot's map, and goes to the frontier that minimises (planned distance from the
robot in the known map) + (true distance from the frontier to that viewpoint): a frontier
on the way to it. The episode still moves only between frontiers and ends like any other,
so its path length is directly comparable with the other methods'.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.types import GridSpec
from flightstack.exploration.cover import Cover, SetSystem
from flightstack.exploration.selectors import (
    UNKNOWN,
    NearestPathSelector,
    SelectionContext,
    path_distances_m,
    require_frontiers,
)
from flightstack.exploration.tour import solve_open_tour, tour_cost
from flightstack.exploration.visibility import make_kernel, visible_sets
from flightstack.planning import PlannerConfig, distance_field, traversable_mask

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class OmniscientConfig:
    """Parameters of the reference tour.

    Attributes:
        viewpoint_spacing_m: Lattice pitch of the candidate viewpoints, m.
        coverage_target: Fraction of the coverable target cells the tour must see.
        done_fraction: A viewpoint is done once this fraction of its cells is known.
        min_gain_cells: The cover stops adding viewpoints that see fewer new cells.
    """

    viewpoint_spacing_m: float = 0.5
    coverage_target: float = 0.995
    done_fraction: float = 0.9
    min_gain_cells: int = 20

    def __post_init__(self) -> None:
        """Validate the fields."""
        if not (math.isfinite(self.viewpoint_spacing_m) and self.viewpoint_spacing_m > 0):
            raise ConfigError("OmniscientConfig.viewpoint_spacing_m must be > 0")
        if not 0 < self.coverage_target <= 1 or not 0 < self.done_fraction <= 1:
            raise ConfigError("OmniscientConfig fractions must be in (0, 1]")
        if self.min_gain_cells < 1:
            raise ConfigError("OmniscientConfig.min_gain_cells must be >= 1")


@dataclass(frozen=True, eq=False)
class CoverageTour:
    """A viewpoint tour of the true world.

    Attributes:
        viewpoints: (k, 2) viewpoint cells (row, col) in visiting order.
        assigned: For each viewpoint, the flat target cells it covers first.
        fields: (k, rows, cols) float32 true planner distance from each viewpoint, cells.
        length_m: Planner length of the tour from the start cell, m.
        covered_fraction: Fraction of the target cells the tour sees.
    """

    viewpoints: IntArray
    assigned: list[IntArray]
    fields: npt.NDArray[np.float32]
    length_m: float
    covered_fraction: float


def _targets(true_occupied: BoolArray, start_cell: tuple[int, int]) -> BoolArray:
    labels, _ = ndimage.label(~true_occupied, structure=np.ones((3, 3), dtype=bool))
    label = labels[start_cell]
    out: BoolArray = labels == label if label > 0 else ~true_occupied
    return out


def _lattice(reach: BoolArray, pitch: int, start_cell: tuple[int, int]) -> IntArray:
    grid = np.zeros_like(reach)
    grid[pitch // 2 :: pitch, pitch // 2 :: pitch] = True
    cells = np.argwhere(grid & reach).astype(np.int64)
    return np.vstack([np.array([start_cell], dtype=np.int64), cells])


def _ordered(
    fields: list[FloatArray], start_field: FloatArray, nodes: IntArray, res: float
) -> tuple[IntArray, float]:
    """Tour order over ``nodes`` (the start first) from their distance fields (cells)."""
    all_fields = [start_field, *fields]
    cost = np.stack([f[nodes[:, 0], nodes[:, 1]] for f in all_fields]) * res
    cost = np.minimum(cost, cost.T)
    order = solve_open_tour(cost)
    return order, tour_cost(cost, order)


def plan_coverage_tour(
    true_occupied: BoolArray,
    spec: GridSpec,
    start_cell: tuple[int, int],
    planner: PlannerConfig,
    sensor_range_m: float,
    cfg: OmniscientConfig,
    seen: BoolArray | None = None,
) -> CoverageTour:
    """Plan the reference tour of the true world (steps 1-4 of the module docstring).

    Args:
        true_occupied: (rows, cols) bool real obstacles on ``spec``.
        spec: Grid geometry.
        start_cell: The robot's (row, col) where the tour starts.
        planner: Planner set-up (inflation, corner cutting).
        sensor_range_m: Sensor range, m.
        cfg: Tour parameters.
        seen: (rows, cols) bool cells already known (e.g. the robot's map); when None, what
            the start cell sees counts as known.

    Returns:
        The tour of the cells still to be seen.
    """
    states = np.where(true_occupied, 1, 0).astype(np.int8)
    trav = traversable_mask(states, spec, planner, start_cell)
    cut = planner.allow_corner_cutting
    start_field = distance_field(trav, start_cell, allow_corner_cutting=cut)
    pitch = max(1, round(cfg.viewpoint_spacing_m / spec.resolution_m))
    cands = _lattice(np.isfinite(start_field), pitch, start_cell)
    cover, covered0, n_coverable = _cover(
        true_occupied, spec, start_cell, cands, sensor_range_m, cfg, seen
    )
    cells = cands[cover.chosen]
    fields = [distance_field(trav, (int(r), int(c)), allow_corner_cutting=cut) for r, c in cells]
    nodes = np.vstack([np.array([start_cell], dtype=np.int64), cells])
    order, length = _ordered(fields, start_field, nodes, spec.resolution_m)
    visit = order[1:] - 1
    stack = np.zeros((len(visit), *spec.shape), dtype=np.float32)
    for i, k in enumerate(visit):
        stack[i] = fields[k]
    seen_now = int((covered0 | (cover.step >= 0)).sum())
    return CoverageTour(
        viewpoints=cells[visit],
        assigned=[np.flatnonzero(cover.step == k) for k in visit],
        fields=stack,
        length_m=length,
        covered_fraction=seen_now / n_coverable if n_coverable else 1.0,
    )


def _cover(
    true_occupied: BoolArray,
    spec: GridSpec,
    start_cell: tuple[int, int],
    cands: IntArray,
    sensor_range_m: float,
    cfg: OmniscientConfig,
    seen: BoolArray | None,
) -> tuple[Cover, BoolArray, int]:
    """Greedy cover of the coverable target cells; also the initially seen ones and their count."""
    targets = _targets(true_occupied, start_cell)
    kernel = make_kernel(sensor_range_m, spec.resolution_m)
    indptr, flat = visible_sets(true_occupied, targets, cands, kernel)
    covered0 = np.zeros(spec.rows * spec.cols, dtype=np.bool_)
    if seen is None:
        covered0[flat[indptr[0] : indptr[1]]] = True  # the first scan, from the start
    else:
        covered0[np.flatnonzero(seen)] = True
    coverable = np.zeros_like(covered0)
    coverable[flat] = True
    covered0 &= coverable
    n_coverable = int(coverable.sum())
    cover = SetSystem(indptr, flat, covered0.size).cover(
        need=math.ceil(cfg.coverage_target * n_coverable),
        min_gain=cfg.min_gain_cells,
        covered0=covered0,
    )
    return cover, covered0, n_coverable


@dataclass
class OmniscientSelector:
    """Goes, via frontiers, along the true world's viewpoint tour."""

    config: OmniscientConfig
    name: str = "omniscient"
    _key: bytes = field(default=b"", repr=False)
    _tour: CoverageTour | None = field(default=None, repr=False)

    def tour(self, ctx: SelectionContext) -> CoverageTour:
        """The tour of ``ctx.true_occupied`` (planned on the first call for each world)."""
        if ctx.true_occupied is None:
            raise InvalidInput("the omniscient selector needs SelectionContext.true_occupied")
        key = hashlib.blake2b(np.packbits(ctx.true_occupied).tobytes(), digest_size=16).digest()
        if self._tour is None or key != self._key:
            self._tour = plan_coverage_tour(
                ctx.true_occupied,
                ctx.spec,
                ctx.robot_cell,
                ctx.planner_config,
                ctx.sensor_range_m,
                self.config,
                seen=ctx.states != UNKNOWN,
            )
            self._key = key
        return self._tour

    def select(self, ctx: SelectionContext) -> int:
        """Return the frontier on the way to the next viewpoint that is not yet seen."""
        require_frontiers(ctx)
        tour = self.tour(ctx)
        known = ctx.states.ravel() != UNKNOWN
        pending = [
            k
            for k, cells in enumerate(tour.assigned)
            if cells.size and known[cells].mean() < self.config.done_fraction
        ]
        if not pending:
            return NearestPathSelector().select(ctx)
        goals = ctx.goal_cells
        to_view = tour.fields[pending[0]][goals[:, 0], goals[:, 1]] * ctx.spec.resolution_m
        cost = path_distances_m(ctx) + to_view
        if not np.isfinite(cost).any():
            return NearestPathSelector().select(ctx)
        return int(np.argmin(cost))
