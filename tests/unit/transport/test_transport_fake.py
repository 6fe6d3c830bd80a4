"""FakeVehicle: kinematics, phases, watchdog, injected faults, typed errors."""

from __future__ import annotations

import math

import pytest

from flightstack.core.clock import ManualClock
from flightstack.core.errors import CommandRejected, LinkTimeout
from flightstack.core.types import Setpoint, SetpointKind
from flightstack.transport import (
    FlightPhase,
    LinkEventKind,
    LinkLost,
    LinkState,
    NotConnected,
    NotReady,
    Vehicle,
)
from flightstack.transport.fake import FakeConfig, FakeVehicle
from flightstack.transport.fake_uri import fake_from_uri
from flightstack.transport.fake_world import RoomWorld


def _flying(config: FakeConfig | None = None) -> tuple[FakeVehicle, ManualClock]:
    clock = ManualClock()
    v = FakeVehicle(clock, config or FakeConfig(max_speed_m_s=None), RoomWorld())
    v.connect()
    v.action.arm()
    v.action.takeoff(1.0)
    clock.advance(5.0)
    return v, clock


def test_fake_is_a_vehicle() -> None:
    assert isinstance(FakeVehicle(), Vehicle)


def test_first_order_response_has_the_configured_time_constant() -> None:
    v, clock = _flying()
    v.offboard.start(Setpoint(1.0, 0.0, 1.0))
    x0 = v.telemetry.pose().x  # type: ignore[union-attr]
    for _ in range(35):  # stream 0.35 s = one time constant
        clock.advance(0.01)
        v.offboard.send(Setpoint(1.0, 0.0, 1.0))
    x = v.telemetry.pose().x  # type: ignore[union-attr]
    assert (1.0 - x) / (1.0 - x0) == pytest.approx(math.exp(-1.0), abs=1e-3)


def test_takeoff_then_land_goes_through_the_phases_and_disarms() -> None:
    clock = ManualClock()
    v = FakeVehicle(clock)
    v.connect()
    v.action.arm()
    v.action.takeoff(1.0)
    assert v.telemetry.state().phase is FlightPhase.TAKING_OFF  # type: ignore[union-attr]
    clock.advance(5.0)
    state = v.telemetry.state()
    assert state is not None
    assert state.phase is FlightPhase.IN_AIR
    assert state.armed
    assert v.telemetry.pose().z == pytest.approx(1.0, abs=0.05)  # type: ignore[union-attr]
    v.action.land()
    clock.advance(5.0)
    state = v.telemetry.state()
    assert state is not None
    assert state.phase is FlightPhase.ON_GROUND
    assert not state.armed


def test_watchdog_holds_then_lands_when_the_executive_stops_ticking() -> None:
    v, clock = _flying()
    v.offboard.start(Setpoint(0.0, 0.0, 1.0))
    clock.advance(0.6)  # > offboard_timeout_s
    assert v.telemetry.state().mode == "FAILSAFE"  # type: ignore[union-attr]
    kinds = [e.kind for e in v.link.poll_events()]
    assert LinkEventKind.FAILSAFE in kinds
    with pytest.raises(CommandRejected, match="left offboard"):
        v.offboard.send(Setpoint(0.0, 0.0, 1.0))
    clock.advance(5.0)
    state = v.telemetry.state()
    assert state is not None
    assert state.phase is FlightPhase.ON_GROUND


def test_refused_arm_carries_the_reason() -> None:
    v = FakeVehicle()
    v.connect()
    v.faults.refuse_arm = "PreArm: compass not calibrated"
    with pytest.raises(CommandRejected) as info:
        v.action.arm()
    assert info.value.reason == "PreArm: compass not calibrated"
    assert info.value.command == "arm()"


def test_not_ready_names_what_is_missing_within_the_timeout() -> None:
    clock = ManualClock()
    v = FakeVehicle(clock, FakeConfig(requires_external_pose=True))
    v.connect()
    with pytest.raises(NotReady, match="external pose"):
        v.link.wait_ready(2.0)
    assert clock.now_s() == pytest.approx(2.0, abs=0.06)
    v.mocap.send_external_pose(v.telemetry.pose())  # type: ignore[arg-type]
    v.link.wait_ready(1.0)


