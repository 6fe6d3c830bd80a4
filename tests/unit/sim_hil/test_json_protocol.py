"""ArduPilot JSON physics protocol: servo packets, reply encoding, motor mapping (no binary)."""

from __future__ import annotations

import json
import math
import re
import struct

import pytest

from flightstack.core.errors import ConfigError
from sim_hil.json_protocol import (
    MAGIC_16,
    MAGIC_32,
    PACKET_16_BYTES,
    PACKET_32_BYTES,
    QUAD_X_SERVO_FOR_KERNEL,
    MotorMap,
    decode_servo_packet,
    encode_sensors,
    encode_servo_packet,
)

SENSE = [0.1, -0.2, 0.3, 0.01, -0.02, -9.81, 1.5, -2.25, -0.75, 0.5, 0.25, -0.125, 0.05, -0.04, 1.2]


def test_servo_packet_as_ardupilot_packs_it() -> None:
    # struct servo_packet_16 { uint16 magic; uint16 frame_rate; uint32 frame_count; uint16 pwm[16] }
    pwm = [1000 + 10 * i for i in range(16)]
    raw = struct.pack("<HHI16H", 18458, 400, 123456, *pwm)
    assert len(raw) == PACKET_16_BYTES == 40
    pkt = decode_servo_packet(raw)
    assert pkt is not None
    assert (pkt.frame_rate_hz, pkt.frame_count, pkt.pwm_us) == (400, 123456, tuple(pwm))
    assert encode_servo_packet(400, 123456, pwm) == raw


def test_32_channel_packet() -> None:
    pwm = list(range(1100, 1132))
    raw = encode_servo_packet(1200, 7, pwm)
    assert len(raw) == PACKET_32_BYTES == 72
    assert struct.unpack_from("<H", raw)[0] == MAGIC_32
    pkt = decode_servo_packet(raw)
    assert pkt is not None
    assert pkt.pwm_us == tuple(pwm)


@pytest.mark.parametrize(
    "raw",
    [
        b"",
        b"\x00" * 39,
        struct.pack("<HHI16H", 12345, 400, 1, *([1000] * 16)),  # wrong magic
        struct.pack("<HHI16H", MAGIC_32, 400, 1, *([1000] * 16)),  # 32-channel magic, 16 ch
        struct.pack("<HHI16H", MAGIC_16, 0, 1, *([1000] * 16)),  # no frame rate
        b'{"timestamp":1}',
    ],
)
def test_malformed_packets_are_rejected(raw: bytes) -> None:
    assert decode_servo_packet(raw) is None


def test_encode_servo_packet_needs_16_or_32_channels() -> None:
    with pytest.raises(ConfigError):
        encode_servo_packet(400, 1, [1000] * 8)


def _ardupilot_style_read(text: str, section: str, key: str) -> list[float]:
    """Read a value the way SIM_JSON.cpp does: strstr the section, then the key, skip 2 chars."""
    start = text.find(section) + len(section) + 1 if section else 0
    at = text.find(key, start)
    assert at >= 0, key
    value = text[at + len(key) + 2 :]
    if value.startswith("["):
        return [float(v) for v in value[1 : value.index("]")].split(",")]
    return [float(re.match(r"[-+0-9.eE]+", value).group(0))]  # type: ignore[union-attr]


