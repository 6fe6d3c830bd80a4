"""ArduPilot's JSON external-physics protocol (``--model JSON``): the wire side, no I/O.

ArduPilot SITL sends one binary *servo packet* per physics frame to UDP port 9002 (or
``--sim-port-out``) and waits for one JSON reply before the next frame (lockstep)::

    uint16 magic        18458 (16 channels) or 29569 (32 channels, SERVO_32_ENABLE)
    uint16 frame_rate   Hz, the physics step it asks for (SIM_RATE_HZ)
    uint32 frame_count  +1 per new frame; the same count again is a resend
    uint16 pwm[16|32]   servo outputs, microseconds (1000 at rest)

little-endian, 40 or 72 bytes. The reply is one JSON object on its own line, compact: its
parser finds each key with ``strstr`` and reads the value two characters after the key's end
(``"key":value``), so ``": "`` spacing breaks it, as does a key being the prefix of another
key that comes first. Required: ``timestamp`` (s, absolute physics time), ``imu.gyro``
(rad/s, body FRD), ``imu.accel_body`` (m/s^2, body FRD, specific force), ``position`` (m,
NED), ``velocity`` (m/s, NED) and ``attitude`` (roll, pitch, yaw, rad); optional ``rng_1`` ..
``rng_6`` (m), read by ArduPilot's SITL rangefinder driver (``RNGFNDn_TYPE`` 100) of instance
n. A reading beyond ``RNGFNDn_MAX`` makes ArduPilot report that instance out of range high;
NaN would mean "no sensor" (no DISTANCE_SENSOR at all), so no-return beams are sent as
``no_return_m``.

Motors: ArduCopter's quad X (FRAME_CLASS 1, FRAME_TYPE 1) drives servo 1 front-right
(counter-clockwise seen from above), 2 back-left (CCW), 3 front-left (clockwise),
4 back-right (CW); ``QUAD_X_SERVO_FOR_KERNEL`` maps them onto ``sim_hil._kernel``'s motor
order. Thrust follows ArduPilot's own thrust model (``MOT_THST_EXPO``): with
``u = (pwm - MOT_PWM_MIN) / (MOT_PWM_MAX - MOT_PWM_MIN)`` clamped to [0, 1], a motor gives
``f_max * ((1 - expo) * u + expo * u**2)``, so ArduPilot's linearisation is exact.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from flightstack.core.errors import ConfigError

MAGIC_16: Final[int] = 18458
MAGIC_32: Final[int] = 29569
_HEADER = struct.Struct("<HHI")
_PWM_16 = struct.Struct("<16H")
_PWM_32 = struct.Struct("<32H")
PACKET_16_BYTES: Final[int] = _HEADER.size + _PWM_16.size
PACKET_32_BYTES: Final[int] = _HEADER.size + _PWM_32.size
QUAD_X_SERVO_FOR_KERNEL: Final[tuple[int, int, int, int]] = (0, 3, 1, 2)
"""Servo index (0-based) driving kernel motor 0 (front-right), 1 (back-right), 2 (back-left)
and 3 (front-left): ArduCopter's motors 1, 4, 2 and 3."""
RANGEFINDER_ORIENTATIONS: Final[tuple[int, ...]] = (0, 6, 4, 2, 24, 25)
"""``RNGFNDn_ORIENT`` of rng_1 .. rng_6: front, left (yaw 270), back, right (yaw 90), up
(pitch 90), down (pitch 270): the emulator's DISTANCE_SENSOR ids 0-5."""
_SENSE_FORMAT: Final[str] = (
    '\n{"timestamp":%.6f,"imu":{"gyro":[%.6f,%.6f,%.6f],"accel_body":[%.5f,%.5f,%.5f]},'
    '"position":[%.5f,%.5f,%.5f],"velocity":[%.5f,%.5f,%.5f],"attitude":[%.6f,%.6f,%.6f]'
)
_FORMATS: Final[tuple[str, ...]] = tuple(
    _SENSE_FORMAT + "".join(f',"rng_{i + 1}":%.3f' for i in range(n)) + "}\n" for n in range(7)
)


@dataclass(frozen=True, slots=True)
class ServoPacket:
    """One decoded servo packet.

    Attributes:
        frame_rate_hz: Physics rate ArduPilot asks for, Hz.
        frame_count: Frame counter (a repeated count is a resend).
        pwm_us: Servo outputs, microseconds (16 or 32 of them).
    """

    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]


def decode_servo_packet(data: bytes) -> ServoPacket | None:
    """The servo packet in ``data``; None when its size or magic is not ArduPilot's."""
    if len(data) == PACKET_16_BYTES:
        body, magic_expected = _PWM_16, MAGIC_16
    elif len(data) == PACKET_32_BYTES:
        body, magic_expected = _PWM_32, MAGIC_32
    else:
        return None
    magic, rate, count = _HEADER.unpack_from(data)
    if magic != magic_expected or rate == 0:
        return None
    return ServoPacket(rate, count, body.unpack_from(data, _HEADER.size))


