"""A vehicle stopped just inside the safety distance of a pole can still fly its way out.

Session 14's arena runs landed two missions early (83.6 % and 67.7 % known) with the vehicle
between a pole 0.17-0.21 m away and the geofence: every path out was stopped on the spot by
the mapped-obstacle check, because the follower's command cut the path's first corner
towards the pole, or the line along the pole passed it a fraction of a millimetre nearer
than the vehicle already was. These cases rebuild that geometry by hand.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from flightstack.control import PathFollower, Target
from flightstack.core.types import Pose, Twist
from flightstack.estimation.pose_filter import FilteredPose
from flightstack.mapping import CellState, OccupancyGrid
from flightstack.mission.behaviors.fly import PathTracker, Track

# Cell centres lie on odd multiples of 5 cm (0.1 m cells); the pole is a row of four cells
# just south of the vehicle.
POLE = [(-0.15, -0.05), (-0.05, -0.05), (0.05, -0.05), (0.15, -0.05)]


def _at(h: Any, x: float, y: float, obstacles: list[tuple[float, float]]) -> None:
    spec = h.ctx.spec
    states = np.full((spec.rows, spec.cols), CellState.FREE, dtype=np.int8)
    for ox, oy in obstacles:
        states[spec.cell_of(ox, oy)] = CellState.OCCUPIED
    h.ctx.grid = OccupancyGrid.from_states(spec, states, h.ctx.config.mapper)
    h.ctx.estimate = FilteredPose(Pose(x, y, 1.0, 0.0), Twist(0.0, 0.0, 0.0), 0.01)


def _capture(h: Any) -> list[Target]:
    """Keep the tracker's targets instead of sending them (the fake vehicle is not armed)."""
    targets: list[Target] = []
    h.ctx.track = targets.append
    h.ctx.hover = lambda: None
    return targets


def _gap(h: Any) -> float:
    """How far inside the safety distance the vehicle stands from the pole's middle cell."""
    return float(h.ctx.config.failsafe.safety_distance_m) - 0.001


def test_moving_along_a_pole_just_inside_the_safety_distance_is_not_stopped(
    make_harness: Callable[..., Any],
) -> None:
    h = make_harness()
    y = -0.05 + _gap(h)
    _at(h, -0.05, y, POLE)
    tracker = PathTracker()
    # Along the row: the cells ahead pass at the distance the vehicle already keeps.
    assert not tracker._map_too_close(h.ctx, (0.5, 0.0))
    assert not tracker._map_too_close(h.ctx, (-0.5, 0.0))
    assert not tracker._map_too_close(h.ctx, (0.0, 0.5))  # straight away from it
    # Slanting in by 10 degrees passes the next cells nearer: stopped.
    assert tracker._map_too_close(h.ctx, (0.5 * np.cos(0.17), -0.5 * np.sin(0.17)))
    assert tracker._map_too_close(h.ctx, (0.0, -0.5))  # straight at it


def test_a_path_round_a_corner_is_followed_without_cutting_it_towards_the_pole(
    make_harness: Callable[..., Any],
) -> None:
    h = make_harness()
    y = -0.05 + _gap(h)
    _at(h, 0.15, y, POLE)
    # East along the row, then south-east past its end: pure pursuit aims the carrot past
    # the corner, which heads the vehicle towards the pole.
    h.ctx.follower = PathFollower(
        np.array([[0.15, y], [0.55, y], [0.75, -0.6]]), h.ctx.config.follower
    )
    cut = PathFollower(h.ctx.follower.waypoints, h.ctx.config.follower).update(0.15, y)
    tracker = PathTracker()
    assert tracker._map_too_close(h.ctx, cut.velocity_xy)  # the corner-cutting command
    targets = _capture(h)
    tracker.start(h.ctx)
    assert tracker.step(h.ctx) is Track.RUNNING
    vx, vy = targets[-1].vx, targets[-1].vy
    # Along the first segment, not at the corner.
    assert vx > 0.0
    assert abs(vy) < 0.02 * vx


@pytest.mark.parametrize("end", [(0.15, -0.6), (-0.6, -0.4)])
def test_a_path_through_the_pole_still_stops_the_vehicle(
    make_harness: Callable[..., Any], end: tuple[float, float]
) -> None:
    h = make_harness()
    y = -0.05 + _gap(h)
    _at(h, 0.05, y, POLE)
    h.ctx.follower = PathFollower(np.array([[0.05, y], end]), h.ctx.config.follower)
    targets = _capture(h)
    tracker = PathTracker()
    tracker.start(h.ctx)
    assert tracker.step(h.ctx) is Track.PROXIMITY
    assert "mapped obstacle" in tracker.detail
    assert not targets  # it holds
