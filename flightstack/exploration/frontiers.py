"""Frontier detection: free cells bordering unknown space, clustered, split, each with a goal.

After Yamauchi, "A frontier-based approach for autonomous exploration" (CIRA 1997), with the
clustering and splitting numbers of the reference allocator (reference_spec.md 3.1):

1. A frontier cell is a FREE cell with at least one 4-neighbour UNKNOWN that is neither
   8-adjacent to an OCCUPIED cell nor within ``obstacle_clearance_m`` (centre to centre) of
   one. Beyond the map edge there is nothing unknown, so the edge makes no frontier.
2. Frontier cells are grouped into 8-connected clusters; clusters with fewer than
   ``min_cells`` cells are dropped, and so are clusters whose largest bordering UNKNOWN
   region (4-connected) has fewer than ``min_unknown_cells`` cells: a closed pocket, such as
   the shadow of a pole against the map edge, that cannot repay the trip (off at 0). With
   ``open_unknown_cells`` > 0 a cluster of ``open_min_cells`` to ``min_cells - 1`` cells is
   kept when that region holds at least ``open_unknown_cells`` cells: a short opening onto
   much unknown space, as the arena's 1 m range leaves between poles.
3. A cluster of ``n`` cells is cut into ``floor(n / max_cells)`` chunks when that is >= 2
   (else it stays whole): its cells are ordered along the boundary and cut into consecutive
   runs of ``ceil(n / n_parts)`` cells. The order is a breadth-first walk inside the
   cluster from an extreme cell found by a double BFS sweep, with closed loops cut open
   first so the walk goes round them one way (``flightstack.mapping.regions.order_along``;
   the reference orders the pixels with a greedy nearest-neighbour walk).
4. A chunk's goal is the chunk cell nearest the chunk's centroid that is traversable and,
   when reachability is required and the robot position is known, in the robot's
   8-connected traversable component. Goals are therefore always FREE cells (the reference
   puts about a fifth of its goals on unknown cells, reference_spec.md 3.2). A chunk with no
   such cell is dropped.

The output order is deterministic: clusters in raster order of their first cell (row-major),
then chunks in walk order.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.profiles import check_profile
from flightstack.core.types import BoolArray, Frontier, GridSpec, IntArray
from flightstack.mapping.regions import flood_fill, label_regions, order_along, region_sizes

_F = TypeVar("_F", bound=Callable[..., object])
_UNKNOWN, _FREE, _OCCUPIED = -1, 0, 1


def _jit(func: _F) -> _F:
    """Compile ``func`` with numba in nopython mode, cached on disk, keeping its type."""
    return cast(_F, numba.njit(cache=True, nogil=True)(func))


@dataclass(frozen=True, slots=True)
class FrontierConfig:
    """Frontier detection settings.

    Attributes:
        min_cells: Clusters with fewer cells are dropped.
        max_cells: A cluster of n cells is split into floor(n / max_cells) chunks when >= 2.
        obstacle_clearance_m: Frontier cells must be farther than this from every occupied
            cell centre, m (and are never 8-adjacent to one, even at 0).
        require_reachable: Keep only goals in the robot's traversable component (needs
            ``robot_xy``; without it only traversability is checked).
        reach_connectivity: Connectivity of that component, the planner's: 4 for an
            8-connected planner without corner cutting (it reaches exactly the 4-connected
            region), 8 for the paper's planner, which cuts corners.
        min_unknown_cells: Clusters whose bordering unknown regions (4-connected) all hold
            fewer cells are dropped (closed pockets; 0 = keep every pocket).
        open_unknown_cells: A cluster of fewer than ``min_cells`` (but at least
            ``open_min_cells``) cells is still kept when an unknown region it borders holds
            at least this many cells (0 = off). ``min_cells`` is there against specks of
            noise; but where a short sensor range leaves the known area's edge a diagonal
            staircase, the frontier cells (free, with a 4-neighbour unknown, clear of
            obstacles) along it are few, and a gap between poles into half the arena can
            offer only 4-7 of them (issue 19: arena high seed 6 ended "complete" at 58 %).
        open_min_cells: The smallest such cluster kept, cells.
    """

    min_cells: int = 10
    max_cells: int = 35
    obstacle_clearance_m: float = 0.2
    require_reachable: bool = True
    reach_connectivity: int = 4
    min_unknown_cells: int = 0
    open_unknown_cells: int = 0
    open_min_cells: int = 3

    def __post_init__(self) -> None:
        """Validate; raise ``ConfigError``."""
        if self.min_cells < 1 or self.max_cells < 1:
            raise ConfigError("FrontierConfig needs min_cells >= 1 and max_cells >= 1")
        if self.min_unknown_cells < 0:
            raise ConfigError(f"min_unknown_cells must be >= 0: {self.min_unknown_cells}")
        if self.open_unknown_cells < 0 or self.open_min_cells < 1:
            raise ConfigError(
                "FrontierConfig needs open_unknown_cells >= 0 and open_min_cells >= 1, got "
                f"{self.open_unknown_cells} and {self.open_min_cells}"
            )
        if not (math.isfinite(self.obstacle_clearance_m) and self.obstacle_clearance_m >= 0.0):
            raise ConfigError(f"obstacle_clearance_m must be >= 0: {self.obstacle_clearance_m}")
        if self.reach_connectivity not in (4, 8):
            raise ConfigError(f"reach_connectivity must be 4 or 8: {self.reach_connectivity}")

    @classmethod
    def for_profile(cls, name: str) -> FrontierConfig:
        """Settings of a profile: paper 25/35/0 m, default 10/35/0.2 m, arena 8/20/0.25 m.

        ``default`` also drops frontiers whose unknown side is a closed pocket of fewer than
        40 cells (0.4 m² at 0.1 m): in its 20 m forest such pockets, mostly pole shadows
        against the map edge, held about 0.1 % of the map and cost every method 3-8 % of
        its path (``docs/reproduction.md``). ``paper`` keeps the reference's rule; ``arena``
        (a 5 m arena, 1 m range) keeps every pocket, and keeps a cluster of 3-7 cells when the
        unknown region it opens on holds at least 40 cells (0.4 m²): with the 1 m range the
        known area's edge is a staircase whose frontier cells are few, and dropping such
        clusters ended 24 % of the arena env's Nearest episodes below 90 % of the map known
        (the min 0.49; with the rule none below 0.94, 40 worlds per density, issue 19).

        Args:
            name: ``paper``, ``default`` or ``arena``.

        Returns:
            The profile's ``FrontierConfig``.

        Raises:
            ConfigError: For an unknown profile name.
        """
        profile = check_profile(name)
        if profile == "paper":
            return cls(min_cells=25, max_cells=35, obstacle_clearance_m=0.0, reach_connectivity=8)
        if profile == "arena":
            return cls(min_cells=8, max_cells=20, obstacle_clearance_m=0.25, open_unknown_cells=40)
        return cls(min_unknown_cells=40)


def frontier_cells(
    grid_states: npt.NDArray[np.integer], spec: GridSpec, obstacle_clearance_m: float
) -> BoolArray:
    """Bool mask of frontier cells (step 1 of the module docstring).

    Args:
        grid_states: (rows, cols) ``CellState`` codes.
        spec: Grid geometry (its resolution scales the clearance).
        obstacle_clearance_m: Minimum distance to an occupied cell centre, m.

    Returns:
        Bool (rows, cols), True on frontier cells.
    """
    states = np.ascontiguousarray(grid_states, dtype=np.int8).view()
    # numba compiles read-only and writable arrays as different types: one flag for every
    # caller keeps the kernel warm-up covers (a writable map had cost a cache load in flight).
    states.flags.writeable = False
    return np.asarray(_frontier_mask(states, _halo_half_widths(spec, obstacle_clearance_m)))


def frontier_cells_near(
    grid_states: npt.NDArray[np.integer],
    spec: GridSpec,
    xy: tuple[float, float],
    radius_m: float,
    obstacle_clearance_m: float,
) -> bool:
    """Whether any frontier cell (``frontier_cells``) lies within ``radius_m`` of ``xy``.

    Tested on a window around the point, wide enough that the obstacle clearance sees every
    obstacle that matters, so the answer is the whole map's. This is how a flight (and the
    env that models it) tells that a goal was mapped on the way there.

    Args:
        grid_states: (rows, cols) ``CellState`` codes.
        spec: Grid geometry.
        xy: The point, world frame, m (clipped into the grid).
        radius_m: Search radius, cell centre to the point's cell centre, m.
        obstacle_clearance_m: As for ``frontier_cells``, m.
    """
    res = spec.resolution_m
    row, col = spec.cell_of(*xy)
    row, col = min(max(row, 0), spec.rows - 1), min(max(col, 0), spec.cols - 1)
    reach = max(1, math.ceil(radius_m / res))
    margin = reach + 1 + max(1, math.ceil(obstacle_clearance_m / res))
    r0, r1 = max(0, row - margin), min(spec.rows, row + margin + 1)
    c0, c1 = max(0, col - margin), min(spec.cols, col + margin + 1)
    window = np.asarray(grid_states)[r0:r1, c0:c1]
    sub = GridSpec(0.0, 0.0, res, r1 - r0, c1 - c0)
    rr, cc = np.nonzero(frontier_cells(window, sub, obstacle_clearance_m))
    near = (rr + r0 - row) ** 2 + (cc + c0 - col) ** 2 <= reach * reach
    return bool(np.any(near))


def _halo_half_widths(spec: GridSpec, clearance_m: float) -> IntArray:
    """Half width in cells of the obstacle halo for each row offset -R..R.

    The halo is the disk of radius ``clearance_m`` (cell centre to centre) united with the
    3x3 block, so that frontier cells are never 8-adjacent to an obstacle.
    """
    radius = clearance_m / spec.resolution_m
    reach = max(1, math.floor(radius + 1e-9))
    dr = np.arange(-reach, reach + 1)
    widths = np.floor(np.sqrt(np.maximum(radius * radius + 1e-9 - dr * dr, 0.0)))
    widths[np.abs(dr) <= 1] = np.maximum(widths[np.abs(dr) <= 1], 1)
    return np.asarray(widths, dtype=np.int64)


def detect_frontiers(
    grid_states: npt.NDArray[np.integer],
    spec: GridSpec,
    config: FrontierConfig,
    robot_xy: tuple[float, float] | None = None,
    traversable: BoolArray | None = None,
) -> list[Frontier]:
    """Find the frontiers of a map, each with a free (and reachable) goal cell.

    Args:
        grid_states: (rows, cols) int8 ``CellState`` codes (``OccupancyGrid.states()``).
        spec: Geometry of the grid.
        config: Detection settings.
        robot_xy: Robot position in the world frame, m; enables the reachability filter.
        traversable: (rows, cols) bool, where the robot may stand (e.g. from
            ``flightstack.planning.traversable_mask``); FREE cells when ``None``.

    Returns:
        The frontiers, in deterministic order (clusters in raster order, then chunks along
        the boundary). ``cluster_id`` numbers the kept clusters from 0. With reachability
        required, a robot on a non-traversable cell reaches the components within
        clearance + 2 cells of it; with none there, the list is empty.

    Raises:
        InvalidInput: If the arrays do not match ``spec``, ``grid_states`` holds other
            values than ``CellState`` codes, or ``robot_xy`` is off the grid while
            reachability is required.
    """
    states = np.asarray(grid_states)
    if states.shape != spec.shape:
        raise InvalidInput(f"grid_states shape {states.shape} != spec shape {spec.shape}")
    if states.min() < _UNKNOWN or states.max() > _OCCUPIED:
        raise InvalidInput("grid_states must hold CellState codes (-1, 0, 1), not raw values")
    if traversable is None:
        traversable = np.asarray(states == _FREE)
    elif traversable.shape != spec.shape:
        raise InvalidInput(f"traversable shape {traversable.shape} != spec shape {spec.shape}")
    cells = frontier_cells(states, spec, config.obstacle_clearance_m)
    opening = config.open_unknown_cells > 0 and config.open_min_cells < config.min_cells
    floor = config.open_min_cells if opening else config.min_cells
    cell_r, cell_c, starts = label_regions(cells, floor)
    if (config.min_unknown_cells > 0 or opening) and starts.shape[0] > 1:
        cell_r, cell_c, starts = _drop_pockets(states, cell_r, cell_c, starts, config)
    if starts.shape[0] <= 1:
        return []
    # Only clusters that will be split (n_parts >= 2) need the walk order.
    cell_r, cell_c = order_along(cell_r, cell_c, starts, 2 * config.max_cells)
    goal_ok = np.ascontiguousarray(_goal_mask(traversable, spec, config, robot_xy))
    chunks = _chunk_kernel(cell_r, cell_c, starts, config.max_cells, goal_ok)
    return _to_frontiers(spec, *chunks)


def _drop_pockets(
    states: npt.NDArray[np.integer],
    cell_r: IntArray,
    cell_c: IntArray,
    starts: IntArray,
    config: FrontierConfig,
) -> tuple[IntArray, IntArray, IntArray]:
    """Remove the clusters whose bordering unknown regions are all smaller than their limit.

    The limit is ``min_unknown_cells``, and for a cluster of fewer than ``min_cells`` cells
    (kept so far by ``open_min_cells``) at least ``open_unknown_cells``.
    """
    # Padded by one cell all round, so that every frontier cell has four neighbours.
    sizes = np.pad(region_sizes(states == _UNKNOWN, connectivity=4), 1)
    touched = np.zeros(cell_r.shape[0], dtype=np.int64)
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        touched = np.maximum(touched, sizes[cell_r + 1 + dr, cell_c + 1 + dc])
    counts = np.diff(starts)
    limit = np.where(
        counts < config.min_cells,
        max(config.min_unknown_cells, config.open_unknown_cells),
        config.min_unknown_cells,
    )
    keep = np.maximum.reduceat(touched, starts[:-1]) >= limit
    if keep.all():
        return cell_r, cell_c, starts
    cells_kept = np.repeat(keep, counts)
    new_starts = np.zeros(int(keep.sum()) + 1, dtype=np.int64)
    np.cumsum(counts[keep], out=new_starts[1:])
    return cell_r[cells_kept], cell_c[cells_kept], new_starts


def _goal_mask(
    traversable: BoolArray,
    spec: GridSpec,
    config: FrontierConfig,
    robot_xy: tuple[float, float] | None,
) -> BoolArray:
    """Cells a goal may sit on: traversable and, if required, in the robot's component."""
    trav = np.asarray(traversable, dtype=bool)
    if not config.require_reachable or robot_xy is None:
        return trav
    row, col = spec.cell_of(float(robot_xy[0]), float(robot_xy[1]))
    if not spec.contains_cell(row, col):
        raise InvalidInput(f"robot_xy {robot_xy} lies outside the grid")
    if trav[row, col]:
        seeds = np.array([[row, col]], dtype=np.int64)
    else:
        # A robot standing on a non-traversable cell (e.g. inside an inflation halo) can
        # still step into any traversable component within clearance + 2 cells of it.
        radius = math.ceil(config.obstacle_clearance_m / spec.resolution_m - 1e-9) + 2
        r0, c0 = max(row - radius, 0), max(col - radius, 0)
        near_r, near_c = np.nonzero(trav[r0 : row + radius + 1, c0 : col + radius + 1])
        seeds = np.stack([near_r + r0, near_c + c0], axis=1).astype(np.int64)
    return flood_fill(trav, seeds, config.reach_connectivity)


