"""Tests of the emulated autopilot (sim_hil.autopilot), flown in lockstep in the simulator."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.core.types import Pose
from sim_hil.autopilot import (
    Autopilot,
    AutopilotKind,
    CommandResult,
    LandedState,
    Mode,
)
from sim_hil.dynamics import RigidBodyState
from sim_hil.faults import BatteryFaultConfig, FaultConfig, MocapFaultConfig
from sim_hil.flight_control import MinJerkSegment
from sim_hil.params import ParamSpec, ParamStore, ParamType
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.world import World

ARDU, PX4, CF = AutopilotKind.ARDUCOPTER, AutopilotKind.PX4, AutopilotKind.CRAZYFLIE


def _world() -> World:
    return World(20.0, np.zeros((0, 2)), 0.25, Pose(1.0, -2.0, 1.0, 0.3), "default", "low")


def _sim(kind: AutopilotKind, **kw: object) -> Simulator:
    sim = Simulator(_world(), SimConfig(autopilot=kind, **kw), np.random.default_rng(5))  # type: ignore[arg-type]
    sim.step(0.3)  # mocap frames arrive, the estimator initialises
    return sim


def _texts(sim: Simulator) -> list[str]:
    return [t for _, t in sim.autopilot.statustext_drain()]


def _airborne(kind: AutopilotKind, height_m: float = 1.0, **kw: object) -> Simulator:
    sim = _sim(kind, **kw)
    ap = sim.autopilot
    if kind is PX4:
        assert ap.set_mode(Mode.HOLD).accepted
    if kind is ARDU:  # it boots in STABILIZE, as the real ArduCopter does
        assert ap.set_mode(Mode.GUIDED).accepted
    if kind is not CF:
        assert ap.arm().accepted
    assert ap.takeoff(height_m, 2.0 if kind is CF else None).accepted
    sim.step(4.0)
    assert ap.landed_state is LandedState.IN_AIR
    return sim


@pytest.mark.parametrize("kind", [ARDU, PX4, CF])
def test_takeoff_to_one_metre_then_land_and_disarm(kind: AutopilotKind) -> None:
    sim = _airborne(kind, 1.0)
    ap = sim.autopilot
    s = sim.state
    assert s.z == pytest.approx(1.0, abs=0.05)
    assert math.hypot(s.x - 1.0, s.y + 2.0) < 0.05
    assert ap.snapshot().pose.z == pytest.approx(s.z, abs=0.01)
    assert ap.land(2.0).accepted
    sim.step(0.5)
    assert ap.landed_state is LandedState.LANDING
    sim.step(5.0)
    assert ap.landed_state is LandedState.ON_GROUND
    assert sim.state.z == 0.0
    assert not ap.crashed
    assert sim.state.thrust_n < 0.2 * sim.vehicle.weight_n
    texts = _texts(sim)
    assert "Takeoff complete" in texts
    assert "Landed" in texts
    if kind is ARDU:
        assert not ap.armed  # LAND disarms on touchdown
    if kind is PX4:
        sim.step(2.5)  # COM_DISARM_LAND
        assert not ap.armed


def test_prearm_refuses_without_position_and_says_why() -> None:
    sim = _sim(ARDU, internal_mocap=False)
    ap = sim.autopilot
    snap = ap.snapshot()
    assert not snap.can_arm
    assert not snap.position_valid
    assert "mocap/position not available" in snap.prearm_failures
    result = ap.arm()
    assert result == CommandResult(False, "PreArm: mocap/position not available")
    assert (3, "PreArm: mocap/position not available") in ap.statustext_drain()
    for _ in range(20):  # a client streams mocap: now it may arm
        ap.external_pose(1.0, -2.0, 0.0, 0.3)
        sim.step(0.01)
    assert ap.snapshot().can_arm
    assert ap.arm().accepted


@pytest.mark.parametrize(
    ("kind", "prefix"), [(ARDU, "PreArm: "), (PX4, "Preflight Fail: "), (CF, "Arming refused: ")]
)
def test_prearm_refuses_a_critical_battery(kind: AutopilotKind, prefix: str) -> None:
    faults = FaultConfig(battery=BatteryFaultConfig(initial_soc=0.0))
    sim = _sim(kind, faults=faults)
    result = sim.autopilot.arm()
    assert not result.accepted
    assert result.reason == prefix + "battery critical"


def test_prearm_refuses_when_not_level() -> None:
    ap = Autopilot(ARDU)
    ap.tick(0.1)
    ap.external_pose(0.0, 0.0, 0.0, 0.0, 0.1)
    tilted = RigidBodyState(0.1, 0, 0, 0, 0, 0, 0, 0.6, 0.0, 0, 0, 0, 0, (0, 0, 0, 0), True, False)
    ap.control(tilted, (0.0, 0.0, 0.0), 0.01)
    assert ap.prearm_failures() == ("not level",)
    assert ap.arm().reason == "PreArm: not level"


def test_arducopter_takeoff_needs_arming_and_guided() -> None:
    sim = _sim(ARDU)
    ap = sim.autopilot
    assert ap.takeoff(1.0).reason == "Takeoff refused: vehicle not armed"
    assert ap.set_mode(Mode.OFFBOARD).reason == "Mode OFFBOARD not available on arducopter"
    assert ap.set_mode(Mode.STABILIZE).accepted
    assert ap.arm().accepted
    assert "needs GUIDED" in ap.takeoff(1.0).reason
    assert ap.set_mode(Mode.GUIDED).accepted
    assert ap.takeoff(float("nan")).reason.startswith("Takeoff refused: bad height")


def test_arducopter_auto_disarms_on_the_ground() -> None:
    sim = _sim(ARDU)
    ap = sim.autopilot
    assert ap.arm().accepted
    sim.step(9.5)
    assert ap.armed
    sim.step(1.0)  # DISARM_DELAY = 10 s
    assert not ap.armed


def test_disarm_in_the_air_needs_force() -> None:
    sim = _airborne(ARDU)
    ap = sim.autopilot
    assert not ap.disarm().accepted
    assert ap.disarm(force=True).accepted
    assert not ap.armed
    sim.step(1.0)
    assert sim.state.z < 0.5  # falling


@pytest.mark.parametrize("kind", [ARDU, PX4, CF])
@pytest.mark.parametrize("axis", ["x", "y"])
def test_position_step_settles_without_overshoot(kind: AutopilotKind, axis: str) -> None:
    sim = _airborne(kind)
    ap = sim.autopilot
    if kind is PX4:
        ap.set_position_target(1.0, -2.0, 1.0, 0.0)
        assert ap.set_mode(Mode.OFFBOARD).accepted
    goal = (2.0, -2.0) if axis == "x" else (1.0, -1.0)
    trace = []
    for _ in range(250):  # 5 s of 50 Hz setpoints
        ap.set_position_target(goal[0], goal[1], 1.0, 0.3)
        sim.step(0.02)
        trace.append((sim.time_s, sim.state.x if axis == "x" else sim.state.y))
    t = np.array([p[0] for p in trace]) - trace[0][0]
    pos = np.array([p[1] for p in trace])
    target = goal[0] if axis == "x" else goal[1]
    err = np.abs(pos - target)
    outside = np.nonzero(err > 0.1)[0]
    settle_s = t[outside[-1] + 1] if outside.size else 0.0
    assert settle_s < 5.0 - 0.5  # settled (and stayed) well within 5 s
    assert np.max(pos - target) < 0.3  # < 30 % overshoot of the 1 m step
    assert err[-1] < 0.02


def test_crazyflie_watchdog_levels_after_500_ms_and_cuts_after_2_s() -> None:
    sim = _sim(CF)
    ap = sim.autopilot
    for _ in range(150):  # climb on streamed setpoints (auto-arm)
        ap.set_position_target(1.0, -2.0, 1.0, 0.3)
        sim.step(0.02)
    assert ap.armed
    assert sim.state.z > 0.8
    ap.set_position_target(1.0, -2.0, 1.0, 0.3)
    _texts(sim)
    sim.step(0.45)
    assert not _texts(sim)
    sim.step(0.1)
    assert "Watchdog: no setpoint for 500 ms, levelling out" in _texts(sim)
    assert sim.state.thrust_n > 0.8 * sim.vehicle.weight_n  # still flying, level
    assert abs(sim.state.roll) < 0.05
    assert abs(sim.state.pitch) < 0.05
    sim.step(1.4)  # 1.95 s after the last setpoint
    assert sim.state.thrust_n > 0.5 * sim.vehicle.weight_n
    sim.step(0.1)
    assert "Watchdog: no setpoint for 2 s, motors stopped" in _texts(sim)
    sim.step(0.1)
    assert sim.state.thrust_n < 0.1 * sim.vehicle.weight_n
    assert sim.state.vz < -0.3  # falling


def test_crazyflie_high_level_commander_waits_for_notify_setpoint_stop() -> None:
    sim = _sim(CF)
    ap = sim.autopilot
    for _ in range(100):
        ap.set_position_target(1.0, -2.0, 0.8)
        sim.step(0.02)
    blocked = ap.go_to(1.5, -2.0, 0.8, None, 1.0)
    assert not blocked.accepted
    assert "notify_setpoint_stop" in blocked.reason
    ap.notify_setpoint_stop(100)
    assert ap.go_to(1.5, -2.0, 0.8, None, 1.0).accepted
    sim.step(3.0)  # the high-level commander keeps the vehicle: no watchdog
    assert (sim.state.x, sim.state.z) == pytest.approx((1.5, 0.8), abs=0.05)
    assert ap.armed
    assert sim.state.thrust_n > 0.8 * sim.vehicle.weight_n
    assert ap.hl_stop().accepted
    sim.step(0.1)
    assert sim.state.thrust_n < 0.1 * sim.vehicle.weight_n  # HL stop turns the motors off


def test_crazyflie_stop_setpoint_stops_the_motors_at_once() -> None:
    sim = _airborne(CF)
    sim.autopilot.stop_motors()
    sim.step(0.1)
    assert sim.state.thrust_n < 0.05 * sim.vehicle.weight_n


def test_crazyflie_ignores_setpoints_it_cannot_arm_for() -> None:
    sim = _sim(CF, internal_mocap=False)
    ap = sim.autopilot
    for _ in range(50):
        ap.set_position_target(1.0, -2.0, 1.0)
        sim.step(0.02)
    assert not ap.armed
    assert sim.state.z == 0.0
    assert "Arming refused: mocap/position not available" in _texts(sim)


def test_guided_velocity_target_times_out_after_3_s_and_holds() -> None:
    sim = _airborne(ARDU)
    ap = sim.autopilot
    for _ in range(50):
        ap.set_velocity_target(0.5, 0.0, 0.0)
        sim.step(0.02)
    assert sim.state.vx == pytest.approx(0.5, abs=0.1)
    sim.step(2.7)  # still within GUID_TIMEOUT: keeps going
    assert sim.state.vx == pytest.approx(0.5, abs=0.1)
    sim.step(1.5)  # timed out at 3 s: stopped and holding
    assert abs(sim.state.vx) < 0.1
    x_hold = sim.state.x
    sim.step(3.0)
    assert sim.state.x == pytest.approx(x_hold, abs=0.1)
    assert ap.mode is Mode.GUIDED
    assert ap.armed


def test_guided_position_target_never_times_out() -> None:
    sim = _airborne(ARDU)
    ap = sim.autopilot
    ap.set_position_target(2.0, -1.5, 1.2)
    sim.step(15.0)
    s = sim.state
    assert (s.x, s.y, s.z) == pytest.approx((2.0, -1.5, 1.2), abs=0.05)
    assert ap.mode is Mode.GUIDED


def test_px4_offboard_needs_a_stream_and_fails_safe_to_hold_then_land() -> None:
    sim = _sim(PX4)
    ap = sim.autopilot
    assert ap.set_mode(Mode.OFFBOARD).reason == "Switching to OFFBOARD rejected: no offboard signal"
    for _ in range(10):
        ap.set_position_target(1.0, -2.0, 1.0)
        sim.step(0.02)
    assert ap.set_mode(Mode.OFFBOARD).accepted
    assert ap.arm().accepted
    for _ in range(200):  # offboard take-off straight from the setpoints
        ap.set_position_target(1.0, -2.0, 1.0)
        sim.step(0.02)
    assert sim.state.z == pytest.approx(1.0, abs=0.05)
    assert ap.landed_state is LandedState.IN_AIR
    sim.step(0.4)
    assert ap.mode is Mode.OFFBOARD
    sim.step(0.2)  # > COM_OF_LOSS_T = 0.5 s
    assert ap.mode is Mode.HOLD
    assert "Failsafe: offboard signal lost, holding" in _texts(sim)
    sim.step(4.7)
    assert ap.mode is Mode.HOLD
    assert sim.state.z == pytest.approx(1.0, abs=0.05)
    sim.step(0.5)  # COM_FAIL_ACT_T = 5 s
    assert ap.mode is Mode.LAND
    sim.step(4.0)
    assert ap.landed_state is LandedState.ON_GROUND
    sim.step(2.5)
    assert not ap.armed


def test_critical_battery_in_flight_lands_an_arducopter() -> None:
    sim = _airborne(ARDU)
    ap = sim.autopilot
    ap.params.set("BATT_CRT_VOLT", 30.0)  # everything is below this now
    sim.step(10.5)  # BATT_LOW_TIMER
    assert ap.snapshot().battery_level == "critical"
    assert ap.mode is Mode.LAND


@pytest.mark.parametrize("kind", [ARDU, PX4])
def test_position_loss_in_flight_lands(kind: AutopilotKind) -> None:
    faults = FaultConfig(mocap=MocapFaultConfig(loss_windows=((5.0, 100.0),)))
    sim = _airborne(kind, faults=faults)
    ap = sim.autopilot
    sim.step(5.0 + 0.9 - sim.time_s)
    assert ap.mode is not Mode.LAND
    sim.step(0.2)  # estimator timeout: 1 s without a frame
    assert ap.mode is Mode.LAND
    assert not ap.snapshot().position_valid
    sim.step(4.0)
    assert ap.landed_state is LandedState.ON_GROUND
    assert not ap.crashed


def test_rtl_returns_home_and_lands() -> None:
    sim = _airborne(ARDU)
    ap = sim.autopilot
    ap.set_position_target(3.0, 0.0, 1.0)
    sim.step(5.0)
    assert ap.set_mode(Mode.RTL).accepted
    sim.step(12.0)
    s = sim.state
    assert math.hypot(s.x - 1.0, s.y + 2.0) < 0.1
    assert ap.landed_state is LandedState.ON_GROUND
    assert not ap.armed


def test_params_are_typed_range_checked_and_hooked() -> None:
    store = ParamStore([ParamSpec("A_U8", ParamType.U8, 3), ParamSpec("B_F", ParamType.FLOAT, 0.5)])
    seen: list[tuple[str, float | int]] = []
    store.on_change("A_U8", lambda n, v: seen.append((n, v)))
    assert store.names() == ("A_U8", "B_F")
    assert store.index_of("B_F") == 1
    assert store.set("A_U8", 7.0).accepted
    assert store.get("A_U8") == 7
    assert isinstance(store.get("A_U8"), int)
    assert seen == [("A_U8", 7)]
    assert "outside" in store.set("A_U8", 300).reason
    assert "not an integer" in store.set("A_U8", 2.5).reason
    assert store.set("NOPE", 1).reason == "unknown parameter NOPE"
    ro = ParamStore([ParamSpec("R", ParamType.U8, 1, read_only=True)])
    assert ro.set("R", 0).reason == "parameter R is read-only"
    cf = Autopilot(CF).params
    assert cf.is_read_only("deck.bcMultiranger")
    assert cf.get("deck.bcMultiranger") == 1
    ardu = Autopilot(ARDU).params
    assert ardu.get("GUID_TIMEOUT") == 3.0
    assert ardu.type_of("SYSID_THISMAV") is ParamType.U8


def test_snapshot_fields_follow_the_vehicle() -> None:
    sim = _airborne(CF)
    snap = sim.autopilot.snapshot()
    assert snap.time_s == pytest.approx(sim.time_s)
    assert snap.armed
    assert snap.mode is Mode.GUIDED
    assert not snap.crashed
    assert snap.battery_level == "ok"
    assert 3.0 < snap.battery_voltage_v < 4.25
    assert snap.battery_current_a > 1.0
    assert 90.0 < snap.battery_remaining_pct <= 100.0
    assert snap.ranges is not None
    assert snap.ranges_time_s > sim.time_s - 0.1
    assert snap.zrange_m == pytest.approx(1.0, abs=0.05)
    assert snap.home_enu == (1.0, -2.0, 0.0)
    snap2 = dataclasses.replace(snap)
    assert snap2 == snap
    assert sim.autopilot.snapshot() is snap  # cached until something changes


@settings(max_examples=100, deadline=None)
@given(
    start=st.tuples(*[st.floats(-5.0, 5.0)] * 3),
    end=st.tuples(*[st.floats(-5.0, 5.0)] * 3),
    duration=st.floats(0.1, 10.0),
    frac=st.floats(0.0, 1.0),
)
def test_min_jerk_segment_starts_and_ends_at_rest_and_stays_on_the_line(
    start: tuple[float, float, float],
    end: tuple[float, float, float],
    duration: float,
    frac: float,
) -> None:
    seg = MinJerkSegment(start, end, 0.0, 1.0, 2.0, duration)
    first, last = seg.sample(2.0), seg.sample(2.0 + duration)
    assert first.position == pytest.approx(start, abs=1e-9)
    assert last.position == pytest.approx(end, abs=1e-9)
    assert last.done
    assert first.velocity == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert last.velocity == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    mid = seg.sample(2.0 + frac * duration)
    for axis in range(3):
        lo, hi = sorted((start[axis], end[axis]))
        assert lo - 1e-9 <= mid.position[axis] <= hi + 1e-9
    peak = seg.sample(2.0 + duration / 2.0)
    dist = math.dist(start, end)
    assert math.hypot(*peak.velocity) == pytest.approx(1.875 * dist / duration, rel=1e-6, abs=1e-9)


def test_arducopter_gcs_failsafe_lands_when_heartbeats_stop() -> None:
    sim = _airborne(ARDU)
    ap = sim.autopilot
    assert ap.params.set("FS_GCS_ENABLE", 5).accepted  # 5 = land (off by default, as ArduCopter)
    for _ in range(10):
        ap.gcs_heartbeat()
        sim.step(0.5)
    assert ap.mode is Mode.GUIDED
    sim.step(4.3)  # 4.8 s since the last heartbeat (FS_GCS_TIMEOUT = 5 s)
    assert ap.mode is Mode.GUIDED
    sim.step(0.4)
    assert ap.mode is Mode.LAND
    assert "GCS Failsafe" in _texts(sim)