def test_reply_is_compact_newline_framed_json_that_sim_json_parses() -> None:
    ranges = [1.234, 4.05, 0.5, 3.999, 4.05, 0.021]
    raw = encode_sensors(12.3456789, SENSE, ranges)
    text = raw.decode("ascii")
    assert text.startswith("\n")
    assert text.endswith("}\n")
    assert text.count("\n") == 2
    assert ": " not in text
    assert ", " not in text
    data = json.loads(text)
    assert data["timestamp"] == pytest.approx(12.345679, abs=1e-6)
    assert data["imu"]["gyro"] == pytest.approx(SENSE[0:3], abs=1e-6)
    assert data["imu"]["accel_body"] == pytest.approx(SENSE[3:6], abs=1e-5)
    assert data["position"] == pytest.approx(SENSE[6:9], abs=1e-5)
    assert data["velocity"] == pytest.approx(SENSE[9:12], abs=1e-5)
    assert data["attitude"] == pytest.approx(SENSE[12:15], abs=1e-6)
    assert [data[f"rng_{i}"] for i in range(1, 7)] == pytest.approx(ranges, abs=1e-3)
    # ...and the way ArduPilot's strstr parser finds them:
    assert _ardupilot_style_read(text, "imu", "gyro") == pytest.approx(SENSE[0:3])
    assert _ardupilot_style_read(text, "imu", "accel_body") == pytest.approx(SENSE[3:6])
    assert _ardupilot_style_read(text, "", "position") == pytest.approx(SENSE[6:9])
    assert _ardupilot_style_read(text, "", "attitude") == pytest.approx(SENSE[12:15])
    assert _ardupilot_style_read(text, "", "rng_6") == pytest.approx([0.021])


def test_reply_without_ranges_has_no_rng_keys() -> None:
    assert b"rng_" not in encode_sensors(0.0, SENSE)
    assert b'"rng_3":' in encode_sensors(0.0, SENSE, [1.0, 2.0, 3.0])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_refused(bad: float) -> None:
    with pytest.raises(ConfigError, match="non-finite"):
        encode_sensors(0.0, [*SENSE[:14], bad])
    with pytest.raises(ConfigError, match="non-finite"):
        encode_sensors(0.0, SENSE, [1.0, bad])


def test_wrong_lengths_are_refused() -> None:
    with pytest.raises(ConfigError):
        encode_sensors(0.0, SENSE[:14])
    with pytest.raises(ConfigError):
        encode_sensors(0.0, SENSE, [1.0] * 7)


def test_thrust_curve_follows_mot_thst_expo() -> None:
    m = MotorMap(max_thrust_n=7.5, thrust_expo=0.65)
    assert m.thrust_n(1000) == 0.0
    assert m.thrust_n(900) == 0.0  # below MOT_PWM_MIN: clamped
    assert m.thrust_n(2000) == pytest.approx(7.5)
    assert m.thrust_n(2100) == pytest.approx(7.5)
    assert m.thrust_n(1500) == pytest.approx(7.5 * (0.35 * 0.5 + 0.65 * 0.25))
    linear = MotorMap(max_thrust_n=2.0, pwm_min_us=1100, pwm_max_us=1900, thrust_expo=0.0)
    assert linear.thrust_n(1500) == pytest.approx(1.0)


def test_quad_x_servo_order_onto_kernel_motors() -> None:
    # ArduCopter quad X: servo 1 front-right, 2 back-left, 3 front-left, 4 back-right.
    # Kernel motors: 0 front-right, 1 back-right, 2 back-left, 3 front-left.
    assert QUAD_X_SERVO_FOR_KERNEL == (0, 3, 1, 2)
    m = MotorMap(max_thrust_n=1.0, thrust_expo=0.0)
    fr, bl, fl, br = 1100, 1200, 1300, 1400
    thrusts = m.thrusts([fr, bl, fl, br, *([1000] * 12)])
    assert thrusts == pytest.approx((0.1, 0.4, 0.2, 0.3))


def test_armed_reads_spinning_motor_outputs() -> None:
    m = MotorMap(max_thrust_n=1.0)
    assert not m.armed([1000] * 16)
    assert m.armed([1100, 1100, 1100, 1100, *([1000] * 12)])  # MOT_SPIN_ARM 0.1
    assert not m.armed([1000, 1000, 1000, 1000, 1900, *([1000] * 11)])  # not a motor


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_thrust_n": 0.0},
        {"max_thrust_n": 1.0, "pwm_min_us": 2000.0, "pwm_max_us": 1000.0},
        {"max_thrust_n": 1.0, "thrust_expo": 1.5},
    ],
)
def test_motor_map_validation(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        MotorMap(**kwargs)
