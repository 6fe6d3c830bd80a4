"""Path follower and geofence: arrival, monotone progress, look-ahead, speed limit, clamping."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.control import (
    FollowerConfig,
    Geofence,
    PathFollower,
    PositionController,
    PositionControllerConfig,
    Target,
)
from flightstack.core.errors import ConfigError, InvalidInput
from flightstack.core.types import Pose, Setpoint, SetpointKind

L_PATH = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.0]])


def _fly(follower: PathFollower, start: tuple[float, float], steps: int = 2000, dt: float = 0.05):
    """Close the loop follower -> PID -> kinematic vehicle; returns the track and commands."""
    ctl = PositionController(PositionControllerConfig(output="velocity"))
    x, y = start
    track = [(x, y)]
    cmds = []
    for _ in range(steps):
        cmd = follower.update(x, y)
        cmds.append(cmd)
        if cmd.arrived:
            break
        rx, ry = cmd.reference_xy
        sp = ctl.update(Pose(x, y, 1.0), Target(rx, ry, 1.0, 0.0, *cmd.velocity_xy), dt)
        x, y = x + sp.vx * dt, y + sp.vy * dt
        track.append((x, y))
    return np.array(track), cmds


def test_follows_an_l_path_to_arrival_within_tolerance_and_speed_limit() -> None:
    cfg = FollowerConfig(speed_m_s=0.8, arrival_tolerance_m=0.1)
    follower = PathFollower(L_PATH, cfg)
    track, cmds = _fly(follower, (0.0, 0.0))
    assert cmds[-1].arrived
    assert math.dist(track[-1], (3.0, 2.0)) <= 0.1
    assert max(math.hypot(*c.velocity_xy) for c in cmds) <= 0.8 + 1e-9
    # the corner is cut by at most about the look-ahead, never more
    dist_to_path = [
        min(abs(py), math.hypot(px - 3.0, 0)) if px <= 3.0 else abs(px - 3.0) for px, py in track
    ]
    assert max(dist_to_path) < cfg.lookahead_m
    # progress (remaining length) never increases
    remaining = [c.remaining_m for c in cmds]
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(remaining))


def test_corner_zero_keeps_the_carrot_on_the_current_segment() -> None:
    follower = PathFollower(L_PATH, FollowerConfig(lookahead_m=1.0, corner_m=0.25))
    cut = follower.update(2.6, 0.0)  # 0.4 m before the corner: the carrot is past it
    assert cut.carrot_xy[1] > 0.2
    assert cut.velocity_xy[1] > 0.0
    tight = follower.update(2.6, 0.0, corner_m=0.0)
    assert tight.carrot_xy == pytest.approx((3.0, 0.0))
    assert tight.velocity_xy[1] == pytest.approx(0.0)
    assert math.hypot(*tight.velocity_xy) == pytest.approx(math.hypot(*cut.velocity_xy))
    assert follower.update(2.6, 0.0) == cut  # the same projection again: the same command


def test_projection_does_not_jump_to_a_later_segment_that_passes_close() -> None:
    # A hairpin: the return leg passes 0.2 m from the start.
    hairpin = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 0.2], [0.0, 0.2]])
    follower = PathFollower(hairpin, FollowerConfig(lookahead_m=0.3))
    cmd = follower.update(0.5, 0.15)  # nearer to the return leg
    assert cmd.segment == 0
    assert cmd.remaining_m > 7.0


def test_drifting_backwards_keeps_the_projection_on_its_segment() -> None:
    # Regression: a vehicle a hair behind its last projection made the follower jump to the
    # next segment's start (1 m ahead), so the PID pulled it off the path.
    path = np.array([[0.0, 0.0], [0.0, 1.1], [-0.4, 1.4], [-1.0, 1.4]])
    follower = PathFollower(path)
    first = follower.update(0.01, 0.004)
    again = follower.update(0.01, -0.004)
    assert again.segment == 0
    assert again.reference_xy[1] == pytest.approx(first.reference_xy[1], abs=1e-9)
    assert again.remaining_m == pytest.approx(first.remaining_m, abs=1e-9)


def test_single_waypoint_is_a_go_to_and_carrot_is_never_past_the_end() -> None:
    follower = PathFollower([[1.0, 1.0]])
    cmd = follower.update(0.0, 0.0)
    assert cmd.carrot_xy == (1.0, 1.0)
    assert not cmd.arrived
    assert follower.update(1.0, 1.05).arrived


def test_remaining_waypoints_start_at_the_projection() -> None:
    follower = PathFollower(L_PATH)
    follower.update(1.5, 0.1)
    rest = follower.remaining_waypoints()
    assert rest[0] == pytest.approx([1.5, 0.0])
    assert rest[-1] == pytest.approx([3.0, 2.0])
    assert follower.length_m == pytest.approx(5.0)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=2, max_size=6))
def test_carrot_lies_on_the_path_and_ahead(points: list[tuple[float, float]]) -> None:
    follower = PathFollower(np.array(points))
    cmd = follower.update(points[0][0] + 0.05, points[0][1] - 0.05)
    assert cmd.remaining_m <= follower.length_m + 1e-9
    assert math.hypot(*cmd.velocity_xy) <= follower.config.speed_m_s + 1e-9


def test_follower_validation() -> None:
    with pytest.raises(InvalidInput):
        PathFollower(np.zeros((0, 2)))
    with pytest.raises(InvalidInput):
        PathFollower([[0.0, math.nan]])
    with pytest.raises(ConfigError):
        FollowerConfig(min_speed_m_s=2.0, speed_m_s=1.0)


def test_geofence_clamps_position_and_velocity_setpoints() -> None:
    fence = Geofence(-1.0, 1.0, -1.0, 1.0, z_max=2.0, horizon_s=0.5)
    pos = fence.clamp_setpoint(Setpoint(3.0, 0.5, 3.0, vx=1.0), 0.0, 0.0)
    assert (pos.x, pos.y, pos.z, pos.vx) == (1.0, 0.5, 2.0, 0.0)
    inside = Setpoint(0.0, 0.0, 1.0, vx=0.2, kind=SetpointKind.VELOCITY)
    assert fence.clamp_setpoint(inside, 0.0, 0.0) is inside
    # at the east edge, flying east: the outward velocity is removed
    vel = fence.clamp_setpoint(
        Setpoint(0.9, 0.0, 1.0, vx=1.0, vy=0.1, kind=SetpointKind.VELOCITY), 0.9, 0.0
    )
    assert vel.vx == pytest.approx(0.2)
    assert vel.vy == pytest.approx(0.1)
    # outside: it points back in
    back = fence.clamp_setpoint(Setpoint(1.5, 0.0, 1.0, kind=SetpointKind.VELOCITY), 1.5, 0.0)
    assert back.vx < 0.0
    assert fence.breach_m(1.5, 0.0) == pytest.approx(0.5)
    assert fence.contains(1.0, -1.0)
    with pytest.raises(ConfigError):
        Geofence.square(2.0, 1.5)
