"""Crazyflie log packing and log-value conversions."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_bridge.crazyflie import codec
from flightstack.transport import BatteryLevel, FlightPhase


def test_the_telemetry_fits_three_log_packets() -> None:
    fast = codec.pack_blocks([*codec.POSE_VARS, *codec.TRACKING_VARS])
    assert [len(b) for b in fast] == [9, 2]  # a create request takes 9 variables at most
    assert [codec.block_bytes(b) for b in fast] == [24, 4]
    rest = codec.pack_blocks([*codec.RANGE_VARS, *codec.STATUS_VARS])
    assert len(rest) == 1
    assert codec.block_bytes(rest[0]) == 16


@given(st.lists(st.sampled_from(sorted(codec.LOG_SIZES)), min_size=1, max_size=40))
def test_packing_never_exceeds_26_bytes_and_keeps_every_variable(fetches: list[str]) -> None:
    variables = [(f"g.v{i}", f) for i, f in enumerate(fetches)]
    blocks = codec.pack_blocks(variables)
    assert all(codec.block_bytes(b) <= codec.MAX_LOG_BYTES for b in blocks)
    assert all(len(b) <= codec.MAX_LOG_VARS for b in blocks)
    flat = sorted(v for b in blocks for v in b)
    assert flat == sorted(variables)


def test_unknown_fetch_type() -> None:
    with pytest.raises(ValueError, match="bad fetch type"):
        codec.pack_blocks([("a.b", "double")])


def test_tick_unwrapping() -> None:
    ticks = codec.TickUnwrapper()
    assert ticks.seconds(16_777_000) == pytest.approx(16_777.0)
    assert ticks.seconds(100) == pytest.approx((16_777_216 + 100) / 1000.0)


def test_pose_uses_degrees_and_the_legacy_pitch_sign() -> None:
    values = {
        "stateEstimate.x": 1.0, "stateEstimate.y": -2.0, "stateEstimate.z": 0.5,
        "stateEstimate.yaw": 90.0, "stateEstimate.roll": 10.0, "stateEstimate.pitch": 5.0,
        "stateEstimate.vx": 0.1, "stateEstimate.vy": 0.2, "stateEstimate.vz": -0.3,
    }  # fmt: skip
    pose = codec.pose_from_log(values, 3.0)
    assert (pose.x, pose.y, pose.z, pose.timestamp_s) == (1.0, -2.0, 0.5, 3.0)
    assert pose.yaw == pytest.approx(math.pi / 2.0)
    assert pose.roll == pytest.approx(math.radians(10.0))
    assert pose.pitch == pytest.approx(-math.radians(5.0))
    twist = codec.twist_from_log(values, 3.0)
    assert (twist.vx, twist.vy, twist.vz) == (0.1, 0.2, -0.3)


def test_multiranger_scan() -> None:
    values = {"range.front": 1234.0, "range.left": 8000.0, "range.back": 32767.0,
              "range.right": 40.0, "range.up": 100.0}  # fmt: skip
    scan = codec.scan_from_log(values, 1.0, 4.0)
    assert scan is not None
    assert scan.angles_rad.tolist() == pytest.approx([0.0, math.pi / 2, math.pi, -math.pi / 2])
    assert scan.ranges_m.tolist() == pytest.approx([1.234, 4.0, 4.0, 0.04])
    assert scan.hit.tolist() == [True, False, False, True]
    assert codec.scan_from_log({"pm.vbat": 4.0}, 1.0, 4.0) is None


def test_battery_levels() -> None:
    ok = codec.battery_from_log({"pm.vbat": 4.0, "pm.batteryLevel": 80}, 0.0, 3.4, 3.2)
    assert ok is not None
    assert ok.level is BatteryLevel.OK
    assert ok.remaining_frac == 0.8
    low = codec.battery_from_log({"pm.vbat": 3.3}, 0.0, 3.4, 3.2)
    assert low is not None
    assert low.level is BatteryLevel.LOW
    shutdown = codec.battery_from_log({"pm.vbat": 3.9, "pm.state": 4}, 0.0, 3.4, 3.2)
    assert shutdown is not None
    assert shutdown.level is BatteryLevel.CRITICAL


def test_supervisor_bits() -> None:
    flying = codec.Supervisor(0b1_0001_1011)  # can arm, armed, can fly, flying, HL active
    state = flying.state(streaming=False, t_s=2.0)
    assert state.armed
    assert state.phase is FlightPhase.IN_AIR
    assert state.mode == "HL"
    assert state.can_arm
    assert codec.Supervisor(0b11).state(True, 0.0).mode == "OFFBOARD"
    assert codec.Supervisor(1 << 7).state(True, 0.0).mode == "CRASHED"
    assert codec.describe_bits(0b11) == "can be armed, armed"
    assert codec.describe_bits(0) == "none"
