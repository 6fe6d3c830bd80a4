"""Pure MAVLink conversions: modes, NED setpoints, beams, mocap quaternions, key files, URIs."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_bridge.mavlink import codec
from firmware_bridge.mavlink.codec import Flavour
from firmware_bridge.mavlink.config import load_signing_key
from firmware_bridge.mavlink.connection import parse_target
from flightstack.core.errors import ConfigError
from flightstack.core.frames import euler_from_quat, euler_ned_to_enu
from flightstack.core.types import Pose, Setpoint, SetpointKind
from flightstack.transport import FlightPhase, UnsupportedLink


def test_mode_names_and_numbers() -> None:
    assert codec.mode_name(Flavour.ARDUPILOT, 4) == "GUIDED"
    assert codec.mode_name(Flavour.PX4, 6 << 16) == "OFFBOARD"
    assert codec.mode_name(Flavour.PX4, (4 << 16) | (3 << 24)) == "AUTO.LOITER"
    assert codec.mode_numbers(Flavour.PX4, "AUTO.LOITER") == (4, 3)
    assert codec.mode_numbers(Flavour.ARDUPILOT, "LAND") == (9, 0)
    assert codec.flavour_of(codec.M.MAV_AUTOPILOT_PX4) is Flavour.PX4
    assert codec.flavour_of(codec.M.MAV_AUTOPILOT_INVALID) is None


def test_position_setpoint_goes_out_in_ned() -> None:
    sp = Setpoint(1.0, 2.0, 3.0, yaw=0.0, vx=0.5, vy=-0.25, vz=0.1)
    t = codec.setpoint_to_target(sp)
    assert (t.x, t.y, t.z) == pytest.approx((2.0, 1.0, -3.0))
    assert (t.vx, t.vy, t.vz) == pytest.approx((-0.25, 0.5, -0.1))
    assert t.yaw == pytest.approx(math.pi / 2.0)  # facing east is NED yaw +90 deg
    assert t.type_mask == codec.POSITION_TYPE_MASK
    assert t.frame == codec.M.MAV_FRAME_LOCAL_NED


def test_velocity_setpoint_ignores_position_and_flips_the_yaw_rate() -> None:
    t = codec.setpoint_to_target(
        Setpoint(0.0, 0.0, 1.0, vx=1.0, yaw_rate=0.2, kind=SetpointKind.VELOCITY)
    )
    assert t.type_mask & 0b111 == 0b111
    assert (t.vx, t.vy) == pytest.approx((0.0, 1.0))
    assert t.yaw_rate == pytest.approx(-0.2)


@pytest.mark.parametrize(
    ("orientation", "angle"),
    [(0, 0.0), (2, -math.pi / 2.0), (6, math.pi / 2.0), (1, -math.pi / 4.0), (4, -math.pi)],
)
def test_distance_sensor_orientation_to_flu_angle(orientation: int, angle: float) -> None:
    assert codec.beam_angle_rad(orientation) == pytest.approx(angle)


def test_up_and_down_sensors_are_not_beams() -> None:
    assert codec.beam_angle_rad(24) is None
    assert codec.beam_angle_rad(25) is None
    assert codec.is_downward(25)


def test_beam_readings() -> None:
    assert codec.beam_reading_m(123, 2, 400) == pytest.approx(1.23)
    assert math.isinf(codec.beam_reading_m(401, 2, 400))
    assert math.isnan(codec.beam_reading_m(1, 2, 400))


def test_landed_state() -> None:
    assert codec.landed_phase(codec.M.MAV_LANDED_STATE_IN_AIR) is FlightPhase.IN_AIR
    assert codec.landed_phase(0) is FlightPhase.UNKNOWN


@given(
    st.floats(-3, 3), st.floats(-3, 3), st.floats(0, 3),
    st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-3.1, 3.1),
)  # fmt: skip
def test_mocap_quaternion_round_trips_through_ned(
    x: float, y: float, z: float, roll: float, pitch: float, yaw: float
) -> None:
    pose = Pose(x, y, z, yaw, roll, pitch)
    (qw, qx, qy, qz), n, e, d = codec.mocap_fields(pose)
    back = codec.pose_from_ned((n, e, d), euler_from_quat(qx, qy, qz, qw), 0.0)
    assert (back.x, back.y, back.z) == pytest.approx((x, y, z), abs=1e-9)
    assert (back.roll, back.pitch) == pytest.approx((roll, pitch), abs=1e-9)
    assert math.remainder(back.yaw - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    vision = codec.vision_fields(pose)
    assert euler_ned_to_enu(*vision[3:])[2] == pytest.approx(back.yaw, abs=1e-9)


def test_signing_key_files(tmp_path: Path) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(bytes(range(32)))
    assert load_signing_key(raw) == bytes(range(32))
    hexed = tmp_path / "hex.key"
    hexed.write_text(bytes(range(32)).hex() + "\n")
    assert load_signing_key(hexed) == bytes(range(32))
    bad = tmp_path / "bad.key"
    bad.write_text("secret")
    with pytest.raises(ConfigError, match="32 raw bytes or 64 hex"):
        load_signing_key(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_signing_key(tmp_path / "missing.key")


@pytest.mark.parametrize(
    ("target", "kind", "device", "baud"),
    [
        ("udpin:0.0.0.0:14550", "udpin", "udpin:0.0.0.0:14550", 0),
        ("udpout:10.0.0.2:14555", "udpout", "udpout:10.0.0.2:14555", 0),
        ("udp:localhost:14550", "udpout", "udpout:localhost:14550", 0),
        ("tcp:127.0.0.1:5760", "tcp", "tcp:127.0.0.1:5760", 0),
        ("/dev/ttyUSB0:57600", "serial", "/dev/ttyUSB0", 57600),
        ("/dev/ttyACM0", "serial", "/dev/ttyACM0", 115200),
    ],
)
def test_uri_targets(target: str, kind: str, device: str, baud: int) -> None:
    ep = parse_target(target, default_baud=115200)
    assert (ep.kind, ep.device, ep.baud) == (kind, device, baud)


def test_bad_uri_target() -> None:
    with pytest.raises(UnsupportedLink):
        parse_target("serial0")
