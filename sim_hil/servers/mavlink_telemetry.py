"""MAVLink telemetry built from one ``VehicleSnapshot`` (ENU in, NED out) and its scheduler.

Every builder takes the pymavlink ``MAVLink`` object (only its ``*_encode`` methods are used),
the snapshot, and the telemetry context, and returns the messages to send. The scheduler keeps
one interval per message name on the *vehicle* clock, which SET_MESSAGE_INTERVAL and
REQUEST_DATA_STREAM change.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightstack.core.frames import enu_to_ned, quat_from_euler, yaw_enu_to_ned
from sim_hil.autopilot import AutopilotKind, LandedState, Mode, VehicleSnapshot
from sim_hil.servers import mavlink_codec as codec
from sim_hil.servers.mavlink_config import MavlinkServerConfig

Builder = Callable[[Any, VehicleSnapshot, "TelemetryContext"], list[Any]]

_LANDED = {
    LandedState.ON_GROUND: mavlink2.MAV_LANDED_STATE_ON_GROUND,
    LandedState.TAKING_OFF: mavlink2.MAV_LANDED_STATE_TAKEOFF,
    LandedState.IN_AIR: mavlink2.MAV_LANDED_STATE_IN_AIR,
    LandedState.LANDING: mavlink2.MAV_LANDED_STATE_LANDING,
}
_BATTERY_STATE = {
    "ok": mavlink2.MAV_BATTERY_CHARGE_STATE_OK,
    "low": mavlink2.MAV_BATTERY_CHARGE_STATE_LOW,
    "critical": mavlink2.MAV_BATTERY_CHARGE_STATE_CRITICAL,
}
# (DISTANCE_SENSOR id, MAV_SENSOR_ROTATION, MultiRangerReading attribute)
BEAMS: tuple[tuple[int, int, str], ...] = (
    (0, mavlink2.MAV_SENSOR_ROTATION_NONE, "front_m"),
    (1, mavlink2.MAV_SENSOR_ROTATION_YAW_270, "left_m"),
    (2, mavlink2.MAV_SENSOR_ROTATION_YAW_180, "back_m"),
    (3, mavlink2.MAV_SENSOR_ROTATION_YAW_90, "right_m"),
    (4, mavlink2.MAV_SENSOR_ROTATION_PITCH_90, "up_m"),
)
ZRANGE_SENSOR_ID = 5
_S = mavlink2
_SENSORS_ALWAYS = (
    _S.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | _S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | _S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | _S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | _S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | _S.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | _S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | _S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | _S.MAV_SYS_STATUS_AHRS
)


@dataclass
class TelemetryContext:
    """Per-endpoint state the builders read: identity, geodetic origin, unix-time offset."""

    config: MavlinkServerConfig
    kind: AutopilotKind
    origin: codec.GeoOrigin
    unix_offset_us: int = 0  # 0 = no wall-clock time known yet (SYSTEM_TIME from a GCS sets it)


def boot_ms(snap: VehicleSnapshot) -> int:
    """The vehicle clock as MAVLink ``time_boot_ms`` (uint32)."""
    return int(max(snap.time_s, 0.0) * 1000.0) & 0xFFFFFFFF


def custom_mode(kind: AutopilotKind, mode: Mode) -> int:
    """HEARTBEAT ``custom_mode`` for the endpoint's autopilot flavour."""
    if kind is AutopilotKind.PX4:
        return codec.px4_custom_mode(mode)
    return codec.arducopter_custom_mode(mode)


