"""Pure conversions between MAVLink fields and the emulator's ENU world (no I/O, no pymavlink).

Owns the flight-mode numbers (ArduCopter's real custom modes; PX4's main/sub mode packed into
bits 16-23/24-31 of ``custom_mode``), the SET_POSITION_TARGET_LOCAL_NED ``type_mask`` and
``coordinate_frame`` semantics (as ArduCopter implements them), and the flat-earth geodesy
that turns the local ENU position into GLOBAL_POSITION_INT latitude/longitude. NED appears only
here and in the other MAVLink server modules; every NED <-> ENU step goes through
``flightstack.core.frames``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from flightstack.core.errors import InvalidInput
from flightstack.core.frames import enu_to_ned, ned_to_enu, yaw_enu_to_ned, yaw_ned_to_enu
from sim_hil.autopilot import Mode

EARTH_RADIUS_M = 6_378_137.0

# ArduCopter flight-mode numbers (ArduCopter/mode.h).
ARDUCOPTER_MODE_NUMBERS: dict[Mode, int] = {
    Mode.STABILIZE: 0,
    Mode.GUIDED: 4,
    Mode.LOITER: 5,
    Mode.RTL: 6,
    Mode.LAND: 9,
    Mode.POSCTL: 16,  # POSHOLD
    Mode.OFFBOARD: 4,  # a PX4 name shown as GUIDED on an ArduCopter link
    Mode.HOLD: 5,  # shown as LOITER
}
_ARDUCOPTER_BY_NUMBER: dict[int, Mode] = {
    0: Mode.STABILIZE,
    4: Mode.GUIDED,
    5: Mode.LOITER,
    6: Mode.RTL,
    9: Mode.LAND,
    16: Mode.POSCTL,
}

# PX4 (main mode, sub mode) from px4_custom_mode.h.
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_STABILIZED = 7
PX4_SUB_AUTO_TAKEOFF = 2
PX4_SUB_AUTO_LOITER = 3
PX4_SUB_AUTO_RTL = 5
PX4_SUB_AUTO_LAND = 6
PX4_MODE_NUMBERS: dict[Mode, tuple[int, int]] = {
    Mode.STABILIZE: (PX4_MAIN_STABILIZED, 0),
    Mode.POSCTL: (PX4_MAIN_POSCTL, 0),
    Mode.OFFBOARD: (PX4_MAIN_OFFBOARD, 0),
    Mode.GUIDED: (PX4_MAIN_OFFBOARD, 0),
    Mode.HOLD: (PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER),
    Mode.LOITER: (PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER),
    Mode.RTL: (PX4_MAIN_AUTO, PX4_SUB_AUTO_RTL),
    Mode.LAND: (PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND),
}

# SET_POSITION_TARGET_*: POSITION_TARGET_TYPEMASK bits.
MASK_POS = 0b111
MASK_VEL = 0b111 << 3
MASK_ACC = 0b111 << 6
MASK_FORCE = 1 << 9
MASK_YAW = 1 << 10
MASK_YAW_RATE = 1 << 11

FRAME_LOCAL_NED = 1
FRAME_LOCAL_OFFSET_NED = 7
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 9
_SUPPORTED_FRAMES = frozenset(
    {FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED}
)

MAX_ABS_POSITION_M = 10_000.0
MAX_ABS_VELOCITY_M_S = 100.0


def arducopter_custom_mode(mode: Mode) -> int:
    """ArduCopter ``custom_mode`` number of a vehicle mode."""
    return ARDUCOPTER_MODE_NUMBERS[mode]


def arducopter_mode_from_number(number: int) -> Mode | None:
    """Vehicle mode of an ArduCopter mode number, None if we do not emulate it."""
    return _ARDUCOPTER_BY_NUMBER.get(number)


def px4_custom_mode(mode: Mode) -> int:
    """PX4 ``custom_mode``: main mode in bits 16-23, sub mode in bits 24-31."""
    main, sub = PX4_MODE_NUMBERS[mode]
    return (main << 16) | (sub << 24)


def px4_mode_from_numbers(main: int, sub: int) -> Mode | None:
    """Vehicle mode of a PX4 (main, sub) pair, None if we do not emulate it."""
    if main == PX4_MAIN_AUTO:
        return {
            PX4_SUB_AUTO_LOITER: Mode.HOLD,
            PX4_SUB_AUTO_RTL: Mode.RTL,
            PX4_SUB_AUTO_LAND: Mode.LAND,
        }.get(sub)
    return {
        PX4_MAIN_POSCTL: Mode.POSCTL,
        PX4_MAIN_OFFBOARD: Mode.OFFBOARD,
        PX4_MAIN_STABILIZED: Mode.STABILIZE,
    }.get(main)


def px4_mode_from_custom(custom_mode: int) -> Mode | None:
    """Vehicle mode of a packed PX4 ``custom_mode`` (HEARTBEAT / SET_MODE encoding)."""
    return px4_mode_from_numbers((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


@dataclass(frozen=True, slots=True)
class PositionTarget:
    """A decoded SET_POSITION_TARGET_LOCAL_NED, converted to the ENU world frame.

    Attributes:
        position_enu: Target position (x east, y north, z up), m, or None when ignored.
        velocity_enu: Target or feed-forward velocity, m/s, or None when ignored.
        yaw_rad: ENU yaw target, rad, or None when ignored.
        yaw_rate_rad_s: ENU yaw rate (counter-clockwise positive), rad/s, or None.
    """

    position_enu: tuple[float, float, float] | None
    velocity_enu: tuple[float, float, float] | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None


class TargetRejectedError(InvalidInput):
    """A position target that the emulated autopilot refuses; the message says why."""


def _body_to_ned(fwd: float, right: float, yaw_ned_rad: float) -> tuple[float, float]:
    """Rotate a heading-frame (forward, right) vector into (north, east)."""
    c, s = math.cos(yaw_ned_rad), math.sin(yaw_ned_rad)
    return fwd * c - right * s, fwd * s + right * c


def _check_finite(values: Sequence[float], limit: float, what: str) -> None:
    for value in values:
        if not math.isfinite(value):
            raise TargetRejectedError(f"{what} is not finite")
        if abs(value) > limit:
            raise TargetRejectedError(f"{what} out of range")


def decode_position_target(
    type_mask: int,
    frame: int,
    pos_ned: tuple[float, float, float],
    vel_ned: tuple[float, float, float],
    yaw_ned_rad: float,
    yaw_rate_ned_rad_s: float,
    current_enu: tuple[float, float, float, float],
) -> PositionTarget:
    """Interpret SET_POSITION_TARGET_LOCAL_NED the way ArduCopter's GUIDED mode does.

    Args:
        type_mask: POSITION_TARGET_TYPEMASK bits (1 = ignore that field).
        frame: MAV_FRAME of the message (LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED).
        pos_ned: (x, y, z) position, m, NED (or an offset for the offset/body frames).
        vel_ned: (vx, vy, vz) velocity, m/s, NED (heading frame for the body frames).
        yaw_ned_rad: Yaw target, rad, clockwise from north.
        yaw_rate_ned_rad_s: Yaw rate, rad/s, clockwise positive.
        current_enu: The vehicle's (x, y, z, yaw) now, ENU, used by the offset frames.

    Returns:
        The target in ENU.

    Raises:
        TargetRejectedError: Unsupported frame, partial position/velocity masks, acceleration or
            force targets, or non-finite / out-of-range values.
    """
    if frame not in _SUPPORTED_FRAMES:
        raise TargetRejectedError(f"unsupported frame {frame}")
    use_pos, use_vel = _group_used(type_mask, MASK_POS), _group_used(type_mask, MASK_VEL)
    if not use_pos and not use_vel:
        raise TargetRejectedError("acceleration/force targets are not supported")
    body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
    heading_ned = yaw_enu_to_ned(current_enu[3])
    position = _target_position(pos_ned, frame, body, heading_ned, current_enu) if use_pos else None
    velocity = _target_velocity(vel_ned, body, heading_ned) if use_vel else None
    yaw = yaw_rate = None
    if not type_mask & MASK_YAW:
        _check_finite((yaw_ned_rad,), 4.0 * math.pi, "yaw")
        yaw = yaw_ned_to_enu(yaw_ned_rad)
    if not type_mask & MASK_YAW_RATE:
        _check_finite((yaw_rate_ned_rad_s,), 20.0, "yaw rate")
        yaw_rate = -yaw_rate_ned_rad_s
    return PositionTarget(position, velocity, yaw, yaw_rate)


def _target_position(
    pos_ned: tuple[float, float, float],
    frame: int,
    body: bool,
    heading_ned: float,
    current_enu: tuple[float, float, float, float],
) -> tuple[float, float, float]:
    """ENU position of a target: absolute (LOCAL_NED) or an offset from the vehicle."""
    _check_finite(pos_ned, MAX_ABS_POSITION_M, "position")
    n, e, d = pos_ned
    if body:
        n, e = _body_to_ned(n, e, heading_ned)
    x, y, z = ned_to_enu(n, e, d)
    if frame != FRAME_LOCAL_NED:
        x, y, z = x + current_enu[0], y + current_enu[1], z + current_enu[2]
    return x, y, z


def _target_velocity(
    vel_ned: tuple[float, float, float], body: bool, heading_ned: float
) -> tuple[float, float, float]:
    """ENU velocity of a target; the body frames give it in the heading frame."""
    _check_finite(vel_ned, MAX_ABS_VELOCITY_M_S, "velocity")
    vn, ve, vd = vel_ned
    if body:
        vn, ve = _body_to_ned(vn, ve, heading_ned)
    return ned_to_enu(vn, ve, vd)


def _group_used(type_mask: int, group: int) -> bool:
    """True when all three bits of ``group`` are clear; raise on a partial mask."""
    bits = type_mask & group
    if bits == 0:
        return True
    if bits == group:
        return False
    raise TargetRejectedError("partial position/velocity type_mask")


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """The geodetic point that the local ENU origin sits at (EKF origin / GPS_GLOBAL_ORIGIN).

    Attributes:
        lat_deg: Latitude, degrees (WGS84).
        lon_deg: Longitude, degrees.
        alt_m: Altitude above mean sea level, m.
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def to_global(self, x_east_m: float, y_north_m: float, z_up_m: float) -> tuple[int, int, int]:
        """Local ENU position to (lat 1e-7 deg, lon 1e-7 deg, alt mm AMSL), flat earth."""
        lat = self.lat_deg + math.degrees(y_north_m / EARTH_RADIUS_M)
        cos_lat = max(math.cos(math.radians(self.lat_deg)), 1e-6)
        lon = self.lon_deg + math.degrees(x_east_m / (EARTH_RADIUS_M * cos_lat))
        return round(lat * 1e7), round(lon * 1e7), round((self.alt_m + z_up_m) * 1000.0)

    def to_local(self, lat_e7: int, lon_e7: int, alt_mm: int) -> tuple[float, float, float]:
        """Inverse of ``to_global``: (lat, lon, alt) in MAVLink units to local ENU, m."""
        north = math.radians(lat_e7 * 1e-7 - self.lat_deg) * EARTH_RADIUS_M
        cos_lat = max(math.cos(math.radians(self.lat_deg)), 1e-6)
        east = math.radians(lon_e7 * 1e-7 - self.lon_deg) * EARTH_RADIUS_M * cos_lat
        return east, north, alt_mm / 1000.0 - self.alt_m