def _to_frontiers(
    spec: GridSpec,
    cluster: IntArray,
    size: IntArray,
    centroid_rc: npt.NDArray[np.float64],
    goal_rc: IntArray,
) -> list[Frontier]:
    """Build ``Frontier`` values from the kernel's per-chunk arrays (goal -1 = dropped)."""
    keep = goal_rc[:, 0] >= 0
    goal_rc, centroid_rc = goal_rc[keep], centroid_rc[keep]
    goal_x, goal_y = spec.cell_to_world(goal_rc[:, 0], goal_rc[:, 1])
    # Fractional cell coordinates map to world points the same way as cell indices.
    cen_x, cen_y = spec.cell_to_world(centroid_rc[:, 0], centroid_rc[:, 1])
    return [
        Frontier((int(g[0]), int(g[1])), (gx, gy), (cx, cy), int(n), int(k))
        for g, gx, gy, cx, cy, n, k in zip(
            goal_rc.tolist(),
            goal_x.tolist(),
            goal_y.tolist(),
            cen_x.tolist(),
            cen_y.tolist(),
            size[keep].tolist(),
            cluster[keep].tolist(),
            strict=True,
        )
    ]


@_jit
def _frontier_mask(
    states: npt.NDArray[np.int8], half_widths: npt.NDArray[np.int64]
) -> npt.NDArray[np.bool_]:
    """FREE cells with a 4-neighbour UNKNOWN and no OCCUPIED cell in the halo.

    The halo holds, for each row offset ``dr = k - R`` (``R = len(half_widths) // 2``), the
    cells ``|dc| <= half_widths[k]``; per-row prefix counts of occupied cells make each
    check O(R) instead of O(R^2).
    """
    rows, cols = states.shape
    reach = half_widths.shape[0] // 2
    occupied_before = np.zeros((rows, cols + 1), dtype=np.int32)
    for r in range(rows):
        for c in range(cols):
            occupied_before[r, c + 1] = occupied_before[r, c] + (states[r, c] == _OCCUPIED)
    mask = np.zeros((rows, cols), dtype=np.bool_)
    for r in range(rows):
        for c in range(cols):
            if states[r, c] != _FREE or not (
                (r > 0 and states[r - 1, c] == _UNKNOWN)
                or (r + 1 < rows and states[r + 1, c] == _UNKNOWN)
                or (c > 0 and states[r, c - 1] == _UNKNOWN)
                or (c + 1 < cols and states[r, c + 1] == _UNKNOWN)
            ):
                continue
            clear = True
            for k in range(max(0, reach - r), min(2 * reach + 1, rows - r + reach)):
                row = r + k - reach
                lo = max(c - half_widths[k], 0)
                hi = min(c + half_widths[k] + 1, cols)
                if occupied_before[row, hi] > occupied_before[row, lo]:
                    clear = False
                    break
            mask[r, c] = clear
    return mask