def base_mode(snap: VehicleSnapshot) -> int:
    """HEARTBEAT ``base_mode`` flags as ArduCopter sets them."""
    flags: int = (
        _S.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | _S.MAV_MODE_FLAG_STABILIZE_ENABLED
        | _S.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    )
    if snap.mode not in (Mode.STABILIZE,):
        flags |= _S.MAV_MODE_FLAG_GUIDED_ENABLED
    if snap.armed:
        flags |= _S.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def heartbeat(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """HEARTBEAT: quadrotor, ArduPilot or PX4 autopilot, base and custom mode, state."""
    autopilot = (
        _S.MAV_AUTOPILOT_PX4 if ctx.kind is AutopilotKind.PX4 else _S.MAV_AUTOPILOT_ARDUPILOTMEGA
    )
    if snap.crashed:
        state = _S.MAV_STATE_EMERGENCY
    elif snap.battery_level == "critical":
        state = _S.MAV_STATE_CRITICAL
    else:
        state = _S.MAV_STATE_ACTIVE if snap.armed else _S.MAV_STATE_STANDBY
    return [
        mav.heartbeat_encode(
            _S.MAV_TYPE_QUADROTOR,
            autopilot,
            base_mode(snap),
            custom_mode(ctx.kind, snap.mode),
            state,
        )
    ]


def sensor_bits(snap: VehicleSnapshot) -> tuple[int, int, int]:
    """SYS_STATUS (present, enabled, health); PREARM_CHECK health says the vehicle can arm."""
    present = (
        _SENSORS_ALWAYS | _S.MAV_SYS_STATUS_SENSOR_VISION_POSITION | _S.MAV_SYS_STATUS_PREARM_CHECK
    )
    present |= _S.MAV_SYS_STATUS_SENSOR_BATTERY | _S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    if snap.ranges is not None or snap.zrange_m is not None:
        present |= _S.MAV_SYS_STATUS_SENSOR_LASER_POSITION
    enabled = present if snap.armed else present & ~_S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    health = present & ~(
        _S.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        | _S.MAV_SYS_STATUS_PREARM_CHECK
        | _S.MAV_SYS_STATUS_SENSOR_BATTERY
    )
    if snap.position_valid:
        health |= _S.MAV_SYS_STATUS_SENSOR_VISION_POSITION
    if snap.can_arm:
        health |= _S.MAV_SYS_STATUS_PREARM_CHECK
    if snap.battery_level == "ok":
        health |= _S.MAV_SYS_STATUS_SENSOR_BATTERY
    # ArduPilot reports the geofence healthy (not breached) even without a fence.
    return present, enabled, health | _S.MAV_SYS_STATUS_GEOFENCE


def sys_status(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """SYS_STATUS: sensor bits, battery voltage (mV), current (cA) and remaining (%)."""
    present, enabled, health = sensor_bits(snap)
    voltage_mv = _clamp_int(snap.battery_voltage_v * 1000.0, 0, 65534)
    current_ca = _clamp_int(snap.battery_current_a * 100.0, -1, 32767)
    remaining = _clamp_int(snap.battery_remaining_pct, 0, 100)
    return [
        mav.sys_status_encode(
            present, enabled, health, 100, voltage_mv, current_ca, remaining, 0, 0, 0, 0, 0, 0
        )
    ]


def battery_status(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """BATTERY_STATUS of the single LiPo pack."""
    cells = [_clamp_int(snap.battery_voltage_v * 1000.0, 0, 65534)] + [65535] * 9
    return [
        mav.battery_status_encode(
            0,
            _S.MAV_BATTERY_FUNCTION_ALL,
            _S.MAV_BATTERY_TYPE_LIPO,
            32767,
            cells,
            _clamp_int(snap.battery_current_a * 100.0, -1, 32767),
            -1,
            -1,
            _clamp_int(snap.battery_remaining_pct, 0, 100),
            0,
            _BATTERY_STATE.get(snap.battery_level, _S.MAV_BATTERY_CHARGE_STATE_UNDEFINED),
        )
    ]


def _frd_attitude(snap: VehicleSnapshot) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of the FRD body in NED; ENU/FLU pitch is positive nose-down."""
    return snap.pose.roll, -snap.pose.pitch, yaw_enu_to_ned(snap.pose.yaw)


def _frd_rates(snap: VehicleSnapshot) -> tuple[float, float, float]:
    p, q, r = snap.angular_rate_rad_s
    return p, -q, -r


def attitude(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """ATTITUDE: FRD Euler angles and body rates, rad and rad/s."""
    roll, pitch, yaw = _frd_attitude(snap)
    return [mav.attitude_encode(boot_ms(snap), roll, pitch, yaw, *_frd_rates(snap))]


def local_position_ned(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """LOCAL_POSITION_NED relative to the local origin, m and m/s."""
    pos = enu_to_ned(snap.pose.x, snap.pose.y, snap.pose.z)
    vel = enu_to_ned(snap.twist.vx, snap.twist.vy, snap.twist.vz)
    return [mav.local_position_ned_encode(boot_ms(snap), *pos, *vel)]


def _rotate_ned_to_body(
    v: tuple[float, float, float], rpy: tuple[float, float, float]
) -> list[float]:
    """Express an NED vector in the FRD body frame (ZYX Euler angles)."""
    roll, pitch, yaw = rpy
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rot = (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )
    return [sum(rot[i][j] * v[i] for i in range(3)) for j in range(3)]


def odometry(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """ODOMETRY: pose in LOCAL_NED, velocity in BODY_FRD, covariances unknown (NaN)."""
    rpy = _frd_attitude(snap)
    qx, qy, qz, qw = quat_from_euler(*rpy)
    pos = enu_to_ned(snap.pose.x, snap.pose.y, snap.pose.z)
    vel = _rotate_ned_to_body(enu_to_ned(snap.twist.vx, snap.twist.vy, snap.twist.vz), rpy)
    unknown = [math.nan] + [0.0] * 20
    return [
        mav.odometry_encode(
            int(max(snap.time_s, 0.0) * 1e6),
            _S.MAV_FRAME_LOCAL_NED,
            _S.MAV_FRAME_BODY_FRD,
            *pos,
            [qw, qx, qy, qz],
            *vel,
            *_frd_rates(snap),
            unknown,
            unknown,
            0,
            _S.MAV_ESTIMATOR_TYPE_MOCAP,
            100 if snap.position_valid else 0,
        )
    ]


def global_position_int(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """GLOBAL_POSITION_INT from the local pose and the geodetic origin; relative to home."""
    lat, lon, alt = ctx.origin.to_global(snap.pose.x, snap.pose.y, snap.pose.z)
    relative_mm = round((snap.pose.z - snap.home_enu[2]) * 1000.0)
    vn, ve, vd = codec.ned_velocity_cm_s(snap.twist.vx, snap.twist.vy, snap.twist.vz)
    hdg = codec.heading_cdeg(snap.pose.yaw)
    return [
        mav.global_position_int_encode(boot_ms(snap), lat, lon, alt, relative_mm, vn, ve, vd, hdg)
    ]


def vfr_hud(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """VFR_HUD: ground speed, heading (deg), throttle (%), altitude AMSL and climb rate."""
    ground = math.hypot(snap.twist.vx, snap.twist.vy)
    heading = codec.heading_cdeg(snap.pose.yaw) // 100
    throttle = 50 if snap.armed and snap.landed_state is not LandedState.ON_GROUND else 0
    alt = ctx.origin.alt_m + snap.pose.z
    return [mav.vfr_hud_encode(ground, ground, heading, throttle, alt, snap.twist.vz)]


def extended_sys_state(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """EXTENDED_SYS_STATE: landed state."""
    return [mav.extended_sys_state_encode(_S.MAV_VTOL_STATE_UNDEFINED, _LANDED[snap.landed_state])]


def _cm(value_m: float) -> int:
    return _clamp_int(value_m * 100.0, 0, 65534)


def distance_sensors(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """One DISTANCE_SENSOR per beam; a beam with no return reports max_distance + 1 cm."""
    cfg = ctx.config
    t_ms = boot_ms(snap)
    out = []
    lo, hi = _cm(cfg.range_min_m), _cm(cfg.range_max_m)
    if snap.ranges is not None:
        for sensor_id, rotation, attr in BEAMS:
            value = getattr(snap.ranges, attr)
            current = hi + 1 if value is None or not math.isfinite(value) else _cm(value)
            out.append(
                mav.distance_sensor_encode(
                    t_ms, lo, hi, current, _S.MAV_DISTANCE_SENSOR_LASER, sensor_id, rotation, 0
                )
            )
    if snap.zrange_m is not None:
        zhi = _cm(cfg.zrange_max_m)
        z = snap.zrange_m
        current = zhi + 1 if not math.isfinite(z) else _cm(z)
        out.append(
            mav.distance_sensor_encode(
                t_ms,
                lo,
                zhi,
                current,
                _S.MAV_DISTANCE_SENSOR_LASER,
                ZRANGE_SENSOR_ID,
                _S.MAV_SENSOR_ROTATION_PITCH_270,
                0,
            )
        )
    return out


def system_time(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """SYSTEM_TIME: unix time (0 until a GCS told us) and the vehicle clock."""
    unix_us = ctx.unix_offset_us + int(snap.time_s * 1e6) if ctx.unix_offset_us else 0
    return [mav.system_time_encode(unix_us, boot_ms(snap))]


def home_position(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """HOME_POSITION: the home's geodetic position and its local NED coordinates."""
    hx, hy, hz = snap.home_enu
    lat, lon, alt = ctx.origin.to_global(hx, hy, hz)
    n, e, d = enu_to_ned(hx, hy, hz)
    return [
        mav.home_position_encode(
            lat, lon, alt, n, e, d, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(snap.time_s * 1e6)
        )
    ]


def gps_global_origin(mav: Any, snap: VehicleSnapshot, ctx: TelemetryContext) -> list[Any]:
    """GPS_GLOBAL_ORIGIN: the geodetic point of the local origin."""
    lat, lon, alt = ctx.origin.to_global(0.0, 0.0, 0.0)
    return [mav.gps_global_origin_encode(lat, lon, alt, int(snap.time_s * 1e6))]


def _clamp_int(value: float, lo: int, hi: int) -> int:
    if not math.isfinite(value):
        return lo
    return max(lo, min(hi, round(value)))


BUILDERS: dict[str, Builder] = {
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": sys_status,
    "BATTERY_STATUS": battery_status,
    "ATTITUDE": attitude,
    "LOCAL_POSITION_NED": local_position_ned,
    "ODOMETRY": odometry,
    "GLOBAL_POSITION_INT": global_position_int,
    "VFR_HUD": vfr_hud,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "DISTANCE_SENSOR": distance_sensors,
    "SYSTEM_TIME": system_time,
    "HOME_POSITION": home_position,
    "GPS_GLOBAL_ORIGIN": gps_global_origin,
}


def builder_for_id(msg_id: int) -> tuple[str, Builder] | None:
    """The builder of a MAVLink message id, None when we cannot produce that message."""
    cls = mavlink2.mavlink_map.get(msg_id)
    if cls is None:
        return None
    name = str(cls.msgname)
    builder = BUILDERS.get(name)
    return None if builder is None else (name, builder)


@dataclass
class StreamScheduler:
    """Message intervals on the vehicle clock; ``due(now_s)`` yields the names to send now.

    ``scale`` multiplies every rate, the defaults and those asked for alike (a load test's
    telemetry flood: ``python -m sim_hil serve --telemetry-scale``).
    """

    defaults_hz: dict[str, float]
    scale: float = 1.0
    intervals_s: dict[str, float] = field(default_factory=dict)
    next_s: dict[str, float] = field(default_factory=dict)
    earliest_s: float = 0.0

    def __post_init__(self) -> None:
        """Start with the default rates."""
        for name, rate in self.defaults_hz.items():
            self.set_rate(name, rate)

    def set_rate(self, name: str, rate_hz: float) -> None:
        """Stream ``name`` at ``rate_hz`` (0 stops it)."""
        if rate_hz <= 0.0:
            self.intervals_s.pop(name, None)
            self.next_s.pop(name, None)
            return
        self.intervals_s[name] = 1.0 / (rate_hz * self.scale)
        self.next_s.setdefault(name, 0.0)
        self.earliest_s = 0.0

    def set_interval_us(self, name: str, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL semantics: -1 disables, 0 restores the default, else the period."""
        if interval_us < 0:
            self.set_rate(name, 0.0)
        elif interval_us == 0:
            self.set_rate(name, self.defaults_hz.get(name, 0.0))
        else:
            self.set_rate(name, 1e6 / interval_us)

    def due(self, now_s: float) -> list[str]:
        """Names whose next send time has come; reschedules them without bursts."""
        if now_s + 1e-9 < self.earliest_s:
            return []
        out = []
        for name, interval in self.intervals_s.items():
            due_at = self.next_s.get(name, 0.0)
            if now_s + 1e-9 >= due_at:
                out.append(name)
                nxt = due_at + interval
                self.next_s[name] = nxt if nxt > now_s else now_s + interval
        self.earliest_s = min(self.next_s.values(), default=math.inf)
        return out
