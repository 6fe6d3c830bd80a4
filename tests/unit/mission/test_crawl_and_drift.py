"""Two tracker rules from ``default`` high density with the 1.5 kg airframe (session 15).

- **The crawl.** CRTP seed 1 landed at 23 % known: the vehicle stood 0.475 m from a row of
  poles (safety distance 0.42 m) and the only way out passed them at 0.40 m, so every
  command was stopped. A crawl along the path at ``crawl_speed_m_s`` is allowed while
  nothing comes within ``crawl_floor_m``.
- **The measured motion.** MAVLink seed 8 hit a pole at 0.6 m/s: the new path's setpoint
  lay away from the pole, the vehicle's momentum carried it into it. The measured velocity
  is judged by the same rules as the command.

The geometry is built by hand: a row of pole cells along y = -0.05 m.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from flightstack.control import PathFollower, Target
from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose, Twist
from flightstack.estimation.pose_filter import FilteredPose
from flightstack.mapping import CellState, OccupancyGrid
from flightstack.mission.behaviors.fly import PathTracker, Track
from flightstack.mission.config import FailsafeConfig, MissionConfig

ROW = [(x, -0.05) for x in np.arange(-1.45, 1.5, 0.1)]
SAFETY_M = 0.42
FLOOR_M = 0.38


def _config(floor_m: float) -> MissionConfig:
    base = MissionConfig.for_profile("default")
    fs = dataclasses.replace(
        base.failsafe,
        safety_distance_m=SAFETY_M,
        crawl_floor_m=floor_m,
        stop_reaction_s=0.5,
        brake_decel_m_s2=1.5,
    )
    return dataclasses.replace(base, failsafe=fs)


def _place(h: Any, x: float, y: float, v: tuple[float, float] = (0.0, 0.0)) -> list[Target]:
    """Map the row, put the vehicle at (x, y) moving at ``v``; return the targets it gets."""
    spec = h.ctx.spec
    states = np.full((spec.rows, spec.cols), CellState.FREE, dtype=np.int8)
    for ox, oy in ROW:
        states[spec.cell_of(float(ox), oy)] = CellState.OCCUPIED
    h.ctx.grid = OccupancyGrid.from_states(spec, states, h.ctx.config.mapper)
    h.ctx.estimate = FilteredPose(Pose(x, y, 1.0, 0.0), Twist(v[0], v[1], 0.0), 0.01)
    targets: list[Target] = []
    h.ctx.track = targets.append
    h.ctx.hover = lambda: None
    return targets


def _fly(h: Any, path: list[tuple[float, float]]) -> tuple[Track, PathTracker]:
    h.ctx.follower = PathFollower(np.asarray(path), h.ctx.config.follower)
    tracker = PathTracker()
    tracker.start(h.ctx)
    return tracker.step(h.ctx), tracker


# A way out that slants in from 0.475 m to 0.40 m from the row within 0.1 m, then runs
# along it; the vehicle hovers at its start (after the stop).
START = (0.05, -0.05 + 0.475)
MOVING = (0.0, 0.0)
OUT = [START, (0.15, -0.05 + 0.40), (1.05, -0.05 + 0.40)]


def test_a_way_out_inside_the_safety_distance_is_crawled(
    make_harness: Callable[..., Any],
) -> None:
    h = make_harness(config=_config(FLOOR_M))
    targets = _place(h, *START, v=MOVING)
    track, tracker = _fly(h, OUT)
    assert track is Track.RUNNING
    assert "crawling" in tracker.detail
    t = targets[-1]
    crawl = h.ctx.config.failsafe.crawl_speed_m_s
    assert math.hypot(t.vx, t.vy) <= crawl + 1e-9
    assert t.vx > 0.0  # along the way out
    # The setpoint is near, so a position loop flies it slowly too.
    assert math.hypot(t.x - START[0], t.y - START[1]) <= crawl * 1.0 + 1e-9


def test_without_a_crawl_floor_the_same_way_out_is_stopped(
    make_harness: Callable[..., Any],
) -> None:
    h = make_harness(config=_config(0.0))
    targets = _place(h, *START, v=MOVING)
    track, tracker = _fly(h, OUT)
    assert track is Track.PROXIMITY
    assert "mapped obstacle" in tracker.detail
    assert not targets


def test_a_crawl_never_goes_below_its_floor(make_harness: Callable[..., Any]) -> None:
    h = make_harness(config=_config(FLOOR_M))
    _place(h, *START, v=MOVING)
    # Slanting in to 0.30 m: below the floor, stopped even at crawl speed.
    track, _ = _fly(h, [START, (0.15, -0.05 + 0.30), (1.05, -0.05 + 0.30)])
    assert track is Track.PROXIMITY


def test_momentum_towards_a_pole_stops_a_command_that_points_away(
    make_harness: Callable[..., Any],
) -> None:
    h = make_harness(config=_config(FLOOR_M))
    # 0.5 m from the row, sliding at it at 0.3 m/s; the path runs east, along it.
    start = (0.05, -0.05 + 0.5)
    targets = _place(h, *start, v=(0.0, -0.3))
    track, tracker = _fly(h, [start, (1.5, start[1])])
    assert track is Track.PROXIMITY
    assert "measured motion" in tracker.detail
    assert not targets


@pytest.mark.parametrize(
    ("y", "v"),
    [
        (0.45, (0.3, 0.0)),  # moving the way it is told: the command's check covers it
        (0.45, (0.0, 0.1)),  # too slow to count
        (0.45, (0.0, 0.3)),  # sliding away from the row
        (1.5, (0.0, -0.3)),  # sliding towards the row, far beyond its stopping distance
    ],
)
def test_measured_motion_that_keeps_clear_does_not_stop(
    make_harness: Callable[..., Any], y: float, v: tuple[float, float]
) -> None:
    h = make_harness(config=_config(FLOOR_M))
    start = (0.05, y)
    targets = _place(h, *start, v=v)
    track, _ = _fly(h, [start, (1.5, y)])
    assert track is Track.RUNNING
    assert targets


def test_a_crawl_floor_at_or_above_the_safety_distance_is_refused() -> None:
    with pytest.raises(ConfigError, match="crawl_floor_m"):
        FailsafeConfig(safety_distance_m=0.3, crawl_floor_m=0.3)
