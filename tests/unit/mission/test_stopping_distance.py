"""Flying fast, a mapped obstacle on the line of motion inside the stopping distance stops it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from flightstack.core.types import Pose, RangeScan, Twist
from flightstack.estimation.pose_filter import FilteredPose
from flightstack.mission.behaviors.fly import PathTracker


def _harness_with_obstacle(make_harness: Callable[..., Any], ox: float, oy: float) -> Any:
    h = make_harness()
    # One beam from (0, 0) eastwards hitting at (ox, oy): the cell there is mapped occupied.
    angle = float(np.arctan2(oy, ox))
    scan = RangeScan.from_readings(np.array([angle]), np.array([float(np.hypot(ox, oy))]), 1.5)
    h.ctx.grid.integrate(scan, Pose(0.0, 0.0, 1.0))
    return h


def _moving(h: Any, speed: float) -> None:
    h.ctx.estimate = FilteredPose(Pose(0.0, 0.0, 1.0), Twist(speed, 0.0, 0.0), 0.01)


def test_an_obstacle_ahead_beyond_the_safety_distance_stops_a_fast_vehicle(
    make_harness: Callable[..., Any],
) -> None:
    h = _harness_with_obstacle(make_harness, 0.45, 0.0)
    safety = h.ctx.config.failsafe.safety_distance_m
    assert safety < 0.45  # outside the plain safety distance
    tracker = PathTracker()
    _moving(h, 1.0)
    assert tracker._map_too_close(h.ctx, (1.0, 0.0))
    _moving(h, 0.05)  # slowly: the plain safety distance applies, and it is clear
    assert not tracker._map_too_close(h.ctx, (0.1, 0.0))


def test_an_obstacle_beside_the_line_of_motion_does_not_stop_it(
    make_harness: Callable[..., Any],
) -> None:
    h = _harness_with_obstacle(make_harness, 0.3, 0.4)  # 0.5 m away, 0.4 m to the side
    tracker = PathTracker()
    _moving(h, 1.0)
    assert not tracker._map_too_close(h.ctx, (1.0, 0.0))
