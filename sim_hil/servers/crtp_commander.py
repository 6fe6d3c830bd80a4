"""CRTP setpoint ports decoded into autopilot calls.

Ports: commander (3), generic commander (7), high-level commander (8), localization (6) and
supervisor (9).

Units as the firmware's decoders (``crtp_commander_generic.c``, ``crtp_commander_high_level.c``,
``crtp_localization_service.c``, ``supervisor.c``): positions m, velocities m/s in the world
frame (hover: body frame), yaw degrees and yaw rate deg/s counter-clockwise for the generic
setpoints (the legacy types 1, 2 and 5 carry the yaw rate clockwise), radians for the
high-level commander. The world frame is the emulator's ENU frame.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from flightstack.core.errors import InvalidInput
from flightstack.core.frames import euler_from_quat
from sim_hil.autopilot import Autopilot, LandedState, VehicleSnapshot
from sim_hil.servers.common import count

MAX_POS_M = 1000.0
MAX_VEL_M_S = 20.0
MAX_YAW_RATE_DEG_S = 2000.0
EMERGENCY_WATCHDOG_S = 1.0

SP_STOP, SP_VEL_LEGACY, SP_ZDIST_LEGACY, SP_HOVER_LEGACY, SP_FULL_STATE = 0, 1, 2, 5, 6
SP_POSITION, SP_VEL_WORLD, SP_ZDIST, SP_HOVER = 7, 8, 9, 10
HL_GROUP_MASK, HL_TAKEOFF, HL_LAND, HL_STOP, HL_GO_TO = 0, 1, 2, 3, 4
HL_TAKEOFF_2, HL_LAND_2, HL_GO_TO_2 = 7, 8, 12
LOC_EMERGENCY_STOP, LOC_EMERGENCY_WATCHDOG, LOC_EXT_POSE = 3, 4, 8
SUP_GET_STATE, SUP_ARM, SUP_RECOVER, SUP_ESTOP, SUP_ESTOP_WATCHDOG = 0x0C, 0x01, 0x02, 0x03, 0x04


class BadSetpointError(InvalidInput):
    """A setpoint with a wrong length or non-finite / out-of-range values."""


def _unpack(fmt: str, data: bytes) -> tuple[float, ...]:
    if len(data) != struct.calcsize(fmt):
        raise BadSetpointError(f"{len(data)} bytes for {fmt}")
    values = struct.unpack(fmt, data)
    for v in values:
        if isinstance(v, float) and not math.isfinite(v):
            raise BadSetpointError("non-finite value")
    return values


def _limit(values: tuple[float, ...], limit: float) -> None:
    if any(abs(v) > limit for v in values):
        raise BadSetpointError("value out of range")


def decompress_quaternion(comp: int) -> tuple[float, float, float, float]:
    """The firmware's ``quatdecompress``: 32-bit smallest-three encoding to (x, y, z, w)."""
    mask = (1 << 9) - 1
    largest = comp >> 30
    q = [0.0, 0.0, 0.0, 0.0]
    total = 0.0
    for i in range(3, -1, -1):
        if i == largest:
            continue
        mag, negative = comp & mask, (comp >> 9) & 1
        comp >>= 10
        q[i] = (mag / mask) / math.sqrt(2.0) * (-1.0 if negative else 1.0)
        total += q[i] * q[i]
    q[largest] = math.sqrt(max(0.0, 1.0 - total))
    return q[0], q[1], q[2], q[3]


@dataclass
class CommanderState:
    """What the server remembers between packets."""

    group_mask: int = 0
    estop_deadline_s: float | None = None


