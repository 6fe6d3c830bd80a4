"""COMMAND_LONG / COMMAND_INT handling of the emulated autopilot.

Each handler returns a MAV_RESULT plus any messages to send after the COMMAND_ACK (for
REQUEST_MESSAGE and friends). Refusals by the autopilot return MAV_RESULT_FAILED and hand the
reason back, so the server can make sure a STATUSTEXT carries it. Unknown commands are
MAV_RESULT_UNSUPPORTED; known commands with invalid parameters are MAV_RESULT_DENIED.

REQUEST_MESSAGE (512) answers AUTOPILOT_VERSION and every message the telemetry module can
build (HOME_POSITION, ATTITUDE, ...); an id we cannot produce is DENIED. PROTOCOL_VERSION
(id 300) is answered with MAVLink version 200 only when the dialect in use defines it (recent
pymavlink ``ardupilotmega`` and ``common`` do not), else REQUEST_MESSAGE(300) and
REQUEST_PROTOCOL_VERSION (519) are UNSUPPORTED.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_hil.autopilot import Autopilot, AutopilotKind, Mode, VehicleSnapshot
from sim_hil.params import CommandResult
from sim_hil.servers import mavlink_codec as codec
from sim_hil.servers import mavlink_telemetry as tm

M = mavlink2
FORCE_DISARM_MAGIC = 21196
DEFAULT_TAKEOFF_HEIGHT_M = 1.0
# PROTOCOL_VERSION's id (MAVLink's ``common.xml`` / ``standard.xml``); many pymavlink builds of
# the ardupilotmega dialect leave the message out, so its constant is not looked up there.
MSG_ID_PROTOCOL_VERSION = 300
MAVLINK_VERSION = 200  # MAVLink 2, as PROTOCOL_VERSION spells it (100 = MAVLink 1)

# flight_sw_version: major.minor.patch + FIRMWARE_VERSION_TYPE_OFFICIAL (255).
_SW_VERSION = {AutopilotKind.PX4: (1, 14, 0), AutopilotKind.ARDUCOPTER: (4, 5, 7)}


@dataclass(frozen=True)
class CommandIn:
    """One COMMAND_LONG or COMMAND_INT, normalised.

    Attributes:
        command: MAV_CMD id.
        params: param1..param7 (for COMMAND_INT, param5/6 are x/y as floats, param7 is z).
        is_int: True for COMMAND_INT (x/y are lat/lon * 1e7 in global frames).
        frame: MAV_FRAME of a COMMAND_INT (0 for COMMAND_LONG).
    """

    command: int
    params: tuple[float, ...]
    is_int: bool = False
    frame: int = 0

    def __post_init__(self) -> None:
        """Commands carry exactly seven parameters."""
        if len(self.params) != 7:
            raise ValueError(f"a command has 7 parameters, got {len(self.params)}")


@dataclass
class CommandOutcome:
    """What a handler decided: the ACK result, a refusal reason, messages to send after."""

    result: int
    reason: str = ""
    follow_up: list[Any] = field(default_factory=list)


def _from_result(result: CommandResult) -> CommandOutcome:
    if result.accepted:
        return CommandOutcome(M.MAV_RESULT_ACCEPTED)
    return CommandOutcome(M.MAV_RESULT_FAILED, result.reason)


def autopilot_version(mav: Any, kind: AutopilotKind) -> Any:
    """AUTOPILOT_VERSION with MAVLINK2, MISSION_INT, COMMAND_INT, SET_POSITION_TARGET bits."""
    caps = (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    )
    if kind is AutopilotKind.PX4:
        caps |= M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    else:
        caps |= M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    major, minor, patch = _SW_VERSION.get(kind, (4, 5, 7))
    version = (major << 24) | (minor << 16) | (patch << 8) | 255
    git = list(b"simhil00")
    return mav.autopilot_version_encode(
        caps, version, 0, 0, 0, git, [0] * 8, [0] * 8, 0, 0, 0x53494D48494C0001
    )


class MavlinkCommands:
    """Dispatches normalised commands to the autopilot.

    Args:
        autopilot: The emulated autopilot.
        ctx: Telemetry context (kind, geodetic origin).
        scheduler: The endpoint's stream scheduler (SET_MESSAGE_INTERVAL).
        mav: The pymavlink ``MAVLink`` object used to encode follow-up messages.
    """

    def __init__(
        self,
        autopilot: Autopilot,
        ctx: tm.TelemetryContext,
        scheduler: tm.StreamScheduler,
        mav: Any,
    ) -> None:
        self._ap = autopilot
        self._ctx = ctx
        self._sched = scheduler
        self._mav = mav
        self._handlers: dict[int, Callable[[CommandIn, VehicleSnapshot], CommandOutcome]] = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            M.MAV_CMD_NAV_LAND: lambda c, s: _from_result(self._ap.land()),
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda c, s: _from_result(self._ap.set_mode(Mode.RTL)),
            M.MAV_CMD_DO_SET_MODE: self._set_mode,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._capabilities,
            M.MAV_CMD_GET_HOME_POSITION: self._home,
            M.MAV_CMD_DO_SET_HOME: self._set_home,
            M.MAV_CMD_REQUEST_PROTOCOL_VERSION: self._protocol_version,
        }

    def handle(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        """Run ``cmd``; MAV_RESULT_UNSUPPORTED when we do not know it."""
        handler = self._handlers.get(cmd.command)
        if handler is None:
            return CommandOutcome(M.MAV_RESULT_UNSUPPORTED)
        return handler(cmd, snap)

    def _arm_disarm(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        arm, magic = cmd.params[0], cmd.params[1]
        if arm == 1.0:
            return _from_result(self._ap.arm())
        if arm == 0.0:
            return _from_result(self._ap.disarm(force=magic == FORCE_DISARM_MAGIC))
        return CommandOutcome(M.MAV_RESULT_DENIED, "arm parameter must be 0 or 1")

    def takeoff_height(self, cmd: CommandIn, snap: VehicleSnapshot) -> float:
        """Takeoff height above home, m: ArduCopter sends it relative, PX4 as AMSL altitude."""
        alt = cmd.params[6]
        if not math.isfinite(alt):
            store = self._ap.params
            if "MIS_TAKEOFF_ALT" in store:
                return store.get_float("MIS_TAKEOFF_ALT")
            return DEFAULT_TAKEOFF_HEIGHT_M
        if self._ctx.kind is AutopilotKind.PX4:
            above = alt - self._ctx.origin.alt_m - snap.home_enu[2]
            return above if above > 0.0 else alt
        return alt

    def _takeoff(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        height = self.takeoff_height(cmd, snap)
        if not 0.0 < height <= 100.0:
            return CommandOutcome(M.MAV_RESULT_DENIED, f"takeoff height {height:g} m invalid")
        yaw_deg = cmd.params[3]
        yaw = None
        # ArduCopter ignores param4 on a copter take-off (MAVProxy sends 0); PX4 honours it.
        if self._ctx.kind is AutopilotKind.PX4 and math.isfinite(yaw_deg):
            yaw = codec.yaw_ned_to_enu_deg(yaw_deg)
        return _from_result(self._ap.takeoff(height, None, yaw))

    def decode_mode(self, base: float, custom: float, sub: float) -> Mode | None:
        """Vehicle mode of DO_SET_MODE's (base, custom, sub) parameters."""
        if not (math.isfinite(base) and math.isfinite(custom) and math.isfinite(sub)):
            return None
        if not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self._ctx.kind is AutopilotKind.PX4:
            return codec.px4_mode_from_numbers(int(custom), int(sub))
        return codec.arducopter_mode_from_number(int(custom))

    def _set_mode(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        mode = self.decode_mode(*cmd.params[:3])
        if mode is None:
            return CommandOutcome(M.MAV_RESULT_DENIED, "unknown flight mode")
        return _from_result(self._ap.set_mode(mode))

    def _set_message_interval(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        msg_id, interval_us = cmd.params[0], cmd.params[1]
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            return CommandOutcome(M.MAV_RESULT_DENIED)
        found = tm.builder_for_id(int(msg_id))
        if found is None:
            return CommandOutcome(M.MAV_RESULT_DENIED, f"cannot stream message {int(msg_id)}")
        if 0.0 < interval_us < 2000.0:  # faster than 500 Hz
            return CommandOutcome(M.MAV_RESULT_DENIED, "interval too short")
        self._sched.set_interval_us(found[0], interval_us)
        return CommandOutcome(M.MAV_RESULT_ACCEPTED)

    def _get_message_interval(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        msg_id = cmd.params[0]
        found = tm.builder_for_id(int(msg_id)) if math.isfinite(msg_id) else None
        if found is None:
            return CommandOutcome(M.MAV_RESULT_DENIED, "")
        interval = self._sched.intervals_s.get(found[0])
        interval_us = -1 if interval is None else round(interval * 1e6)
        reply = self._mav.message_interval_encode(int(msg_id), interval_us)
        return CommandOutcome(M.MAV_RESULT_ACCEPTED, "", [reply])

    def _request_message(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        msg_id = cmd.params[0]
        if not math.isfinite(msg_id):
            return CommandOutcome(M.MAV_RESULT_DENIED)
        if int(msg_id) == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._capabilities(cmd, snap)
        if int(msg_id) == MSG_ID_PROTOCOL_VERSION:
            return self._protocol_version(cmd, snap)
        found = tm.builder_for_id(int(msg_id))
        if found is None:
            return CommandOutcome(M.MAV_RESULT_DENIED, f"cannot send message {int(msg_id)}")
        return CommandOutcome(M.MAV_RESULT_ACCEPTED, "", found[1](self._mav, snap, self._ctx))

    def _capabilities(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        return CommandOutcome(
            M.MAV_RESULT_ACCEPTED, "", [autopilot_version(self._mav, self._ctx.kind)]
        )

    def _protocol_version(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        encode = getattr(self._mav, "protocol_version_encode", None)
        if encode is None:
            return CommandOutcome(M.MAV_RESULT_UNSUPPORTED, "")
        # version, min_version, max_version, spec_version_hash, library_version_hash
        msg = encode(MAVLINK_VERSION, 100, MAVLINK_VERSION, [0] * 8, [0] * 8)
        return CommandOutcome(M.MAV_RESULT_ACCEPTED, "", [msg])

    def _home(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        return CommandOutcome(
            M.MAV_RESULT_ACCEPTED, "", tm.home_position(self._mav, snap, self._ctx)
        )

    def _set_home(self, cmd: CommandIn, snap: VehicleSnapshot) -> CommandOutcome:
        p = cmd.params
        if p[0] == 1.0:
            self._ap.set_home(snap.pose.x, snap.pose.y, snap.pose.z)
            return CommandOutcome(M.MAV_RESULT_ACCEPTED)
        lat, lon, alt = p[4], p[5], p[6]
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
            return CommandOutcome(M.MAV_RESULT_DENIED, "home position not finite")
        lat_e7, lon_e7 = (
            (int(lat), int(lon)) if cmd.is_int else (round(lat * 1e7), round(lon * 1e7))
        )
        if not codec.valid_lat_lon_e7(lat_e7, lon_e7):
            return CommandOutcome(M.MAV_RESULT_DENIED, "home position out of range")
        x, y, z = self._ctx.origin.to_local(lat_e7, lon_e7, round(alt * 1000.0))
        if max(abs(x), abs(y), abs(z)) > codec.MAX_ABS_POSITION_M:
            return CommandOutcome(M.MAV_RESULT_DENIED, "home too far from the origin")
        self._ap.set_home(x, y, z)
        return CommandOutcome(M.MAV_RESULT_ACCEPTED)
