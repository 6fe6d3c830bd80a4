"""Tests of the 6-DoF quadrotor model and its compiled inner loop (sim_hil.dynamics)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose
from sim_hil import _kernel
from sim_hil.dynamics import (
    GRAVITY_M_S2,
    MOTORS_OFF,
    AttitudeCommand,
    Multirotor,
    VehicleParams,
)

VEHICLES = [VehicleParams.crazyflie(), VehicleParams.generic_quad()]


def _hover_cmd(vp: VehicleParams, **kw: float) -> AttitudeCommand:
    fields = {"thrust_n": vp.weight_n, "motors_on": True} | kw
    return AttitudeCommand(**fields)  # type: ignore[arg-type]


def _run(body: Multirotor, cmd: AttitudeCommand, duration_s: float, chunk_s: float = 0.002) -> None:
    t = body.time_s
    for i in range(1, round(duration_s / chunk_s) + 1):
        body.advance(cmd, t + i * chunk_s)


@pytest.mark.parametrize("vp", VEHICLES, ids=lambda v: v.name)
def test_hover_thrust_equals_weight_and_holds_height(vp: VehicleParams) -> None:
    body = Multirotor(vp, start=Pose(0.0, 0.0, 1.0), start_in_air=True)
    _run(body, _hover_cmd(vp), 2.0)
    s = body.state()
    assert s.thrust_n == pytest.approx(vp.mass_kg * GRAVITY_M_S2, rel=0.01)
    assert abs(s.z - 1.0) < 1e-3
    assert math.hypot(s.vx, s.vy) < 1e-6
    assert not s.on_ground
    assert not s.crashed


def test_published_crazyflie_figures() -> None:
    cf = VehicleParams.crazyflie()
    assert cf.mass_kg == pytest.approx(0.032, abs=0.003)
    assert cf.arm_length_m == pytest.approx(0.046)
    assert cf.max_total_thrust_n / GRAVITY_M_S2 == pytest.approx(0.060, rel=0.02)  # 60 g
    assert cf.radius_m == pytest.approx(0.05)
    generic = VehicleParams.generic_quad()
    assert generic.mass_kg == pytest.approx(1.5)


def test_free_fall_without_drag_matches_kinematics() -> None:
    vp = dataclasses.replace(VehicleParams.crazyflie(), drag_xy_n_s_m=0.0, drag_z_n_s_m=0.0)
    body = Multirotor(vp, start=Pose(0.0, 0.0, 2.0), start_in_air=True)
    body.reset(Pose(0.0, 0.0, 2.0), in_air=True)
    body._s[13:17] = 0.0  # motors already stopped
    _run(body, MOTORS_OFF, 0.5)
    s = body.state()
    # Semi-implicit Euler at 1 kHz: within a few mm of z0 - g t^2 / 2.
    assert s.z == pytest.approx(2.0 - 0.5 * GRAVITY_M_S2 * 0.25, abs=5e-3)
    assert s.vz == pytest.approx(-GRAVITY_M_S2 * 0.5, abs=1e-6)


def test_hard_ground_impact_is_a_crash_soft_one_is_not() -> None:
    vp = VehicleParams.crazyflie()
    hard = Multirotor(vp, start=Pose(0.0, 0.0, 2.0), start_in_air=True)
    events = [hard.advance(MOTORS_OFF, i * 0.002) for i in range(1, 1001)]
    crash = [e for e in events if e is not None]
    assert len(crash) == 1
    assert crash[0].kind == "ground"
    assert crash[0].speed_m_s > vp.crash_speed_m_s
    assert hard.crashed
    assert hard.on_ground
    soft = Multirotor(vp, start=Pose(0.0, 0.0, 0.3), start_in_air=True)
    slow_descent = _hover_cmd(vp, thrust_n=0.9 * vp.weight_n)  # about -1 m/s^2
    events = [soft.advance(slow_descent, i * 0.002) for i in range(1, 1001)]
    assert all(e is None for e in events)
    assert soft.on_ground
    assert not soft.crashed


def test_flying_into_a_pole_is_a_crash_and_stops_the_motors() -> None:
    vp = VehicleParams.crazyflie()
    poles = np.array([[1.0, 0.0], [5.0, 5.0]])
    body = Multirotor(vp, poles, 0.25, start=Pose(0.0, 0.0, 1.0), start_in_air=True)
    forward = _hover_cmd(vp, pitch_rad=0.15, thrust_n=vp.weight_n / math.cos(0.15))
    hits = []
    for i in range(1, 2001):
        e = body.advance(forward, i * 0.002)
        if e is not None:
            hits.append(e)
    assert len(hits) == 1
    hit = hits[0]
    assert hit.kind == "pole"
    assert hit.pole_index == 0
    assert hit.x == pytest.approx(1.0 - 0.25 - vp.radius_m, abs=0.02)
    s = body.state()
    assert s.crashed
    assert s.thrust_n < 1e-6
    assert s.x < 1.0 - 0.25  # it stopped at the pole, it did not fly through


def test_motor_lag_is_first_order_with_the_time_constant() -> None:
    vp = VehicleParams.generic_quad()
    body = Multirotor(vp, start=Pose(0.0, 0.0, 5.0), start_in_air=True)
    body._s[13:17] = 0.0
    target = vp.weight_n
    body.advance(_hover_cmd(vp, thrust_n=target), vp.motor_time_constant_s)
    assert body.state().thrust_n == pytest.approx(target * (1.0 - math.exp(-1.0)), rel=0.03)


@pytest.mark.parametrize("vp", VEHICLES, ids=lambda v: v.name)
def test_thrust_is_limited_by_the_motors_and_the_battery(vp: VehicleParams) -> None:
    body = Multirotor(vp, start=Pose(0.0, 0.0, 1.0), start_in_air=True)
    body.advance(_hover_cmd(vp, thrust_n=10.0 * vp.weight_n), 0.5, thrust_scale=0.8)
    assert body.state().thrust_n <= 0.8 * vp.max_total_thrust_n * (1.0 + 1e-9)
    assert body.state().thrust_n >= 0.79 * vp.max_total_thrust_n


@pytest.mark.parametrize("vp", VEHICLES, ids=lambda v: v.name)
def test_attitude_loops_track_roll_pitch_and_yaw(vp: VehicleParams) -> None:
    body = Multirotor(vp, start=Pose(0.0, 0.0, 5.0), start_in_air=True)
    cmd = _hover_cmd(vp, roll_rad=0.2, pitch_rad=-0.1, yaw_rad=1.0)
    _run(body, cmd, 2.0)
    s = body.state()
    assert s.roll == pytest.approx(0.2, abs=0.01)
    assert s.pitch == pytest.approx(-0.1, abs=0.01)
    assert s.yaw == pytest.approx(1.0, abs=0.03)


def test_positive_pitch_accelerates_forward_and_negative_roll_left() -> None:
    vp = VehicleParams.crazyflie()
    body = Multirotor(vp, start=Pose(0.0, 0.0, 5.0, yaw=math.pi / 2), start_in_air=True)
    _run(body, _hover_cmd(vp, pitch_rad=0.1, roll_rad=-0.1, yaw_rad=math.pi / 2), 0.8)
    s = body.state()
    # Facing north (+y): forward is +y, left is -x.
    assert s.vy > 0.2
    assert s.vx < -0.2


def test_wind_drags_a_level_vehicle_downwind() -> None:
    vp = VehicleParams.generic_quad()
    body = Multirotor(vp, start=Pose(0.0, 0.0, 5.0), start_in_air=True)
    for i in range(1, 2501):
        body.advance(_hover_cmd(vp), i * 0.002, wind_m_s=(2.0, 0.0, 0.0))
    s = body.state()
    expected = 2.0 * (1.0 - math.exp(-vp.drag_xy_n_s_m / vp.mass_kg * 5.0))
    assert s.vx == pytest.approx(expected, rel=0.05)
    assert abs(s.vy) < 1e-6


def test_resting_on_the_ground_with_idle_thrust() -> None:
    vp = VehicleParams.crazyflie()
    body = Multirotor(vp, start=Pose(1.0, 2.0, 0.0, yaw=0.5))
    _run(body, _hover_cmd(vp, thrust_n=0.3 * vp.weight_n, yaw_rad=0.5), 1.0)
    s = body.state()
    assert s.on_ground
    assert s.z == 0.0
    assert not s.crashed
    assert (s.x, s.y) == pytest.approx((1.0, 2.0), abs=1e-9)
    assert s.yaw == pytest.approx(0.5, abs=1e-6)


def test_compiled_kernel_matches_the_python_source() -> None:
    kernel = getattr(_kernel.advance_kernel, "py_func", None)
    if kernel is None:
        pytest.skip("numba not available: the kernel already runs as Python")
    vp = VehicleParams.crazyflie()
    a = Multirotor(vp, np.array([[3.0, 0.0]]), start=Pose(0.0, 0.0, 1.0), start_in_air=True)
    b = Multirotor(vp, np.array([[3.0, 0.0]]), start=Pose(0.0, 0.0, 1.0), start_in_air=True)
    cmd = _hover_cmd(vp, roll_rad=0.1, pitch_rad=0.05, yaw_rad=0.3)
    a.advance(cmd, 0.2)
    c = np.array([0.1, 0.05, 0.3, 0.0, vp.weight_n, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    kernel(b._s, b._ctl, b._p, c, b._poles, 200, b._out)
    np.testing.assert_allclose(a._s, b._s, rtol=1e-9, atol=1e-12)


def test_vehicle_params_are_validated() -> None:
    with pytest.raises(ConfigError, match="mass_kg"):
        dataclasses.replace(VehicleParams.crazyflie(), mass_kg=-1.0)
    with pytest.raises(ConfigError, match="maximum thrust"):
        dataclasses.replace(VehicleParams.crazyflie(), max_thrust_per_motor_n=0.05)
    with pytest.raises(ConfigError, match="unknown vehicle"):
        VehicleParams.for_name("hexacopter")
    with pytest.raises(ConfigError, match="physics_rate_hz"):
        Multirotor(VehicleParams.crazyflie(), physics_rate_hz=200.0)


@settings(max_examples=200, deadline=None)
@given(
    thrust=st.floats(0.0, 1.0),
    tx=st.floats(-0.02, 0.02),
    ty=st.floats(-0.02, 0.02),
    tz=st.floats(-0.005, 0.005),
)
def test_mixer_keeps_every_motor_within_its_limits(
    thrust: float, tx: float, ty: float, tz: float
) -> None:
    vp = VehicleParams.crazyflie()
    lever, f_max = vp.arm_length_m / math.sqrt(2.0), vp.max_thrust_per_motor_n
    motors = _kernel._mix(thrust, tx, ty, tz, lever, vp.yaw_torque_per_thrust_m, f_max)
    assert all(-1e-12 <= f <= f_max + 1e-12 for f in motors)
    f0, f1, f2, f3 = motors
    if all(1e-9 < f < f_max - 1e-9 for f in motors):  # unsaturated: exact allocation
        assert sum(motors) == pytest.approx(thrust, abs=1e-9)
        assert lever * (-f0 - f1 + f2 + f3) == pytest.approx(tx, abs=1e-9)
        assert lever * (-f0 + f1 + f2 - f3) == pytest.approx(ty, abs=1e-9)
        assert vp.yaw_torque_per_thrust_m * (f0 - f1 + f2 - f3) == pytest.approx(tz, abs=1e-9)
