"""Flight paths keep clear of unknown space and go to a frontier's stand-off (decision.py)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import numpy as np
import numpy.typing as npt
import pytest
from scipy import ndimage

from flightstack.core.errors import NoPathFound
from flightstack.core.types import GridSpec, Pose, RangeScan
from flightstack.exploration.frontiers import FrontierConfig
from flightstack.mapping import CellState, OccupancyGrid
from flightstack.mission import MissionState
from flightstack.mission.blacklist import FrontierBlacklist
from flightstack.mission.decision import (
    Survey,
    plan_path,
    segment_is_safe,
    standoff_cell,
    survey,
    unknown_hazard,
)
from flightstack.planning import PlannerConfig, connect_pocket

SPEC = GridSpec(0.0, 0.0, 0.1, 40, 40)
PLANNER = PlannerConfig(robot_radius_m=0.2)


class _Map:
    """The two things ``survey`` reads of an ``OccupancyGrid``: its states and geometry."""

    def __init__(self, states: npt.NDArray[np.int8]) -> None:
        self.spec = SPEC
        self._states = states

    def states(self) -> npt.NDArray[np.int8]:
        return self._states


def _grid_known_left(known_cols: int) -> OccupancyGrid:
    """Free on columns < ``known_cols``, unknown beyond (a straight frontier)."""
    states = np.full(SPEC.shape, CellState.UNKNOWN, dtype=np.int8)
    states[:, :known_cols] = CellState.FREE
    return cast(OccupancyGrid, _Map(states))


def _survey(grid: OccupancyGrid, clearance: float) -> Survey:
    bl = FrontierBlacklist(0.3, 10.0, 3)
    cfg = FrontierConfig(min_cells=3)
    pose = Pose(0.5, 2.0, 1.0)
    return survey(grid, pose, cfg, PLANNER, bl, 0.0, unknown_clearance_m=clearance)


def test_the_safe_mask_keeps_the_clearance_and_the_env_mask_does_not() -> None:
    s = _survey(_grid_known_left(30), clearance=0.5)
    assert s.traversable[:, 29].all()  # the env's mask reaches the frontier cells
    assert not s.safe[:, 25:].any()  # within 0.5 m of column 30: closed for flight
    assert s.safe[5:35, 24].all()


def test_the_flight_goes_to_the_nearest_safe_cell_and_the_frontier_stays_the_goal() -> None:
    s = _survey(_grid_known_left(30), clearance=0.5)
    assert s.frontiers, "the straight frontier is found"
    goal = s.frontiers[0]
    path = plan_path(s, goal.goal_xy, PLANNER, standoff_max_m=1.0)
    end = path.cells[-1]
    assert int(end[1]) == 24  # the first safe column
    assert math.dist(s.spec.center_of(int(end[0]), int(end[1])), goal.goal_xy) < 0.65
    assert s.safe[path.cells[:, 0], path.cells[:, 1]].all()


def test_no_safe_cell_near_the_goal_is_unreachable() -> None:
    s = _survey(_grid_known_left(30), clearance=0.5)
    goal = s.frontiers[0]
    with pytest.raises(NoPathFound, match="safe cell"):
        plan_path(s, goal.goal_xy, PLANNER, standoff_max_m=0.3)


def test_without_clearance_the_goal_itself_is_the_standoff() -> None:
    s = _survey(_grid_known_left(30), clearance=0.0)
    goal = s.frontiers[0]
    assert standoff_cell(s, goal.goal_cell, 1.0) == goal.goal_cell


def test_a_robot_in_a_pocket_gets_a_way_out_over_known_free_cells() -> None:
    trav = np.zeros((20, 20), dtype=bool)
    trav[:, :10] = True  # the main region
    trav[5, 14] = True  # the robot's pocket: one cell, three cells of free space away
    passable = np.ones((20, 20), dtype=bool)
    assert connect_pocket(trav, passable, (5, 14), corner_cutting=False)
    labels, _ = ndimage.label(trav)
    assert labels[5, 14] == labels[0, 0]
    assert not trav[0, 15]  # nothing else opened


def test_the_way_out_leads_to_a_larger_region_not_to_a_nearer_crumb() -> None:
    """Two poles' inflation closing over the vehicle leaves crumbs of free cells around it.

    Joined to the nearest crumb the robot was still stuck, saw no reachable frontier and
    called a 78.6 %-covered map complete (SITL MAVLink seed 4).
    """
    trav = np.zeros((20, 20), dtype=bool)
    trav[:, :10] = True  # the main region, 4 cells away
    trav[5, 14] = True  # the robot
    trav[4, 15] = trav[3, 15] = True  # a two-cell crumb, diagonally next to it
    passable = np.ones((20, 20), dtype=bool)
    assert connect_pocket(trav, passable, (5, 14), corner_cutting=False)
    labels, _ = ndimage.label(trav)
    assert labels[5, 14] == labels[0, 0]


def test_no_way_out_is_opened_across_an_obstacle() -> None:
    trav = np.zeros((20, 20), dtype=bool)
    trav[:, :10] = True
    trav[5, 14] = True
    passable = np.ones((20, 20), dtype=bool)
    passable[:, 12] = False  # a wall between the pocket and the region
    assert not connect_pocket(trav, passable, (5, 14), corner_cutting=False)
    assert not trav[5, 12]
    big = np.ones((20, 20), dtype=bool)
    assert not connect_pocket(big, passable, (5, 14), corner_cutting=False)  # not a pocket


def test_a_robot_cut_off_in_a_dead_end_is_led_out_through_its_mouth() -> None:
    """A dead end larger than a pocket, whose mouth the inflation closed, still has a way out.

    SITL (default, high density, Nearest): the vehicle flew down a corridor between poles;
    once their far sides were mapped the corridor's mouth closed, and the vehicle, in a
    243-cell component, saw no reachable frontier and ended "complete" at 42.7 % known.
    """
    trav = np.zeros((30, 30), dtype=bool)
    trav[:, :12] = True  # the main region (360 cells)
    trav[5:25, 16:21] = True  # the dead end: 100 cells, larger than a pocket
    passable = np.zeros((30, 30), dtype=bool)
    passable |= trav
    passable[20:23, 12:16] = True  # the closed mouth: known free, not traversable
    robot = (8, 18)  # far from the mouth: its straight line to the region crosses unknown
    before = trav.copy()
    assert connect_pocket(trav, passable, robot, corner_cutting=False)
    labels, _ = ndimage.label(trav)
    assert labels[robot] == labels[0, 0]
    opened = trav & ~before
    assert np.all(passable[opened])  # only over known-free cells
    assert set(np.nonzero(opened)[0]) == {21}  # through the mouth, clear of its edges
    assert opened.sum() == 4  # the shortest way: the mouth's width


def test_the_largest_region_and_an_equal_one_get_no_way_out() -> None:
    trav = np.zeros((30, 30), dtype=bool)
    trav[:, :10] = True  # 300 cells
    trav[:, 20:] = True  # 300 cells: as large, so the robot is not cut off from anything
    passable = np.ones((30, 30), dtype=bool)
    before = trav.copy()
    assert not connect_pocket(trav, passable, (5, 25), corner_cutting=False)
    assert not connect_pocket(trav, passable, (5, 5), corner_cutting=False)
    assert np.array_equal(trav, before)
    trav[:, 29] = False  # now the robot's side is smaller: it is led to the larger one
    assert connect_pocket(trav, passable, (5, 25), corner_cutting=False)


def test_single_unknown_cells_between_rays_are_no_hazard() -> None:
    states = np.zeros(SPEC.shape, dtype=np.int8)
    states[10, 10] = CellState.UNKNOWN  # a hole between two rays
    states[20:25, 20:25] = CellState.UNKNOWN  # 25 cells: room for a pole
    hazard = unknown_hazard(states, SPEC, min_area_m2=0.1)  # 10 cells at 0.1 m
    assert not hazard[10, 10]
    assert hazard[20:25, 20:25].all()
    assert hazard.sum() == 25


def test_a_hop_is_safe_only_clear_of_obstacles_unknown_space_and_the_fence() -> None:
    states = np.full(SPEC.shape, CellState.FREE, dtype=np.int8)
    a, b = (1.0, 2.0), (2.0, 2.0)  # 1 m east along row 20
    assert segment_is_safe(states, SPEC, a, b, 0.2, 0.2)
    # a pole cell 0.25 m from the line: outside the 0.2 m radius, inside 0.3 m
    pole = states.copy()
    pole[SPEC.cell_of(1.5, 2.25)] = CellState.OCCUPIED
    assert segment_is_safe(pole, SPEC, a, b, 0.2, 0.2)
    assert not segment_is_safe(pole, SPEC, a, b, 0.3, 0.2)
    # an unknown cell just beyond the end: within the clearance of the goal
    unknown = states.copy()
    unknown[SPEC.cell_of(2.15, 2.05)] = CellState.UNKNOWN
    assert not segment_is_safe(unknown, SPEC, a, b, 0.2, 0.2)
    assert segment_is_safe(unknown, SPEC, a, b, 0.2, 0.1)
    # the geofence, and a hop that leaves the map
    fence = np.ones(SPEC.shape, dtype=bool)
    fence[:, SPEC.cell_of(1.8, 2.0)[1] :] = False
    assert not segment_is_safe(states, SPEC, a, b, 0.2, 0.2, fence)
    assert not segment_is_safe(states, SPEC, a, (4.5, 2.0), 0.2, 0.2)
    # a point hop is its disc
    assert segment_is_safe(states, SPEC, a, a, 0.2, 0.2)


@pytest.mark.parametrize("fly_past", [True, False])
def test_the_flight_goes_on_to_the_goal_once_the_hop_past_its_standoff_is_safe(
    make_harness: Callable[..., Any], fly_past: bool
) -> None:
    # Arrange: a goal next to unknown space, planned to its stand-off
    from tests.unit.mission.conftest import mission_config

    h = make_harness(config=mission_config(fly_past_standoff=fly_past))
    h.run_to(MissionState.FLY)
    assert h.ctx.goal is not None
    assert h.ctx.follower is not None
    goal, end = h.ctx.goal.goal_xy, h.ctx.follower.goal_xy
    assert math.dist(goal, end) > 0.1
    # Act: the beams map a disc around the goal on the way (the frontier stays beyond it)
    n = 360
    disc = RangeScan(np.linspace(-math.pi, math.pi, n, endpoint=False), np.full(n, 0.4),
                     np.zeros(n, dtype=bool), max_range_m=3.0)  # fmt: skip
    h.ctx.grid.integrate(disc, Pose(goal[0], goal[1], 1.0))
    h.run(lambda hh: hh.ex.state is not MissionState.FLY, 60.0)
    # Assert: it scans from the goal itself, or from the stand-off when told not to go on
    assert h.ex.state is MissionState.SPIN_SCAN
    assert h.ctx.follower is not None
    flown_to = h.ctx.follower.goal_xy
    left = math.dist((h.ctx.pose.x, h.ctx.pose.y), goal)
    if fly_past:
        assert flown_to == pytest.approx(goal)
        assert left <= h.ctx.config.follower.arrival_tolerance_m
    else:
        assert flown_to == pytest.approx(end)
