"""Flight paths keep clear of unknown space and go to a frontier's stand-off (decision.py)."""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import numpy.typing as npt
import pytest
from scipy import ndimage

from flightstack.core.errors import NoPathFound
from flightstack.core.types import GridSpec, Pose
from flightstack.exploration.frontiers import FrontierConfig
from flightstack.mapping import CellState, OccupancyGrid
from flightstack.mission.blacklist import FrontierBlacklist
from flightstack.mission.decision import (
    Survey,
    plan_path,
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


def test_single_unknown_cells_between_rays_are_no_hazard() -> None:
    states = np.zeros(SPEC.shape, dtype=np.int8)
    states[10, 10] = CellState.UNKNOWN  # a hole between two rays
    states[20:25, 20:25] = CellState.UNKNOWN  # 25 cells: room for a pole
    hazard = unknown_hazard(states, SPEC, min_area_m2=0.1)  # 10 cells at 0.1 m
    assert not hazard[10, 10]
    assert hazard[20:25, 20:25].all()
    assert hazard.sum() == 25
