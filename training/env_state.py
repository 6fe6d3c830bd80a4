"""The state behind ``FrontierSelectionEnv``: the running episode and the current decision.

Kept apart from the gymnasium adapter so that the evaluator and tests can read it, and so
each piece of the step (observe, plan, move) is a small function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
import numpy.typing as npt

from flightstack.core.errors import NoPathFound
from flightstack.core.types import Frontier, GridSpec, Pose
from flightstack.exploration.frontiers import detect_frontiers
from flightstack.exploration.observation import Observation, encode
from flightstack.mapping import CellState, OccupancyGrid
from flightstack.mission.decision import Survey, arena_fence, flight_mask, plan_path, safe_mask
from flightstack.planning import (
    POCKET_MAX_CELLS,
    astar,
    connect_pocket,
    path_length_cells,
    shortcut,
    traversable_mask,
)
from sim_hil.world import World
from training.profiles import EnvConfig

FloatArray = npt.NDArray[np.float64]
Cell = tuple[int, int]

_MOVES = np.array(
    [[-1, 0], [1, 0], [0, -1], [0, 1], [-1, -1], [-1, 1], [1, -1], [1, 1]], dtype=np.int64
)


@numba.njit(cache=True, nogil=True)
def _component(
    trav: npt.NDArray[np.bool_], r0: int, c0: int, n_moves: int
) -> npt.NDArray[np.bool_]:
    """Cells of ``trav`` connected to (r0, c0) by the first ``n_moves`` moves (4 or 8)."""
    rows, cols = trav.shape
    seen = np.zeros((rows, cols), dtype=np.bool_)
    if not trav[r0, c0]:
        return seen
    queue = np.empty(rows * cols, dtype=np.int64)
    seen[r0, c0] = True
    queue[0] = r0 * cols + c0
    head, tail = 0, 1
    while head < tail:
        r, c = divmod(queue[head], cols)
        head += 1
        for k in range(n_moves):
            nr, nc = r + _MOVES[k, 0], c + _MOVES[k, 1]
            if 0 <= nr < rows and 0 <= nc < cols and trav[nr, nc] and not seen[nr, nc]:
                seen[nr, nc] = True
                queue[tail] = nr * cols + nc
                tail += 1
    return seen


def reachable_component(
    traversable: npt.NDArray[np.bool_], cell: Cell, corner_cutting: bool
) -> npt.NDArray[np.bool_]:
    """The traversable cells the planner can reach from ``cell`` (bool mask).

    8-connected with corner cutting, else 4-connected: a diagonal move that cuts no blocked
    corner always has a 4-connected detour, so the reachable sets are the same.
    """
    trav = np.ascontiguousarray(traversable, dtype=np.bool_)
    result: npt.NDArray[np.bool_] = _component(trav, cell[0], cell[1], 8 if corner_cutting else 4)
    return result


@dataclass
class Episode:
    """Mutable state of one episode.

    Attributes:
        world: The forest.
        grid: The occupancy map being built.
        pose: The drone's pose, ENU, m.
        seed: The episode seed (world, start and noise derive from it).
        rng: Sensor-noise generator.
        steps: Decisions taken (failed ones included).
        failed_steps: Decisions that did not move the drone.
        path_m: Total planned path length so far, m.
        trajectory: Every planned path point so far (x, y), m, from the start.
        coverage: (path_m, known fraction) after each scan.
        failed: Goal cells that failed since the last move.
        true_occupied: The world rasterised on the grid, computed on demand.
        heading_rad: The heading the route beams look along (``EnvConfig.route_beams``),
            ENU, rad: the start's, turned by ``route_turn_rad`` at every stop.
    """

    world: World
    grid: OccupancyGrid
    pose: Pose
    seed: int
    rng: np.random.Generator
    steps: int = 0
    failed_steps: int = 0
    path_m: float = 0.0
    trajectory: list[tuple[float, float]] = field(default_factory=list)
    coverage: list[tuple[float, float]] = field(default_factory=list)
    failed: set[Cell] = field(default_factory=set)
    true_occupied: npt.NDArray[np.bool_] | None = None
    heading_rad: float = 0.0

    def __post_init__(self) -> None:
        """Start the trajectory at the start pose."""
        if not self.trajectory:
            self.trajectory.append((self.pose.x, self.pose.y))

    def move_to(self, goal_xy: tuple[float, float], points: FloatArray, length_m: float) -> None:
        """Teleport to ``goal_xy`` (yaw 0, height kept) after flying ``points``."""
        self.pose = Pose(float(goal_xy[0]), float(goal_xy[1]), self.pose.z, 0.0)
        self.trajectory.extend((float(x), float(y)) for x, y in points[1:])
        self.path_m += length_m
        self.steps += 1
        self.failed.clear()

    def record_coverage(self, known_fraction: float) -> None:
        """Append (distance so far, known fraction) to the coverage curve."""
        self.coverage.append((self.path_m, float(known_fraction)))


@dataclass(frozen=True, eq=False)
class Decision:
    """What the agent decides on after a scan.

    Attributes:
        states: (rows, cols) int8 map.
        traversable: (rows, cols) bool planner mask from the robot's cell.
        component: (rows, cols) bool, the traversable cells the robot can reach (its own
            cell excluded).
        robot_cell: The robot's (row, col), clipped into the grid.
        candidates: The frontiers offered (all detected ones in ``paper``).
        reachable: (len(candidates),) bool, the planner can reach the goal.
        observation: The encoder's output for ``candidates``.
        action_mask: (K,) bool, the slots the agent may choose.
    """

    states: npt.NDArray[np.int8]
    traversable: npt.NDArray[np.bool_]
    component: npt.NDArray[np.bool_]
    robot_cell: Cell
    candidates: list[Frontier]
    reachable: npt.NDArray[np.bool_]
    observation: Observation
    action_mask: npt.NDArray[np.bool_]

    @property
    def index(self) -> npt.NDArray[np.int64]:
        """(K,) candidate index of each slot, -1 for padding."""
        return self.observation.frontier_index

    @property
    def any_reachable(self) -> bool:
        """True while some candidate can be reached."""
        return bool(self.reachable.any())

    def is_reachable(self, cell: Cell) -> bool:
        """True when ``cell`` is in the robot's traversable component (not its own cell)."""
        return bool(self.component[cell])