class CrtpCommander:
    """Turns setpoint packets into autopilot calls.

    Args:
        autopilot: The emulated autopilot.
        stats: Server counters (``bad_setpoint``, ``unsupported``, ...).
    """

    def __init__(self, autopilot: Autopilot, stats: dict[str, int]) -> None:
        self._ap = autopilot
        self._stats = stats
        self.state = CommanderState()

    def check_watchdog(self, now_s: float) -> None:
        """Emergency-stop when an armed emergency-stop watchdog has not been fed in time."""
        deadline = self.state.estop_deadline_s
        if deadline is not None and now_s > deadline:
            self.state.estop_deadline_s = None
            self._ap.stop_motors()
            count(self._stats, "estop_watchdog")

    def legacy_rpyt(self, data: bytes, snap: VehicleSnapshot) -> None:
        """Port 3: roll, pitch, yaw rate, thrust; only the all-zero "motors off" is emulated."""
        thrust = _unpack("<fffH", data)[3]
        if thrust != 0:
            count(self._stats, "unsupported")
            return
        # cflib's close_link sends zeros; in the air, zero thrust means the motors stop.
        if snap.armed and snap.landed_state is not LandedState.ON_GROUND:
            self._ap.stop_motors()

    def generic(self, channel: int, data: bytes, snap: VehicleSnapshot) -> None:
        """Port 7: channel 0 setpoints, channel 1 meta commands (notify-setpoint-stop)."""
        if not data:
            raise BadSetpointError("empty")
        if channel == 1:
            if data[0] != 0:
                count(self._stats, "unsupported")
                return
            (_, remain_ms) = _unpack("<BI", data)
            self._ap.notify_setpoint_stop(int(remain_ms))
            return
        kind, body = data[0], data[1:]
        if kind == SP_STOP:
            self._ap.stop_motors()
        elif kind == SP_POSITION:
            x, y, z, yaw_deg = _unpack("<ffff", body)
            _limit((x, y, z), MAX_POS_M)
            self._ap.set_position_target(x, y, z, math.radians(yaw_deg))
        elif kind == SP_FULL_STATE:
            self._full_state(body)
        elif kind in (SP_VEL_WORLD, SP_VEL_LEGACY):
            vx, vy, vz, rate = _unpack("<ffff", body)
            self._velocity_world(vx, vy, vz, rate if kind == SP_VEL_WORLD else -rate)
        elif kind in (SP_HOVER, SP_HOVER_LEGACY, SP_ZDIST, SP_ZDIST_LEGACY):
            self._hover(kind, _unpack("<ffff", body), snap)
        else:
            count(self._stats, "unsupported")

    def _velocity_world(self, vx: float, vy: float, vz: float, rate_deg_s: float) -> None:
        _limit((vx, vy, vz), MAX_VEL_M_S)
        _limit((rate_deg_s,), MAX_YAW_RATE_DEG_S)
        self._ap.set_velocity_target(vx, vy, vz, math.radians(rate_deg_s))

    def _hover(self, kind: int, values: tuple[float, ...], snap: VehicleSnapshot) -> None:
        a, b, rate_deg_s, z = values
        if kind in (SP_HOVER_LEGACY, SP_ZDIST_LEGACY):
            rate_deg_s = -rate_deg_s
        # zdistance carries roll/pitch angles: emulated as hover without horizontal motion.
        vx_body, vy_body = (a, b) if kind in (SP_HOVER, SP_HOVER_LEGACY) else (0.0, 0.0)
        _limit((vx_body, vy_body), MAX_VEL_M_S)
        _limit((rate_deg_s,), MAX_YAW_RATE_DEG_S)
        _limit((z,), MAX_POS_M)
        c, s = math.cos(snap.pose.yaw), math.sin(snap.pose.yaw)
        self._ap.set_velocity_target(
            vx_body * c - vy_body * s,
            vx_body * s + vy_body * c,
            0.0,
            math.radians(rate_deg_s),
            hold_z_m=z,
        )

    def _full_state(self, body: bytes) -> None:
        v = _unpack("<hhhhhhhhhIhhh", body)
        x, y, z, vx, vy, vz = (float(i) / 1000.0 for i in v[:6])
        qx, qy, qz, qw = decompress_quaternion(int(v[9]))
        yaw = euler_from_quat(qx, qy, qz, qw)[2]
        self._ap.set_position_target(x, y, z, yaw, vx, vy, vz)

    def high_level(self, data: bytes) -> None:
        """Port 8: take-off, land, go-to (v1 and GO_TO_2), stop, group mask."""
        if not data:
            raise BadSetpointError("empty")
        cmd, body = data[0], data[1:]
        if cmd == HL_GROUP_MASK:
            (self.state.group_mask,) = (int(v) for v in _unpack("<B", body))
            return
        if not body or not self._in_group(body[0]):
            return
        if cmd == HL_STOP:
            self._ap.hl_stop()
        elif cmd in (HL_TAKEOFF_2, HL_LAND_2):
            _, height, yaw, use_current, duration = _unpack("<Bff?f", body)
            self._check_height_duration(height, duration)
            if cmd == HL_TAKEOFF_2:
                self._ap.takeoff(height, duration, None if use_current else yaw)
            else:
                self._ap.land(duration)
        elif cmd in (HL_TAKEOFF, HL_LAND):
            _, height, duration = _unpack("<Bff", body)
            self._check_height_duration(height, duration)
            if cmd == HL_TAKEOFF:
                self._ap.takeoff(height, duration, None)
            else:
                self._ap.land(duration)
        elif cmd in (HL_GO_TO, HL_GO_TO_2):
            self._go_to(cmd, body)
        else:
            count(self._stats, "unsupported")

    def _in_group(self, mask: int) -> bool:
        return mask == 0 or bool(mask & self.state.group_mask)

    @staticmethod
    def _check_height_duration(height: float, duration: float) -> None:
        if not 0.0 <= height <= 100.0 or not 0.0 < duration <= 600.0:
            raise BadSetpointError("height/duration out of range")

    def _go_to(self, cmd: int, body: bytes) -> None:
        if cmd == HL_GO_TO_2:
            _, relative, _linear, x, y, z, yaw, duration = _unpack("<BBBfffff", body)
        else:
            _, relative, x, y, z, yaw, duration = _unpack("<BBfffff", body)
        _limit((x, y, z), MAX_POS_M)
        self._check_height_duration(0.0, duration)
        self._ap.go_to(x, y, z, yaw, duration, relative=bool(relative))

    def localization(self, channel: int, data: bytes, now_s: float) -> None:
        """Port 6: external position (ch 0), external pose / emergency stop (ch 1)."""
        if channel == 0:
            x, y, z = _unpack("<fff", data)
            _limit((x, y, z), MAX_POS_M)
            self._ap.external_pose(x, y, z, None)
            return
        if channel != 1 or not data:
            count(self._stats, "unsupported")
            return
        kind = data[0]
        if kind == LOC_EXT_POSE:
            x, y, z, qx, qy, qz, qw = _unpack("<fffffff", data[1:])
            _limit((x, y, z), MAX_POS_M)
            if qx * qx + qy * qy + qz * qz + qw * qw < 1e-6:
                raise BadSetpointError("zero quaternion")
            self._ap.external_pose(x, y, z, euler_from_quat(qx, qy, qz, qw)[2])
        elif kind == LOC_EMERGENCY_STOP:
            self._ap.stop_motors()
        elif kind == LOC_EMERGENCY_WATCHDOG:
            self.state.estop_deadline_s = now_s + EMERGENCY_WATCHDOG_S
        else:
            count(self._stats, "unsupported")

    def supervisor(self, channel: int, data: bytes, info: int, now_s: float) -> bytes | None:
        """Port 9: state bitfield (ch 0), arm / recover / emergency stop (ch 1); the reply."""
        if not data:
            raise BadSetpointError("empty")
        cmd = data[0]
        if channel == 0 and cmd == SUP_GET_STATE:
            return struct.pack("<BH", 0x80 | cmd, info)
        if channel == 1 and cmd == SUP_ARM and len(data) >= 2:
            result = self._ap.arm() if data[1] else self._ap.disarm()
            armed = self._ap.snapshot().armed
            return bytes([0x80 | cmd, int(result.accepted), int(armed)])
        if channel == 1 and cmd == SUP_RECOVER:
            crashed = self._ap.snapshot().crashed
            return bytes([0x80 | cmd, int(not crashed), int(not crashed)])
        if channel == 1 and cmd == SUP_ESTOP:
            self._ap.stop_motors()
            return None
        if channel == 1 and cmd == SUP_ESTOP_WATCHDOG:
            self.state.estop_deadline_s = now_s + EMERGENCY_WATCHDOG_S
            return None
        count(self._stats, "unsupported")
        return None
