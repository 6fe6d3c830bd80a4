"""One exploration decision in flight: survey the map, choose a goal, plan the way there.

The steps are those of the training env (``training.env_state.observe`` / ``plan_move``) on
the same flight-stack functions, so a flight and a training episode decide alike:

1. ``traversable_mask`` of the map with the robot's cell forced open (for flight: inside the
   geofence, and keeping clear of the unseen side of seen obstacles, ``flight_mask``);
2. ``detect_frontiers`` with the reachability filter, then the planner's own connectivity
   (4-connected without corner cutting) removes what A* could not reach;
3. the blacklist removes goals that failed recently;
4. the selector picks one (``selection.GoalSelector``);
5. ``plan`` + ``shortcut``: A* over known-free cells, reduced to line-of-sight waypoints.

Flight adds one safety rule the teleporting env does not need: paths keep
``unknown_clearance_m`` away from unknown space (``Survey.safe``), since an unseen pole may
stand on the first unknown cell. A frontier goal lies next to unknown space by definition,
so the flight goes to its *stand-off*: the safe cell nearest the goal (within
``standoff_max_m``), from where the spin-scan still sees the frontier.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from flightstack.core.errors import NoPathFound
from flightstack.core.types import Frontier, GridSpec, Pose, RangeScan
from flightstack.exploration.frontiers import FrontierConfig, detect_frontiers, frontier_cells
from flightstack.mapping import CellState, OccupancyGrid
from flightstack.mission.blacklist import FrontierBlacklist
from flightstack.planning import Path as GridPath
from flightstack.planning import (
    PlannerConfig,
    connect_pocket,
    distance_field,
    grow,
    keep_clear_of,
    line_of_sight,
    plan,
    shortcut,
    traversable_mask,
)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)


@dataclass(frozen=True, eq=False)
class Survey:
    """The map as one decision sees it.

    Attributes:
        time_s: Vehicle time of the survey, s.
        pose: Robot pose, ENU.
        states: int8 (rows, cols) map states (read-only snapshot).
        spec: Map geometry.
        traversable: bool (rows, cols) planner mask, robot cell forced open.
        safe: ``traversable`` kept ``unknown_clearance_m`` from unknown cells (flight paths).
        robot_cell: (row, col) of the robot, clipped into the grid.
        frontiers: Candidates: reachable and not blacklisted.
        blacklisted: Reachable frontiers the blacklist holds back.
        detected: Frontiers found before the reachability and blacklist filters.
        frontiers_ms: Wall time of steps 1-3, ms.
    """

    time_s: float
    pose: Pose
    states: npt.NDArray[np.int8]
    spec: GridSpec
    traversable: BoolArray
    safe: BoolArray
    robot_cell: tuple[int, int]
    frontiers: list[Frontier]
    blacklisted: list[Frontier]
    detected: int
    frontiers_ms: float

    @property
    def start_xy(self) -> tuple[float, float]:
        """Where plans start: the robot's (clipped) cell centre.

        A robot just outside the grid (e.g. after a geofence breach) still gets a path; the
        flight itself starts at the robot (``FlightPath.waypoints[0]``).
        """
        return self.spec.center_of(*self.robot_cell)


@dataclass(frozen=True, eq=False)
class FlightPath:
    """A planned path for the follower.

    Attributes:
        waypoints: float (k, 2) line-of-sight waypoints, m; the first is the robot position.
        cells: int64 (n, 2) full A* cell path.
        length_m: Metric length of the A* path (the training env's measure), m.
        plan_ms: Wall time of planning and shortening, ms.
    """

    waypoints: FloatArray
    cells: IntArray
    length_m: float
    plan_ms: float


def clipped_cell(spec: GridSpec, x: float, y: float) -> tuple[int, int]:
    """(row, col) of a world point, clipped into the grid."""
    r, c = spec.cell_of(x, y)
    return (min(max(r, 0), spec.rows - 1), min(max(c, 0), spec.cols - 1))


def with_shadows(
    states: npt.NDArray[np.int8], spec: GridSpec, shadow_m: float
) -> npt.NDArray[np.int8]:
    """``states`` with the probable unseen rest of each seen obstacle marked occupied.

    A range finder sees a pole's near face only; the unknown cells within ``shadow_m`` of an
    occupied cell (a pole's diameter) may be the rest of it. Treating them as occupied keeps
    paths from grazing the unseen side of an obstacle; once seen, they are what they are.
    """
    radius = round(shadow_m / spec.resolution_m)
    occupied = states == CellState.OCCUPIED
    if radius < 1 or not occupied.any():
        return states
    near = grow(occupied, float(radius))
    out = states.copy()
    out[near & (states == CellState.UNKNOWN)] = CellState.OCCUPIED
    return out


def fence_cells(
    spec: GridSpec, x_min: float, x_max: float, y_min: float, y_max: float
) -> BoolArray:
    """The cells whose centre lies in the box [x_min, x_max] x [y_min, y_max], m, ENU.

    The flight's geofence mask (``geofence_for``); the training env of a profile that models
    the fence (``EnvConfig.fence_margin_m``) builds the same cells with ``arena_fence``.
    """
    xs, ys = spec.cell_to_world(np.arange(spec.rows)[:, None], np.arange(spec.cols)[None, :])
    return np.asarray((xs >= x_min) & (xs <= x_max) & (ys >= y_min) & (ys <= y_max))


def arena_fence(spec: GridSpec, margin_m: float) -> BoolArray:
    """``fence_cells`` of the map's own square shrunk by ``margin_m``, m.

    The map must cover its arena exactly, as the env's and the flight's do.
    """
    x_max = spec.origin_x + spec.cols * spec.resolution_m
    y_max = spec.origin_y + spec.rows * spec.resolution_m
    return fence_cells(spec, spec.origin_x + margin_m, x_max - margin_m,
                       spec.origin_y + margin_m, y_max - margin_m)  # fmt: skip


def flight_mask(
    states: npt.NDArray[np.int8],
    spec: GridSpec,
    planner_cfg: PlannerConfig,
    robot_cell: tuple[int, int],
    fence: BoolArray | None = None,
    shadow_m: float = 0.0,
    open_pocket: bool = False,
) -> BoolArray:
    """The planner's traversable mask for flight: shadows of seen obstacles, inside the fence.

    Paths and frontier goals must stay inside the fence: the fence clamps setpoints, so a
    path outside it would be flown along the fence instead, next to whatever the planner
    was keeping clear of. ``shadow_m`` > 0 applies ``with_shadows`` first. The robot's own
    cell stays open so it can always leave; ``open_pocket`` also opens a way out of a pocket
    (``connect_pocket``; for planning only: a path check must not open anything).
    """
    trav = traversable_mask(with_shadows(states, spec, shadow_m), spec, planner_cfg, robot_cell)
    passable = np.equal(states, CellState.FREE)
    if fence is not None:
        inside = _fence_with_way_in(fence, robot_cell)
        trav &= inside
        passable &= inside
        trav[robot_cell] = True
    if open_pocket:
        connect_pocket(trav, passable, robot_cell, planner_cfg.allow_corner_cutting)
    return trav


def unknown_hazard(states: npt.NDArray[np.int8], spec: GridSpec, min_area_m2: float) -> BoolArray:
    """Unknown cells that may hide an obstacle: those in blobs of at least ``min_area_m2``.

    A 4-beam spin leaves single unknown cells between its rays inside known space. An
    obstacle nobody has seen cannot hide there (a ray through any part of it would have hit
    it), so blobs smaller than the smallest obstacle's footprint are no hazard; keeping
    clear of every one of them would perforate the free space.
    """
    unknown = np.equal(states, CellState.UNKNOWN)
    min_cells = min_area_m2 / (spec.resolution_m * spec.resolution_m)
    if min_cells <= 1.0:
        return unknown
    labels, n = ndimage.label(unknown, structure=_EIGHT)
    if n == 0:
        return unknown
    sizes = np.bincount(labels.ravel())
    big = sizes >= min_cells
    big[0] = False
    hazard: BoolArray = big[labels]
    return hazard


def _fence_with_way_in(fence: BoolArray, cell: tuple[int, int]) -> BoolArray:
    """The (box-shaped) fence mask, plus the straight way in from ``cell`` when it is outside."""
    if fence[cell]:
        return fence
    rows = np.flatnonzero(fence.any(axis=1))
    cols = np.flatnonzero(fence.any(axis=0))
    if rows.size == 0 or cols.size == 0:
        return fence
    r, c = cell
    rr = min(max(r, int(rows[0])), int(rows[-1]))
    cc = min(max(c, int(cols[0])), int(cols[-1]))
    out = fence.copy()
    out[min(r, rr) : max(r, rr) + 1, min(c, cc) : max(c, cc) + 1] = True
    return out


def survey(
    grid: OccupancyGrid,
    pose: Pose,
    frontier_cfg: FrontierConfig,
    planner_cfg: PlannerConfig,
    blacklist: FrontierBlacklist,
    now_s: float,
    fence: BoolArray | None = None,
    shadow_m: float = 0.0,
    unknown_clearance_m: float = 0.0,
    hazard_min_area_m2: float = 0.1,
    safe_shadow_m: float = 0.0,
) -> Survey:
    """Steps 1-3 of the module docstring (``fence`` and ``shadow_m``: see ``flight_mask``).

    ``unknown_clearance_m`` > 0 builds ``Survey.safe`` (see the module docstring) away from
    the unknown blobs of at least ``hazard_min_area_m2`` (``unknown_hazard``), on the flight
    mask with ``safe_shadow_m`` shadows (the ones the in-flight path check applies, so a
    fresh path is not found blocked at once); the frontiers and their reachability use the
    env's ``traversable`` mask either way.
    """
    t0 = time.perf_counter()
    states = grid.states()
    spec = grid.spec
    rc = clipped_cell(spec, pose.x, pose.y)
    trav = flight_mask(states, spec, planner_cfg, rc, fence, shadow_m, open_pocket=True)
    base = trav
    if safe_shadow_m != shadow_m:
        base = flight_mask(states, spec, planner_cfg, rc, fence, safe_shadow_m, open_pocket=True)
    safe = safe_mask(states, spec, planner_cfg, rc, trav, base, unknown_clearance_m,
                     hazard_min_area_m2)  # fmt: skip
    robot_xy = spec.center_of(*rc)
    found = detect_frontiers(states, spec, frontier_cfg, robot_xy=robot_xy, traversable=trav)
    reachable = _reachable(found, trav, rc, planner_cfg.allow_corner_cutting)
    allowed, blocked = blacklist.split(reachable, now_s)
    ms = (time.perf_counter() - t0) * 1e3
    return Survey(now_s, pose, states, spec, trav, safe, rc, allowed, blocked, len(found), ms)


def safe_mask(
    states: npt.NDArray[np.int8],
    spec: GridSpec,
    planner_cfg: PlannerConfig,
    robot_cell: tuple[int, int],
    traversable: BoolArray,
    base: BoolArray,
    unknown_clearance_m: float,
    hazard_min_area_m2: float = 0.1,
) -> BoolArray:
    """``Survey.safe``: ``base`` kept ``unknown_clearance_m`` from unknown hazards.

    ``base`` is the flight mask the path check uses (with its shadows); a robot left in a
    pocket of it gets a way out over ``traversable`` (``connect_pocket``). The training env
    of a profile that stops at stand-offs (``EnvConfig.standoff_max_m``) builds the same mask.
    """
    if unknown_clearance_m > 0:
        hazard = unknown_hazard(states, spec, hazard_min_area_m2)
        safe = keep_clear_of(base, hazard, spec, unknown_clearance_m, robot_cell)
    else:
        safe = base.copy()
    connect_pocket(safe, traversable, robot_cell, planner_cfg.allow_corner_cutting)
    return safe


def _reachable(
    found: list[Frontier], trav: BoolArray, rc: tuple[int, int], corner_cutting: bool
) -> list[Frontier]:
    if not found:
        return []
    labels, _ = ndimage.label(trav, structure=_EIGHT if corner_cutting else _FOUR)
    mine = labels[rc]
    if mine == 0:
        return []
    return [f for f in found if labels[f.goal_cell] == mine]


def plan_path(
    s: Survey, goal_xy: tuple[float, float], planner_cfg: PlannerConfig, standoff_max_m: float = 1.0
) -> FlightPath:
    """Step 5: A* from the robot to the stand-off of ``goal_xy`` on ``s.safe``, then shortcut.

    The stand-off is the goal itself when it is safe, else the safe cell nearest it within
    ``standoff_max_m`` that the robot can reach (``standoff_cell``).

    Raises:
        NoPathFound: No safe cell near the goal can be reached.
    """
    t0 = time.perf_counter()
    path = _plan_to_standoff(s, goal_xy, planner_cfg, standoff_max_m)
    return _flight_path(s, path.cells, path.length_m, t0)


def flight_distance_m(
    s: Survey, goal_xy: tuple[float, float], planner_cfg: PlannerConfig, standoff_max_m: float
) -> float:
    """Length of the A* path ``plan_path`` would fly to ``goal_xy``, m; inf when there is none.

    This is the flight's own measure of a goal's cost (on ``Survey.safe``, to the stand-off),
    which can be far longer than the env's on ``Survey.traversable``: a goal 2.7 m away whose
    straight way passes unknown cells had 52.8 m of flight path (SITL, MAVLink seed 9).
    """
    try:
        return _plan_to_standoff(s, goal_xy, planner_cfg, standoff_max_m).length_m
    except NoPathFound:
        return math.inf


def _plan_to_standoff(
    s: Survey, goal_xy: tuple[float, float], planner_cfg: PlannerConfig, standoff_max_m: float
) -> GridPath:
    target = standoff_cell(s, s.spec.cell_of(*goal_xy), standoff_max_m)
    if target is None:
        raise NoPathFound(f"no safe cell within {standoff_max_m:.2f} m of the goal {goal_xy}")
    xy = s.spec.center_of(*target)
    return plan(s.states, s.spec, s.start_xy, xy, planner_cfg, traversable=s.safe)


def standoff_cell(s: Survey, goal: tuple[int, int], max_m: float) -> tuple[int, int] | None:
    """The cell of ``s.safe`` nearest ``goal`` (<= ``max_m``) in the robot's safe component.

    Args:
        s: The survey (its ``safe`` mask and robot cell).
        goal: (row, col) of the frontier goal.
        max_m: Search radius, m.

    Returns:
        (row, col), or None when no reachable safe cell lies that close.
    """
    safe = s.safe
    gr, gc = goal
    if not s.spec.contains_cell(gr, gc):
        return None
    labels, _ = ndimage.label(safe, structure=_FOUR)
    mine = labels[s.robot_cell]
    if mine == 0:
        return None
    if labels[gr, gc] == mine:
        return goal
    reach = max(1, math.ceil(max_m / s.spec.resolution_m))
    r0, r1 = max(0, gr - reach), min(safe.shape[0], gr + reach + 1)
    c0, c1 = max(0, gc - reach), min(safe.shape[1], gc + reach + 1)
    rr, cc = np.nonzero(labels[r0:r1, c0:c1] == mine)
    if rr.size == 0:
        return None
    d2 = (rr + r0 - gr) ** 2 + (cc + c0 - gc) ** 2
    best = int(np.argmin(d2))
    if d2[best] > reach * reach:
        return None
    return (int(rr[best]) + r0, int(cc[best]) + c0)


def _flight_path(s: Survey, cells: IntArray, length_m: float, t0: float) -> FlightPath:
    wp_cells = shortcut(cells, s.safe)
    x, y = s.spec.cell_to_world(wp_cells[:, 0], wp_cells[:, 1])
    waypoints = np.stack([x, y], axis=1)
    waypoints[0] = (s.pose.x, s.pose.y)
    ms = (time.perf_counter() - t0) * 1e3
    return FlightPath(waypoints, cells, length_m, ms)


def plan_home(s: Survey, home_xy: tuple[float, float], planner_cfg: PlannerConfig) -> FlightPath:
    """A path home over safe known-free cells (``Survey.safe``).

    If home itself is blocked, the path ends on the reachable safe cell nearest home.

    Raises:
        NoPathFound: No known-free cell near home is reachable at all.
    """
    t0 = time.perf_counter()
    try:
        path = plan(s.states, s.spec, s.start_xy, home_xy, planner_cfg, traversable=s.safe)
        return _flight_path(s, path.cells, path.length_m, t0)
    except NoPathFound:
        pass
    cut = planner_cfg.allow_corner_cutting
    field = distance_field(s.safe, s.robot_cell, allow_corner_cutting=cut)
    rows, cols = np.nonzero(np.isfinite(field))
    if rows.size == 0:
        raise NoPathFound("no known-free cell is reachable from here")
    hx, hy = s.spec.cell_to_world(rows, cols)
    best = int(np.argmin(np.hypot(hx - home_xy[0], hy - home_xy[1])))
    target = s.spec.center_of(int(rows[best]), int(cols[best]))
    path = plan(s.states, s.spec, s.start_xy, target, planner_cfg, traversable=s.safe)
    return _flight_path(s, path.cells, path.length_m, t0)


def path_is_clear(
    waypoints: FloatArray, spec: GridSpec, traversable: BoolArray
) -> tuple[bool, int]:
    """Whether every segment of a polyline stays on traversable cells.

    Args:
        waypoints: (k, 2) world points, m; the first is where the robot is (its cell is
            not tested: the mask forces it open).
        spec: Map geometry.
        traversable: The current planner mask.

    Returns:
        (clear, index of the first blocked segment or -1).
    """
    rows, cols = spec.world_to_cell(waypoints[:, 0], waypoints[:, 1])
    inside = spec.contains_cell(rows, cols)
    for i in range(len(waypoints) - 1):
        if not (inside[i] and inside[i + 1]):
            return False, i
        if not line_of_sight(
            traversable, int(rows[i]), int(cols[i]), int(rows[i + 1]), int(cols[i + 1])
        ):
            return False, i
    return True, -1


def path_stays_clear(
    states: npt.NDArray[np.int8],
    spec: GridSpec,
    planner_cfg: PlannerConfig,
    waypoints: FloatArray,
    fence: BoolArray | None = None,
    shadow_m: float = 0.0,
) -> tuple[bool, int]:
    """``path_is_clear`` of the rest of a flight path on the current map, computed locally.

    The flight mask is built only over the path's bounding box grown by the inflation and
    shadow reach (what can influence a cell), so re-checking a path a few times a second
    costs a fraction of a full-map mask.

    Args:
        states: int8 (rows, cols) map states.
        spec: Map geometry.
        planner_cfg: Planner set-up (robot radius).
        waypoints: (k, 2) remaining path, m; the first point is the robot.
        fence: Cells inside the geofence, (rows, cols).
        shadow_m: Shadow reach of seen obstacles, m (``with_shadows``).

    Returns:
        (clear, index of the first blocked segment or -1).
    """
    rows, cols = spec.world_to_cell(waypoints[:, 0], waypoints[:, 1])
    if not bool(np.all(spec.contains_cell(rows, cols))):
        return False, 0
    reach = int(np.ceil((planner_cfg.robot_radius_m + shadow_m) / spec.resolution_m)) + 2
    r0, r1 = max(0, int(rows.min()) - reach), min(spec.rows, int(rows.max()) + reach + 1)
    c0, c1 = max(0, int(cols.min()) - reach), min(spec.cols, int(cols.max()) + reach + 1)
    sub = GridSpec(spec.origin_x + c0 * spec.resolution_m, spec.origin_y + r0 * spec.resolution_m,
                   spec.resolution_m, r1 - r0, c1 - c0)  # fmt: skip
    start = (int(rows[0]) - r0, int(cols[0]) - c0)
    sub_fence = None if fence is None else fence[r0:r1, c0:c1]
    trav = flight_mask(states[r0:r1, c0:c1], sub, planner_cfg, start, sub_fence, shadow_m)
    return path_is_clear(waypoints, sub, trav)


def segment_is_safe(
    states: npt.NDArray[np.int8],
    spec: GridSpec,
    a_xy: tuple[float, float],
    b_xy: tuple[float, float],
    radius_m: float,
    clearance_m: float,
    fence: BoolArray | None = None,
) -> bool:
    """True when a straight flight from ``a_xy`` to ``b_xy`` is safe on the current map.

    Safe: no OCCUPIED cell within ``radius_m`` of the segment (the planner's inflation), no
    UNKNOWN cell within ``clearance_m`` of it (an unseen pole may stand there), and every
    cell it crosses inside the map and the geofence. Cell centres are measured, as the
    planner's inflation does; computed on the segment's bounding box only.

    Args:
        states: int8 (rows, cols) map states.
        spec: Map geometry.
        a_xy: Segment start, world m.
        b_xy: Segment end, world m.
        radius_m: Keep this far from obstacles, m.
        clearance_m: Keep this far from unknown cells, m.
        fence: Cells inside the geofence, (rows, cols); None = everywhere.
    """
    a = np.asarray(a_xy, dtype=np.float64)
    b = np.asarray(b_xy, dtype=np.float64)
    ends_r, ends_c = spec.world_to_cell(np.array([a[0], b[0]]), np.array([a[1], b[1]]))
    if not bool(np.all(spec.contains_cell(ends_r, ends_c))):
        return False
    reach = int(np.ceil(max(radius_m, clearance_m) / spec.resolution_m)) + 1
    r0, r1 = max(0, int(ends_r.min()) - reach), min(spec.rows, int(ends_r.max()) + reach + 1)
    c0, c1 = max(0, int(ends_c.min()) - reach), min(spec.cols, int(ends_c.max()) + reach + 1)
    rr, cc = np.mgrid[r0:r1, c0:c1]
    x = spec.origin_x + (cc + 0.5) * spec.resolution_m
    y = spec.origin_y + (rr + 0.5) * spec.resolution_m
    d = b - a
    length2 = float(d @ d)
    t = np.zeros_like(x) if length2 < 1e-12 else ((x - a[0]) * d[0] + (y - a[1]) * d[1]) / length2
    t = np.clip(t, 0.0, 1.0)
    dist = np.hypot(x - (a[0] + t * d[0]), y - (a[1] + t * d[1]))
    window = states[r0:r1, c0:c1]
    if np.any((window == CellState.OCCUPIED) & (dist <= radius_m)):
        return False
    if np.any((window == CellState.UNKNOWN) & (dist <= clearance_m)):
        return False
    on_line = dist <= 0.5 * spec.resolution_m
    return fence is None or bool(np.all(fence[r0:r1, c0:c1][on_line]))


def expected_flight_s(length_m: float, speed_m_s: float) -> float:
    """Nominal time to fly a path of ``length_m`` at ``speed_m_s``, s."""
    return length_m / speed_m_s if speed_m_s > 0.0 else math.inf


def warm_up(frontier_cfg: FrontierConfig, planner_cfg: PlannerConfig) -> None:
    """Run every compiled kernel once on a tiny map.

    The first decision in flight then does not pay numba's cache load (hundreds of ms, which
    is seconds of vehicle time in a fast SITL).
    """
    # Big enough for frontier clusters long enough to be split (the clustering and boundary
    # ordering kernels run only then): a 2.5 m scan with a few hits in a 7 m square.
    spec = GridSpec.centered(7.0, 0.1)
    grid = OccupancyGrid(spec)
    angles = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    readings = np.where(np.arange(360) % 45 == 0, 1.2, np.inf)
    grid.integrate(RangeScan.from_readings(angles, readings, 2.5), Pose(0.0, 0.0, 1.0))
    frontier_cells(grid.states(), spec, frontier_cfg.obstacle_clearance_m)
    blacklist = FrontierBlacklist(0.1, 1.0, 1)
    fence = np.ones(spec.shape, dtype=np.bool_)
    s = survey(grid, Pose(0.0, 0.0, 1.0), frontier_cfg, planner_cfg, blacklist, 0.0, fence,
               0.0, 0.2, 0.1, 0.3)  # fmt: skip
    free = np.argwhere(s.traversable)
    if len(free) > 1:
        goal = s.spec.center_of(int(free[-1][0]), int(free[-1][1]))
        with contextlib.suppress(NoPathFound):
            plan_path(s, goal, planner_cfg)
        with contextlib.suppress(NoPathFound):
            plan_home(s, goal, planner_cfg)
        path_is_clear(np.array([s.start_xy, goal]), s.spec, s.traversable)
        path_stays_clear(s.states, s.spec, planner_cfg, np.array([s.start_xy, goal]), fence, 0.3)
    cut = planner_cfg.allow_corner_cutting
    distance_field(s.traversable, s.robot_cell, allow_corner_cutting=cut)
