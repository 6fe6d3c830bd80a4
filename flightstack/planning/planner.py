"""``plan``: world point to world point on an occupancy grid, with the path's metric length."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import InvalidInput, NoPathFound
from flightstack.core.types import GridSpec
from flightstack.mapping import CellState
from flightstack.planning.astar import as_traversable, astar
from flightstack.planning.config import PlannerConfig
from flightstack.planning.inflation import check_states, traversable_mask

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Path:
    """A planned grid path (read-only arrays).

    Attributes:
        cells: int64 (n, 2) (row, col) cells from the start cell to the goal cell, both
            included, consecutive cells 8-neighbours (n = 1 when start and goal share a cell).
        points_xy: float64 (n, 2) world (x, y) of the cell centres, m, ENU.
        length_m: Metric length of the polyline through ``points_xy``, m (straight step =
            resolution, diagonal step = sqrt(2) * resolution), whatever cost model the search
            used. Unlike the reference (reference_spec.md 5.3) the first segment, from the
            start cell centre, is counted.
    """

    cells: IntArray
    points_xy: FloatArray
    length_m: float


def path_length_cells(cells: npt.ArrayLike) -> float:
    """Metric length of a cell polyline, in cells (sum of the Euclidean segment lengths)."""
    arr = np.asarray(cells, dtype=np.float64)
    if arr.shape[0] < 2:
        return 0.0
    return float(np.hypot(*np.diff(arr, axis=0).T).sum())


def _cell_of(spec: GridSpec, xy: tuple[float, float]) -> tuple[int, int] | None:
    cell = spec.cell_of(float(xy[0]), float(xy[1]))
    return cell if bool(spec.contains_cell(*cell)) else None


def _blocked_reason(states: npt.NDArray[np.integer], cell: tuple[int, int], given: bool) -> str:
    value = int(states[cell])
    if value == CellState.UNKNOWN:
        return "it is unknown"
    if value != CellState.FREE:
        return "it is occupied"
    if given:
        return "it is free but not traversable in the given mask"
    return "it is within the robot radius of an obstacle"


def plan(
    states: npt.ArrayLike,
    spec: GridSpec,
    start_xy: tuple[float, float],
    goal_xy: tuple[float, float],
    config: PlannerConfig,
    traversable: npt.ArrayLike | None = None,
) -> Path:
    """Plan a collision-free grid path between two world points.

    Args:
        states: int8 cell states, shape (rows, cols) (-1 unknown, 0 free, else occupied).
        spec: Grid geometry.
        start_xy: Robot position (x, y), m, ENU.
        goal_xy: Goal position (x, y), m, ENU.
        config: Inflation, unknown handling and cost model.
        traversable: A precomputed mask for this map and start (``traversable_mask`` with
            ``start_cell``), to share it between several plans; computed when None.

    Returns:
        The ``Path`` from the start cell to the goal cell.

    Raises:
        InvalidInput: The start lies outside the grid, or an array does not match ``spec``.
        NoPathFound: The goal lies outside the grid, is blocked, or is not connected to the
            start; the message names the goal point and cell.
    """
    arr = check_states(states, spec)
    start = _cell_of(spec, start_xy)
    if start is None:
        raise InvalidInput(f"start point {start_xy} m is outside the grid")
    goal = _cell_of(spec, goal_xy)
    if goal is None:
        raise NoPathFound(f"goal point {goal_xy} m is outside the grid")
    if traversable is None:
        trav = traversable_mask(arr, spec, config, start_cell=start)
    else:
        trav = as_traversable(traversable)
        if trav.shape != spec.shape:
            raise InvalidInput(f"traversable shape {trav.shape} does not match {spec.shape}")
    if not trav[goal]:
        reason = _blocked_reason(arr, goal, given=traversable is not None)
        raise NoPathFound(f"goal point {goal_xy} m (cell {goal}) is blocked: {reason}")
    try:
        cells = astar(
            trav,
            start,
            goal,
            uniform_cost=config.uniform_cost,
            allow_corner_cutting=config.allow_corner_cutting,
        )
    except NoPathFound as exc:
        raise NoPathFound(f"no path to goal point {goal_xy} m: {exc}") from exc
    x, y = spec.cell_to_world(cells[:, 0], cells[:, 1])
    points = np.stack([x, y], axis=1)
    cells.flags.writeable = False
    points.flags.writeable = False
    return Path(
        cells=cells, points_xy=points, length_m=path_length_cells(cells) * spec.resolution_m
    )
