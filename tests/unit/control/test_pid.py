"""PID: convergence, anti-windup, output limits; position controller limits and yaw wrap."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.control import Pid, PidGains, PositionController, PositionControllerConfig, Target
from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose, SetpointKind


def _simulate(
    gains: PidGains, target: float, steps: int, dt: float, disturbance: float = 0.0
) -> float:
    """A first-order plant x' = u + d driven by the loop; returns the final state."""
    pid = Pid(gains)
    x = 0.0
    for _ in range(steps):
        u = pid.update(target - x, dt)
        x += (u + disturbance) * dt
    return x


def test_p_loop_converges_on_an_integrator_plant() -> None:
    assert _simulate(PidGains(kp=1.0), 2.0, 2000, 0.01) == pytest.approx(2.0, abs=1e-3)


def test_integral_removes_a_constant_disturbance() -> None:
    gains = PidGains(kp=1.0, ki=0.5, integral_limit=1.0)
    assert _simulate(gains, 1.0, 5000, 0.01, disturbance=-0.3) == pytest.approx(1.0, abs=1e-2)
    # without the integral the same disturbance leaves an offset of d/kp
    assert _simulate(PidGains(kp=1.0), 1.0, 5000, 0.01, disturbance=-0.3) == pytest.approx(
        0.7, abs=1e-2
    )


def test_integrator_is_clamped_and_does_not_wind_up_when_saturated() -> None:
    # Arrange: a large error for a long time with a saturated output
    pid = Pid(PidGains(kp=1.0, ki=1.0, integral_limit=0.5, output_limit=1.0))
    for _ in range(1000):
        pid.update(10.0, 0.01)
    # Assert: output saturated, integrator did not integrate (conditional integration)
    assert abs(pid.integral_term) <= 0.5 + 1e-12
    # Act: error flips; output follows at once (no wound-up integral to unwind)
    assert pid.update(-0.5, 0.01) < 0.0


def test_integral_contribution_never_exceeds_its_limit() -> None:
    pid = Pid(PidGains(kp=0.1, ki=10.0, integral_limit=0.3))
    for _ in range(1000):
        pid.update(0.5, 0.01)
    assert pid.integral_term == pytest.approx(0.3)


@settings(max_examples=50, deadline=None)
@given(err=st.floats(-1e3, 1e3), dt=st.floats(1e-4, 1.0), limit=st.floats(0.1, 10.0))
def test_output_is_always_within_the_limit(err: float, dt: float, limit: float) -> None:
    pid = Pid(PidGains(kp=3.0, ki=1.0, kd=0.5, output_limit=limit))
    for _ in range(3):
        out = pid.update(err, dt)
        assert abs(out) <= limit + 1e-12


def test_first_step_has_no_derivative_kick_and_bad_dt_is_p_only() -> None:
    pid = Pid(PidGains(kp=1.0, kd=10.0))
    assert pid.update(1.0, 0.01) == pytest.approx(1.0)
    assert pid.update(1.0, 0.0) == pytest.approx(1.0)


def test_gain_validation() -> None:
    with pytest.raises(ConfigError):
        PidGains(kp=-1.0)
    with pytest.raises(ConfigError):
        PidGains(output_limit=0.0)
    with pytest.raises(ConfigError):
        PidGains(derivative_alpha=1.0)
    with pytest.raises(ConfigError):
        PositionControllerConfig(max_speed_xy_m_s=0.0)


def test_position_controller_limits_speed_as_a_vector_and_wraps_yaw() -> None:
    ctl = PositionController(PositionControllerConfig(max_speed_xy_m_s=0.5, output="velocity"))
    pose = Pose(0.0, 0.0, 1.0, yaw=3.0)
    # target yaw -3.0 is 0.28 rad away through +-pi, not 6 rad
    sp = ctl.update(pose, Target(10.0, 10.0, 1.0, -3.0), 0.05, now_s=1.0)
    assert sp.kind is SetpointKind.VELOCITY
    assert math.hypot(sp.vx, sp.vy) == pytest.approx(0.5)
    assert sp.vx == pytest.approx(sp.vy)
    assert 0.0 < sp.yaw_rate < 0.4
    assert (sp.x, sp.y, sp.z, sp.timestamp_s) == (0.0, 0.0, 1.0, 1.0)


def test_position_output_is_the_target_itself_and_stall_safe() -> None:
    ctl = PositionController()  # default: position setpoints
    sp = ctl.update(Pose(0.0, 0.0, 1.0), Target(2.0, 1.0, 1.0, 3.5, vx=0.8, vy=0.0), 0.05)
    assert sp.kind is SetpointKind.POSITION
    assert (sp.x, sp.y, sp.z) == (2.0, 1.0, 1.0)
    assert sp.yaw == pytest.approx(3.5 - 2 * math.pi)
    assert (sp.vx, sp.vy) == (0.0, 0.0)  # no feed-forward: a stalled stream stops at the target
    half = PositionController(PositionControllerConfig(velocity_ff_gain=0.5))
    assert half.update(Pose(0, 0, 1), Target(1, 0, 1, 0, vx=0.8), 0.05).vx == pytest.approx(0.4)
    with pytest.raises(ConfigError):
        PositionControllerConfig(output="thrust")


def test_position_controller_converges_on_a_kinematic_vehicle() -> None:
    ctl = PositionController(PositionControllerConfig(output="velocity"))
    x = y = yaw = 0.0
    z = 0.5
    dt = 0.05
    for _ in range(400):
        sp = ctl.update(Pose(x, y, z, yaw), Target(2.0, -1.0, 1.0, 1.0), dt)
        x, y, z, yaw = x + sp.vx * dt, y + sp.vy * dt, z + sp.vz * dt, yaw + sp.yaw_rate * dt
    assert (x, y, z, yaw) == pytest.approx((2.0, -1.0, 1.0, 1.0), abs=0.02)