def test_link_loss_mid_flight_gives_typed_errors_and_an_event() -> None:
    v, clock = _flying()
    v.offboard.start(Setpoint(0.0, 0.0, 1.0))
    v.lose_link()
    with pytest.raises(LinkTimeout, match=r"no answer within 1\.0 s"):
        v.action.land(timeout_s=1.0)  # loss not detected yet: the call times out
    assert v.link.status().state is LinkState.LOST
    assert any(e.kind is LinkEventKind.LOST for e in v.link.poll_events())
    with pytest.raises(LinkLost):
        v.offboard.send(Setpoint(0.0, 0.0, 1.0))
    with pytest.raises(LinkLost):
        v.action.land()
    clock.advance(5.0)  # the vehicle's own watchdog landed it; telemetry stayed frozen
    assert v.link.status().state is LinkState.LOST
    assert v.model.phase is FlightPhase.ON_GROUND
    assert v.telemetry.pose().z == pytest.approx(1.0, abs=0.05)  # type: ignore[union-attr]


def test_stale_telemetry_keeps_its_old_timestamp() -> None:
    v, clock = _flying()
    t_frozen = v.telemetry.pose().timestamp_s  # type: ignore[union-attr]
    v.freeze_telemetry()
    clock.advance(3.0)
    pose = v.telemetry.pose()
    assert pose is not None
    assert pose.timestamp_s == t_frozen
    assert v.clock.now_s() - pose.timestamp_s == pytest.approx(3.0)
    assert v.link.status().state is LinkState.CONNECTED


def test_commands_before_connect_and_send_before_start_raise() -> None:
    v = FakeVehicle()
    with pytest.raises(NotConnected):
        v.action.arm()
    v.connect()
    with pytest.raises(NotConnected, match=r"before offboard\.start"):
        v.offboard.send(Setpoint(0.0, 0.0, 1.0))
    with pytest.raises(CommandRejected, match="not armed"):
        v.action.takeoff(1.0)


def test_connect_during_link_loss_times_out() -> None:
    clock = ManualClock()
    v = FakeVehicle(clock)
    v.faults.link_lost_at_s = 0.0
    with pytest.raises(LinkTimeout):
        v.connect(timeout_s=3.0)
    assert clock.now_s() == pytest.approx(3.0)


def test_velocity_setpoints_integrate_the_target() -> None:
    v, clock = _flying()
    v.offboard.start(Setpoint(0.0, 0.0, 1.0, vx=0.5, kind=SetpointKind.VELOCITY))
    for _ in range(200):
        clock.advance(0.01)
        v.offboard.send(Setpoint(0.0, 0.0, 1.0, vx=0.5, kind=SetpointKind.VELOCITY))
    assert v.telemetry.pose().x == pytest.approx(1.0 - 0.5 * 0.35, abs=0.05)  # type: ignore[union-attr]


def test_ranges_follow_the_world_callback_and_setpoint_stats_count() -> None:
    v, clock = _flying()
    scan = v.telemetry.ranges()
    assert scan is not None
    assert scan.ranges_m.tolist() == pytest.approx([2.5, 2.5, 2.5, 2.5], abs=1e-6)
    v.offboard.start(Setpoint(0.0, 0.0, 1.0))
    for _ in range(20):
        clock.advance(0.05)
        v.offboard.send(Setpoint(0.0, 0.0, 1.0))
    stats = v.offboard.stats()
    assert stats.sent == 21
    assert stats.rate_hz == pytest.approx(20.0)


def test_fake_from_uri_validates() -> None:
    assert fake_from_uri("room").info.has_rangefinders
    assert not fake_from_uri("").info.has_rangefinders
    with pytest.raises(ValueError, match="fake:nope"):
        fake_from_uri("nope")
    with pytest.raises(ValueError, match="unknown options"):
        fake_from_uri("", colour="red")