@_jit
def _chunk_goal(
    lr: npt.NDArray[np.int64], lc: npt.NDArray[np.int64], goal_ok: npt.NDArray[np.bool_]
) -> tuple[float, float, int]:
    """Centroid (row, col) of a chunk's cells and the index of its goal (-1 if none)."""
    mean_r = lr.sum() / lr.shape[0]
    mean_c = lc.sum() / lc.shape[0]
    best = -1
    best_d = math.inf
    for i in range(lr.shape[0]):
        if goal_ok[lr[i], lc[i]]:
            d = (lr[i] - mean_r) ** 2 + (lc[i] - mean_c) ** 2
            if d < best_d:  # strict: ties go to the first cell in walk order
                best_d = d
                best = i
    return mean_r, mean_c, best


@_jit
def _chunk_kernel(
    cell_r: npt.NDArray[np.int64],
    cell_c: npt.NDArray[np.int64],
    starts: npt.NDArray[np.int64],
    max_cells: int,
    goal_ok: npt.NDArray[np.bool_],
) -> tuple[IntArray, IntArray, npt.NDArray[np.float64], IntArray]:
    """Cut each (ordered) cluster into chunks and pick each chunk's goal.

    Returns:
        Per chunk: cluster index, size, centroid (row, col) and goal (row, col), -1 if none.
    """
    n_clusters = starts.shape[0] - 1
    total = 0
    for k in range(n_clusters):
        total += max(1, (starts[k + 1] - starts[k]) // max_cells)
    cluster = np.empty(total, dtype=np.int64)
    size = np.empty(total, dtype=np.int64)
    centroid = np.empty((total, 2), dtype=np.float64)
    goal = np.full((total, 2), -1, dtype=np.int64)
    m = 0
    for k in range(n_clusters):
        n = starts[k + 1] - starts[k]
        parts = n // max_cells
        step = n if parts <= 1 else -(-n // parts)
        for first in range(starts[k], starts[k + 1], step):
            lr = cell_r[first : min(first + step, starts[k + 1])]
            lc = cell_c[first : min(first + step, starts[k + 1])]
            mean_r, mean_c, best = _chunk_goal(lr, lc, goal_ok)
            cluster[m] = k
            size[m] = lr.shape[0]
            centroid[m, 0] = mean_r
            centroid[m, 1] = mean_c
            if best >= 0:
                goal[m, 0] = lr[best]
                goal[m, 1] = lc[best]
            m += 1
    return cluster[:m], size[:m], centroid[:m], goal[:m]
