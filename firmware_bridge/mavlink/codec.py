"""Pure MAVLink conversions: modes, setpoints, poses, rangefinder beams (no I/O).

All NED/FRD <-> ENU/FLU conversions of the MAVLink bridge go through
``flightstack.core.frames`` from here. MAVLink's local frame is NED (north, east, down) with
FRD body axes; ours is ENU with FLU body axes.

Flight modes: ArduCopter puts its mode number in HEARTBEAT ``custom_mode``; PX4 packs
``main_mode << 16 | sub_mode << 24``. Commands set modes with MAV_CMD_DO_SET_MODE
(param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = ArduPilot mode or PX4 main mode,
param3 = PX4 sub mode).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightstack.core.frames import (
    enu_to_ned,
    euler_enu_to_ned,
    euler_ned_to_enu,
    ned_to_enu,
    quat_from_euler,
    wrap_angle,
)
from flightstack.core.types import Pose, Setpoint, SetpointKind, Twist
from flightstack.transport.vehicle import FlightPhase

M = mavlink2

ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ACRO": 1,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "CIRCLE": 7,
    "LAND": 9,
    "DRIFT": 11,
    "SPORT": 13,
    "POSHOLD": 16,
    "BRAKE": 17,
    "SMART_RTL": 21,
}
PX4_MAIN_MODES: dict[int, str] = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
}
PX4_AUTO_SUB_MODES: dict[int, str] = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
}

# SET_POSITION_TARGET_LOCAL_NED type_mask bits (POSITION_TARGET_TYPEMASK_*).
_IGNORE_POS = 1 | 2 | 4
_IGNORE_VEL = 8 | 16 | 32
_IGNORE_ACC = 64 | 128 | 256
_IGNORE_YAW = 1024
_IGNORE_YAW_RATE = 2048
POSITION_TYPE_MASK = _IGNORE_ACC | _IGNORE_YAW_RATE
VELOCITY_TYPE_MASK = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW

_NOT_VEHICLES = frozenset(
    {
        M.MAV_TYPE_GCS,
        M.MAV_TYPE_ONBOARD_CONTROLLER,
        M.MAV_TYPE_GIMBAL,
        M.MAV_TYPE_ADSB,
        M.MAV_TYPE_CAMERA,
    }
)


class Flavour(enum.Enum):
    """Which autopilot family the vehicle runs."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


OFFBOARD_MODE = {Flavour.ARDUPILOT: "GUIDED", Flavour.PX4: "OFFBOARD"}
HOLD_MODE = {Flavour.ARDUPILOT: "LOITER", Flavour.PX4: "AUTO.LOITER"}


def flavour_of(autopilot: int) -> Flavour | None:
    """Autopilot family from HEARTBEAT ``autopilot`` (None: neither ArduPilot nor PX4)."""
    if autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return Flavour.ARDUPILOT
    if autopilot == M.MAV_AUTOPILOT_PX4:
        return Flavour.PX4
    return None


def is_vehicle_heartbeat(mav_type: int, autopilot: int) -> bool:
    """True for an autopilot's HEARTBEAT (not a GCS, companion, gimbal or camera)."""
    return autopilot != M.MAV_AUTOPILOT_INVALID and mav_type not in _NOT_VEHICLES


def mode_name(flavour: Flavour, custom_mode: int) -> str:
    """Human-readable mode name of a HEARTBEAT ``custom_mode``."""
    if flavour is Flavour.ARDUPILOT:
        for name, number in ARDUCOPTER_MODES.items():
            if number == custom_mode:
                return name
        return f"MODE_{custom_mode}"
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    main_name = PX4_MAIN_MODES.get(main, f"MAIN_{main}")
    if main == 4:
        return f"AUTO.{PX4_AUTO_SUB_MODES.get(sub, f'SUB_{sub}')}"
    return main_name


def mode_numbers(flavour: Flavour, name: str) -> tuple[int, int]:
    """DO_SET_MODE (param2, param3) for a mode name.

    Raises:
        KeyError: The flavour has no such mode.
    """
    if flavour is Flavour.ARDUPILOT:
        return ARDUCOPTER_MODES[name], 0
    main_name, _, sub_name = name.partition(".")
    main = next(k for k, v in PX4_MAIN_MODES.items() if v == main_name)
    sub = next(k for k, v in PX4_AUTO_SUB_MODES.items() if v == sub_name) if sub_name else 0
    return main, sub


@dataclass(frozen=True, slots=True)
class PositionTarget:
    """The fields of SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED), SI units, NED."""

    type_mask: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    yaw: float
    yaw_rate: float
    frame: int = M.MAV_FRAME_LOCAL_NED