def valid_lat_lon_e7(lat_e7: int, lon_e7: int) -> bool:
    """True when a (lat, lon) pair in 1e-7 degrees lies on the globe."""
    return abs(lat_e7) <= 900_000_000 and abs(lon_e7) <= 1_800_000_000


def heading_cdeg(yaw_enu_rad: float) -> int:
    """Compass heading (0..35999 cdeg, clockwise from north) of an ENU yaw."""
    return round(math.degrees(yaw_enu_to_ned(yaw_enu_rad)) * 100.0) % 36000


def ned_velocity_cm_s(vx: float, vy: float, vz: float) -> tuple[int, int, int]:
    """ENU velocity (m/s) to NED int16 cm/s, saturated."""
    n, e, d = enu_to_ned(vx, vy, vz)
    return _cm_s(n), _cm_s(e), _cm_s(d)


def _cm_s(value_m_s: float) -> int:
    return max(-32767, min(32767, round(value_m_s * 100.0)))


def yaw_ned_to_enu_deg(yaw_ned_deg: float) -> float:
    """A compass heading in degrees (clockwise from north) as an ENU yaw, rad."""
    return yaw_ned_to_enu(math.radians(yaw_ned_deg))


def external_pose_enu(
    pos_ned: tuple[float, float, float], yaw_ned_rad: float
) -> tuple[float, float, float, float]:
    """Mocap / vision pose (NED position, NED yaw) as ENU (x, y, z, yaw).

    Raises:
        TargetRejectedError: Non-finite or out-of-range values.
    """
    _check_finite(pos_ned, MAX_ABS_POSITION_M, "external position")
    _check_finite((yaw_ned_rad,), 4.0 * math.pi, "external yaw")
    x, y, z = ned_to_enu(*pos_ned)
    return x, y, z, yaw_ned_to_enu(yaw_ned_rad)


def yaw_from_quaternion_wxyz(q: Sequence[float]) -> float:
    """NED yaw, rad, of a MAVLink (w, x, y, z) attitude quaternion.

    Raises:
        TargetRejectedError: A non-finite or zero quaternion.
    """
    if len(q) != 4:
        raise TargetRejectedError("quaternion needs 4 components")
    w, x, y, z = (float(v) for v in q)
    _check_finite((w, x, y, z), 2.0, "quaternion")
    if w * w + x * x + y * y + z * z < 1e-6:
        raise TargetRejectedError("zero quaternion")
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