def robot_cell(spec: GridSpec, pose: Pose) -> Cell:
    """The pose's (row, col), clipped into the grid (the reference's start may sit on the edge)."""
    r, c = spec.cell_of(pose.x, pose.y)
    return (min(max(r, 0), spec.rows - 1), min(max(c, 0), spec.cols - 1))


def observe(ep: Episode, cfg: EnvConfig) -> Decision:
    """Build the decision for the current map: mask, components, frontiers, observation."""
    states = ep.grid.states()
    spec = ep.grid.spec
    rc = robot_cell(spec, ep.pose)
    trav = traversable_mask(states, spec, cfg.planner, rc)
    passable = states == CellState.FREE
    if cfg.fence_margin_m > 0.0:  # as the flight's mask (``flight_mask``)
        inside = arena_fence(spec, cfg.fence_margin_m)
        trav &= inside
        passable &= inside
        trav[rc] = True  # the robot can always leave its cell
    cut = cfg.planner.allow_corner_cutting
    comp = reachable_component(trav, rc, cut)
    # Only a pocket needs a way out: a component of at most POCKET_MAX_CELLS, or one that
    # holds no more cells than the rest of the mask (so another component may be larger).
    # Test the component already flooded before paying for connect_pocket's whole-grid
    # labelling on every step.
    own = np.count_nonzero(comp)
    if (
        cfg.escape_pockets
        and (own <= POCKET_MAX_CELLS or 2 * own <= np.count_nonzero(trav))
        and connect_pocket(trav, passable, rc, cut)
    ):
        comp = reachable_component(trav, rc, cut)
    comp[rc] = False  # a goal on the robot's own cell is no move at all
    if cfg.mask_unreachable:
        # Goals restricted to the robot's component: every frontier offered is reachable, and
        # a chunk straddling two components still gets its goal on the reachable side.
        found = detect_frontiers(states, spec, cfg.frontier, traversable=comp)
        reach = np.ones(len(found), dtype=np.bool_)
    else:
        found = detect_frontiers(states, spec, cfg.frontier, traversable=trav)
        reach = np.array([bool(comp[f.goal_cell]) for f in found], dtype=np.bool_)
    obs = encode(states, spec, found, ep.pose, cfg.observation)
    mask = np.asarray(obs.mask, dtype=np.bool_).copy()
    return Decision(states, trav, comp, rc, found, reach, obs, mask)


def plan_move(
    dec: Decision, ep: Episode, goal: Frontier, cfg: EnvConfig
) -> tuple[FloatArray, float]:
    """Plan from the robot to ``goal``: the path's points (n, 2) and its length, m.

    Raises:
        NoPathFound: The goal is the robot's own cell or not in its component.
    """
    cell = (int(goal.goal_cell[0]), int(goal.goal_cell[1]))
    if not dec.is_reachable(cell):
        raise NoPathFound(f"frontier goal {cell} cannot be reached from {dec.robot_cell}")
    cells = astar(
        dec.traversable,
        dec.robot_cell,
        cell,
        uniform_cost=cfg.planner.uniform_cost,
        allow_corner_cutting=cfg.planner.allow_corner_cutting,
    )
    return move_points(cells, dec.traversable, ep, cfg)


