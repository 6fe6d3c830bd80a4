"""Frame and angle conventions: the one place ENU <-> NED and quaternion helpers live.

Inside flightstack everything is ENU (x east, y north, z up) and FLU body axes; NED/FRD
appear only at MAVLink bridges and servers, which call these helpers. Quaternions are
scalar-last ``(x, y, z, w)``, scipy's order.
"""

from __future__ import annotations

import math


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def enu_to_ned(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Convert an ENU vector (east, north, up) to NED (north, east, down)."""
    return (y, x, -z)


def ned_to_enu(n: float, e: float, d: float) -> tuple[float, float, float]:
    """Convert a NED vector (north, east, down) to ENU (east, north, up)."""
    return (e, n, -d)


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """ENU yaw (CCW from east) to NED yaw (CW from north), wrapped to [-pi, pi)."""
    return wrap_angle(math.pi / 2.0 - yaw_enu_rad)


def yaw_ned_to_enu(yaw_ned_rad: float) -> float:
    """NED yaw (CW from north) to ENU yaw (CCW from east), wrapped to [-pi, pi)."""
    return wrap_angle(math.pi / 2.0 - yaw_ned_rad)


def quat_from_euler(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Scalar-last quaternion (x, y, z, w) from intrinsic Z-Y-X (yaw, pitch, roll) angles, rad."""
    cr, sr = math.cos(roll / 2.0), math.sin(roll / 2.0)
    cp, sp = math.cos(pitch / 2.0), math.sin(pitch / 2.0)
    cy, sy = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def euler_from_quat(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw), rad, from a scalar-last quaternion (Z-Y-X convention)."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(sinp)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_enu_to_ned(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """ENU/FLU Z-Y-X Euler angles (rad) to NED/FRD ones: roll kept, pitch negated, yaw mirrored.

    Exact for every attitude (the two frames differ by fixed axis swaps on both sides).
    """
    return (roll, -pitch, yaw_enu_to_ned(yaw))


def euler_ned_to_enu(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """NED/FRD Z-Y-X Euler angles (rad) to ENU/FLU ones (inverse of ``euler_enu_to_ned``)."""
    return (roll, -pitch, yaw_ned_to_enu(yaw))