def setpoint_to_target(sp: Setpoint) -> PositionTarget:
    """Our ENU setpoint as a NED position target.

    A position setpoint sends position, velocity feed-forward and yaw. A velocity setpoint
    sends horizontal velocity with zero vertical velocity (ArduPilot does not mix velocity
    with a position z) and the yaw rate.
    """
    n, e, d = enu_to_ned(sp.x, sp.y, sp.z)
    vn, ve, vd = enu_to_ned(sp.vx, sp.vy, sp.vz)
    _, _, yaw_ned = euler_enu_to_ned(0.0, 0.0, sp.yaw)
    yaw_rate_ned = -sp.yaw_rate  # CCW-positive about up == CW-positive about down
    if sp.kind is SetpointKind.VELOCITY:
        return PositionTarget(VELOCITY_TYPE_MASK, n, e, d, vn, ve, 0.0, 0.0, yaw_rate_ned)
    return PositionTarget(POSITION_TYPE_MASK, n, e, d, vn, ve, vd, yaw_ned, 0.0)


def pose_from_ned(
    pos_ned: tuple[float, float, float], att_frd: tuple[float, float, float], t_s: float
) -> Pose:
    """ENU pose from a NED position and FRD Euler angles (roll, pitch, yaw), m and rad."""
    x, y, z = ned_to_enu(*pos_ned)
    roll, pitch, yaw = euler_ned_to_enu(*att_frd)
    return Pose(x, y, z, yaw, roll, pitch, t_s)


def twist_from_ned(vel_ned: tuple[float, float, float], yawspeed_ned: float, t_s: float) -> Twist:
    """ENU velocity from a NED velocity and the NED yaw rate (CW positive), m/s and rad/s."""
    vx, vy, vz = ned_to_enu(*vel_ned)
    return Twist(vx, vy, vz, -yawspeed_ned, t_s)


def beam_angle_rad(orientation: int) -> float | None:
    """FLU body angle of a DISTANCE_SENSOR orientation; None for up, down or other rotations.

    MAV_SENSOR_ROTATION_YAW_k45 (0..7) turns the beam clockwise seen from above (FRD yaw);
    FLU angles are counter-clockwise, so the sign flips.
    """
    if 0 <= orientation <= 7:
        return wrap_angle(-orientation * math.pi / 4.0)
    return None


def is_downward(orientation: int) -> bool:
    """True for a downward rangefinder (MAV_SENSOR_ROTATION_PITCH_270)."""
    return orientation == int(M.MAV_SENSOR_ROTATION_PITCH_270)


def beam_reading_m(current_cm: int, min_cm: int, max_cm: int) -> float:
    """Distance of a DISTANCE_SENSOR reading, m: inf above max (no return), nan below min."""
    if current_cm > max_cm:
        return math.inf
    if current_cm < min_cm:
        return math.nan
    return current_cm / 100.0


def landed_phase(landed_state: int) -> FlightPhase:
    """FlightPhase of EXTENDED_SYS_STATE ``landed_state`` (MAV_LANDED_STATE)."""
    return {
        M.MAV_LANDED_STATE_ON_GROUND: FlightPhase.ON_GROUND,
        M.MAV_LANDED_STATE_IN_AIR: FlightPhase.IN_AIR,
        M.MAV_LANDED_STATE_TAKEOFF: FlightPhase.TAKING_OFF,
        M.MAV_LANDED_STATE_LANDING: FlightPhase.LANDING,
    }.get(landed_state, FlightPhase.UNKNOWN)


def mocap_fields(pose: Pose) -> tuple[list[float], float, float, float]:
    """ATT_POS_MOCAP ``q`` (w, x, y, z; NED/FRD) and NED position of an ENU pose."""
    roll, pitch, yaw = euler_enu_to_ned(pose.roll, pose.pitch, pose.yaw)
    qx, qy, qz, qw = quat_from_euler(roll, pitch, yaw)
    n, e, d = enu_to_ned(pose.x, pose.y, pose.z)
    return [qw, qx, qy, qz], n, e, d


def vision_fields(pose: Pose) -> tuple[float, float, float, float, float, float]:
    """VISION_POSITION_ESTIMATE (x, y, z, roll, pitch, yaw), NED/FRD, of an ENU pose."""
    n, e, d = enu_to_ned(pose.x, pose.y, pose.z)
    roll, pitch, yaw = euler_enu_to_ned(pose.roll, pose.pitch, pose.yaw)
    return n, e, d, roll, pitch, yaw


def result_name(result: int) -> str:
    """MAV_RESULT name, e.g. ``MAV_RESULT_DENIED``."""
    entry = M.enums["MAV_RESULT"].get(result)
    return str(entry.name) if entry is not None else f"MAV_RESULT_{result}"


def command_name(command: int) -> str:
    """MAV_CMD name, e.g. ``MAV_CMD_COMPONENT_ARM_DISARM``."""
    entry = M.enums["MAV_CMD"].get(command)
    return str(entry.name) if entry is not None else f"MAV_CMD_{command}"


def message_id(name: str) -> int:
    """MAVLink message id of a message name.

    Raises:
        KeyError: Unknown message.
    """
    return int(getattr(M, f"MAVLINK_MSG_ID_{name}"))


def ekf_has_position(flags: int) -> bool:
    """True when EKF_STATUS_REPORT flags say a horizontal position is available."""
    horizontal = M.EKF_POS_HORIZ_REL | M.EKF_POS_HORIZ_ABS
    return bool(flags & horizontal) and not flags & M.EKF_UNINITIALIZED
