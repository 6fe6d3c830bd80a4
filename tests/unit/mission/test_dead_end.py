"""A vehicle cut off in a dead end by the inflation still finds the map's frontiers.

The map is a logged one (``data/dead_end_default_high_crtp0.npz``): SITL, default profile,
high density, seed 0, Nearest over CRTP, 2026-12-25. The vehicle had flown down a corridor
between poles; once their far sides were mapped, their inflation closed the corridor's mouth
and left it in a component of 243 cells. Its survey then found one frontier (in the dead
end, unplannable) and the mission ended "complete" at 42.7 % known.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy import ndimage

from flightstack.app.config import mission_from_table
from flightstack.core.types import GridSpec, Pose
from flightstack.mapping import CellState, OccupancyGrid
from flightstack.mission.blacklist import FrontierBlacklist
from flightstack.mission.config import MissionConfig
from flightstack.mission.context import geofence_for, mission_survey
from flightstack.mission.decision import clipped_cell, flight_mask

DATA = Path(__file__).parent / "data" / "dead_end_default_high_crtp0.npz"


def _logged() -> tuple[MissionConfig, OccupancyGrid, Pose]:
    with np.load(DATA) as d:
        ox, oy, res, rows, cols = (float(v) for v in d["spec"])
        spec = GridSpec(ox, oy, res, int(rows), int(cols))
        states = d["states"].astype(np.int8) - 1
        x, y, z, yaw = (float(v) for v in d["pose"])
        logged = json.loads(str(d["config"]))
    # The flight's own set-up (the Crazyflie airframe's 0.3 m planner radius, not the bare
    # profile's 0.2 m).
    mission = mission_from_table(logged)
    return mission, OccupancyGrid.from_states(spec, states, mission.mapper), Pose(x, y, z, yaw)


def test_the_logged_dead_end_is_cut_off_by_the_inflation() -> None:
    mission, grid, pose = _logged()
    states = grid.states()
    rc = clipped_cell(grid.spec, pose.x, pose.y)
    fence = geofence_for(mission, grid.spec)[1]
    trav = flight_mask(states, grid.spec, mission.planner, rc, fence)  # no way out opened
    labels, _ = ndimage.label(trav)
    sizes = np.bincount(labels.ravel())
    assert 60 < sizes[labels[rc]] < 300  # larger than a pocket
    assert sizes[1:].max() > 10_000  # the bulk of the map is another component
    assert np.count_nonzero(states == CellState.UNKNOWN) > 0.5 * states.size


def test_the_survey_leads_the_vehicle_out_of_the_dead_end() -> None:
    mission, grid, pose = _logged()
    sel = mission.selection
    blacklist = FrontierBlacklist(
        sel.blacklist_radius_m, sel.blacklist_retry_s, sel.blacklist_max_attempts
    )
    fence = geofence_for(mission, grid.spec)[1]
    s = mission_survey(mission, grid, pose, blacklist, 0.0, fence)
    assert len(s.frontiers) >= 10  # was 1, in the dead end itself
    labels, _ = ndimage.label(s.traversable)
    mine = labels[s.robot_cell]
    assert all(labels[f.goal_cell] == mine for f in s.frontiers)
    assert not np.any(s.traversable & (s.states == CellState.OCCUPIED))