def plan_standoff_move(
    dec: Decision, ep: Episode, goal: Frontier, cfg: EnvConfig
) -> tuple[FloatArray, float] | None:
    """The flight's move to ``goal`` (``EnvConfig.standoff_max_m``): points and length, m.

    A* over the flight's safe mask (``flightstack.mission.decision.safe_mask``: clear of
    unknown space by the planner's robot radius and of the unseen side of seen obstacles)
    to the goal's stand-off (``plan_path``). None when the profile teleports onto the goal,
    the goal is unreachable, no stand-off can be reached, or the robot already stands on it
    (the flight then flies on to the goal itself, ``fly_past_standoff``): the plain move.
    """
    if cfg.standoff_max_m <= 0.0 or not dec.is_reachable(goal.goal_cell):
        return None
    spec, rc = ep.grid.spec, dec.robot_cell
    fence = arena_fence(spec, cfg.fence_margin_m) if cfg.fence_margin_m > 0.0 else None
    base = flight_mask(dec.states, spec, cfg.planner, rc, fence, cfg.standoff_shadow_m, True)
    clearance = cfg.standoff_clearance_m
    radius = cfg.planner.robot_radius_m if clearance is None else clearance
    safe = safe_mask(dec.states, spec, cfg.planner, rc, dec.traversable, base, radius)
    s = Survey(0.0, ep.pose, dec.states, spec, dec.traversable, safe, rc, [], [], 0, 0.0)
    try:
        cells = plan_path(s, goal.goal_xy, cfg.planner, cfg.standoff_max_m).cells
    except NoPathFound:
        return None
    if cells.shape[0] < 2:
        return None
    return move_points(cells, safe, ep, cfg)


def move_points(
    cells: npt.NDArray[np.int64], mask: npt.NDArray[np.bool_], ep: Episode, cfg: EnvConfig
) -> tuple[FloatArray, float]:
    """The points (n, 2) a move flies and its length as ``EnvConfig.path_measure`` counts, m.

    ``cells``: the A* cell path from the robot's cell; ``mask``: the mask it was planned on.
    ``flown``: the follower's line-of-sight waypoints from the robot's position, as
    ``flightstack.mission.decision`` hands them to the flight (the A* cell path zigzags
    over the grid, about 4 % longer over a whole arena episode than its waypoints).
    """
    if cfg.path_measure == "cells" or cells.shape[0] < 2:
        return path_points(cells, ep.grid.spec, cfg)
    wp = shortcut(cells, mask)
    x, y = ep.grid.spec.cell_to_world(wp[:, 0], wp[:, 1])
    points = np.stack([x, y], axis=1)
    points[0] = (ep.pose.x, ep.pose.y)
    # The planner's polyline sum: on world points it is metres.
    return points, path_length_cells(points)


def path_points(
    cells: npt.NDArray[np.int64], spec: GridSpec, cfg: EnvConfig
) -> tuple[FloatArray, float]:
    """World points (n, 2) of a cell path and its length as the profile counts it, m."""
    x, y = spec.cell_to_world(cells[:, 0], cells[:, 1])
    length_cells = path_length_cells(cells)
    if not cfg.count_first_segment and cells.shape[0] > 1:
        # The reference drops the start cell from the path (reference_spec.md 5.3).
        length_cells -= math.hypot(*(cells[1] - cells[0]))
    return np.stack([x, y], axis=1), length_cells * spec.resolution_m


def true_occupancy(world: World, spec: GridSpec) -> npt.NDArray[np.bool_]:
    """The poles rasterised on ``spec``: cells whose centre lies inside a pole (bool)."""
    out = np.zeros(spec.shape, dtype=np.bool_)
    res, rad = spec.resolution_m, world.pole_radius_m
    reach = math.ceil(rad / res) + 1
    for px, py in world.poles_xy:
        r0, c0 = spec.cell_of(float(px), float(py))
        rs = np.arange(max(r0 - reach, 0), min(r0 + reach + 1, spec.rows))
        cs = np.arange(max(c0 - reach, 0), min(c0 + reach + 1, spec.cols))
        if rs.size == 0 or cs.size == 0:
            continue
        xs, ys = spec.cell_to_world(rs[:, None], cs[None, :])
        inside = (xs - px) ** 2 + (ys - py) ** 2 <= rad * rad
        out[np.ix_(rs, cs)] |= inside
    return out