def encode_servo_packet(frame_rate_hz: int, frame_count: int, pwm_us: Sequence[int]) -> bytes:
    """A servo packet as ArduPilot sends it (16 or 32 channels; tests and tools)."""
    if len(pwm_us) == 16:
        return _HEADER.pack(MAGIC_16, frame_rate_hz, frame_count) + _PWM_16.pack(*pwm_us)
    if len(pwm_us) == 32:
        return _HEADER.pack(MAGIC_32, frame_rate_hz, frame_count) + _PWM_32.pack(*pwm_us)
    raise ConfigError(f"a servo packet has 16 or 32 channels, got {len(pwm_us)}")


@dataclass(frozen=True)
class MotorMap:
    """PWM to motor thrust, ArduCopter quad X onto the kernel's motor order.

    Attributes:
        max_thrust_n: Thrust of one motor at full throttle (reference voltage), N.
        pwm_min_us: ``MOT_PWM_MIN``, us (zero thrust).
        pwm_max_us: ``MOT_PWM_MAX``, us (full thrust).
        thrust_expo: ``MOT_THST_EXPO``, 0..1 (0 = thrust linear in PWM).
    """

    max_thrust_n: float
    pwm_min_us: float = 1000.0
    pwm_max_us: float = 2000.0
    thrust_expo: float = 0.65

    def __post_init__(self) -> None:
        """Validate."""
        if not (math.isfinite(self.max_thrust_n) and self.max_thrust_n > 0.0):
            raise ConfigError(f"max_thrust_n must be > 0, got {self.max_thrust_n}")
        if not 0.0 <= self.pwm_min_us < self.pwm_max_us <= 3000.0:
            raise ConfigError("need 0 <= pwm_min_us < pwm_max_us <= 3000")
        if not 0.0 <= self.thrust_expo <= 1.0:
            raise ConfigError(f"thrust_expo must be in [0, 1], got {self.thrust_expo}")

    def thrust_n(self, pwm_us: float) -> float:
        """Thrust of one motor at ``pwm_us``, N."""
        u = (pwm_us - self.pwm_min_us) / (self.pwm_max_us - self.pwm_min_us)
        u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
        e = self.thrust_expo
        return self.max_thrust_n * ((1.0 - e) * u + e * u * u)

    def thrusts(self, pwm_us: Sequence[int]) -> tuple[float, float, float, float]:
        """Commanded thrust of kernel motors 0-3 (FR, BR, BL, FL), N, from the servo outputs."""
        a, b, c, d = QUAD_X_SERVO_FOR_KERNEL
        t = self.thrust_n
        return t(pwm_us[a]), t(pwm_us[b]), t(pwm_us[c]), t(pwm_us[d])

    def armed(self, pwm_us: Sequence[int], margin_us: float = 20.0) -> bool:
        """True when any motor output is above its minimum (ArduPilot spins them when armed)."""
        return max(pwm_us[0], pwm_us[1], pwm_us[2], pwm_us[3]) > self.pwm_min_us + margin_us


def encode_sensors(
    timestamp_s: float, sense: Sequence[float], ranges_m: Sequence[float] = ()
) -> bytes:
    """One reply frame: compact JSON between newlines.

    Args:
        timestamp_s: Physics time, s.
        sense: Gyro (3, rad/s, FRD), specific force (3, m/s^2, FRD), position (3, m, NED),
            velocity (3, m/s, NED), roll, pitch, yaw (rad): ``sim_hil._motor_kernel``'s
            ``sense`` layout.
        ranges_m: rng_1, rng_2, ... in metres (at most 6; finite values only).

    Raises:
        ConfigError: Wrong number of values, or a value that is not finite (ArduPilot's parser
            would read garbage).
    """
    n_rng = len(ranges_m)
    if len(sense) != 15 or n_rng > 6:
        raise ConfigError("encode_sensors needs 15 sense values and at most 6 ranges")
    values = (timestamp_s, *sense, *ranges_m)
    if not math.isfinite(sum(values)):  # NaN and inf survive a sum (inf - inf is NaN)
        raise ConfigError(f"non-finite value in a JSON physics frame: {values}")
    return (_FORMATS[n_rng] % values).encode("ascii")


__all__ = [
    "MAGIC_16",
    "MAGIC_32",
    "PACKET_16_BYTES",
    "PACKET_32_BYTES",
    "QUAD_X_SERVO_FOR_KERNEL",
    "RANGEFINDER_ORIENTATIONS",
    "MotorMap",
    "ServoPacket",
    "decode_servo_packet",
    "encode_sensors",
    "encode_servo_packet",
]
