"""Handlers for the MAVLink messages a ground station or companion sends to the autopilot.

Commands (COMMAND_LONG/INT, SET_MODE) get a COMMAND_ACK addressed to their sender; setpoints
(SET_POSITION_TARGET_LOCAL_NED), external pose (ATT_POS_MOCAP, VISION_POSITION_ESTIMATE,
ODOMETRY), the parameter and mission micro-protocols, TIMESYNC, SYSTEM_TIME,
SET_GPS_GLOBAL_ORIGIN, REQUEST_DATA_STREAM and MAVLink FTP (always NAKed) are handled here.
Invalid values are counted in ``stats`` and dropped.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_hil.autopilot import Autopilot, AutopilotKind, VehicleSnapshot
from sim_hil.servers import mavlink_codec as codec
from sim_hil.servers import mavlink_telemetry as tm
from sim_hil.servers.common import count
from sim_hil.servers.mavlink_commands import CommandIn, MavlinkCommands
from sim_hil.servers.mavlink_config import STREAM_GROUPS
from sim_hil.servers.mavlink_params import MavlinkParams

M = mavlink2
_GCS_SYSID = 255
"""ArduPilot's default MAV_GCS_SYSID: whose heartbeats the GCS failsafe watches."""
FTP_OPEN_RO, FTP_NAK = 4, 129
FTP_ERR_FAIL, FTP_ERR_FILE_NOT_FOUND = 1, 10

Send = Callable[[Any], None]
AckHook = Callable[[str], None]


class MavlinkInbound:
    """Dispatches decoded messages by type.

    Args:
        autopilot: The emulated autopilot.
        ctx: Telemetry context (identity, origin, unix offset).
        scheduler: Stream scheduler.
        params: Parameter protocol handler.
        commands: Command dispatcher.
        mav: pymavlink ``MAVLink`` object for encoding replies.
        send: Sends one reply.
        before_ack: Called with a refusal reason before a COMMAND_ACK goes out (the server
            flushes STATUSTEXT there so the reason precedes the ACK, as ArduPilot does).
        stats: Counters.
    """

    def __init__(
        self,
        autopilot: Autopilot,
        ctx: tm.TelemetryContext,
        scheduler: tm.StreamScheduler,
        params: MavlinkParams,
        commands: MavlinkCommands,
        mav: Any,
        send: Send,
        before_ack: AckHook,
        stats: dict[str, int],
    ) -> None:
        self._ap = autopilot
        self._ctx = ctx
        self._sched = scheduler
        self._params = params
        self._cmds = commands
        self._mav = mav
        self._send = send
        self._before_ack = before_ack
        self._stats = stats
        self._handlers: dict[str, Callable[[Any, VehicleSnapshot], None]] = {
            "COMMAND_LONG": self._command_long,
            "COMMAND_INT": self._command_int,
            "SET_MODE": self._set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._position_target,
            "ATT_POS_MOCAP": self._mocap,
            "VISION_POSITION_ESTIMATE": self._vision,
            "ODOMETRY": self._odometry,
            "SET_GPS_GLOBAL_ORIGIN": self._set_origin,
            "PARAM_REQUEST_LIST": self._param_list,
            "PARAM_REQUEST_READ": lambda m, s: self._send_all(
                self._params.handle_request_read(self._mav, m)
            ),
            "PARAM_SET": lambda m, s: self._send_all(self._params.handle_set(self._mav, m)),
            "TIMESYNC": self._timesync,
            "SYSTEM_TIME": self._system_time,
            "MISSION_REQUEST_LIST": self._mission_list,
            "MISSION_CLEAR_ALL": self._mission_clear,
            "MISSION_COUNT": self._mission_upload,
            "REQUEST_DATA_STREAM": self._data_stream,
            "FILE_TRANSFER_PROTOCOL": self._ftp,
            "HEARTBEAT": self._heartbeat,
        }

    def handle(self, msg: Any, snap: VehicleSnapshot) -> None:
        """Handle one valid message from a peer."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            count(self._stats, "unhandled")
            return
        if not self._for_us(msg):
            count(self._stats, "not_for_us")
            return
        handler(msg, snap)

    def _for_us(self, msg: Any) -> bool:
        cfg = self._ctx.config
        if getattr(msg, "target_system", 0) not in (0, cfg.system_id):
            return False
        return getattr(msg, "target_component", 0) in (0, cfg.component_id)

    def _send_all(self, msgs: list[Any]) -> None:
        for out in msgs:
            self._send(out)

    def _ack(self, msg: Any, command: int, result: int, reason: str) -> None:
        self._before_ack(reason)
        self._send(
            self._mav.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _run_command(self, msg: Any, cmd: CommandIn, snap: VehicleSnapshot) -> None:
        try:
            outcome = self._cmds.handle(cmd, snap)
        except Exception:
            # The sender still gets its ACK; the server's per-message boundary logs the error.
            self._ack(msg, cmd.command, M.MAV_RESULT_FAILED, "")
            raise
        if outcome.result == M.MAV_RESULT_UNSUPPORTED:
            count(self._stats, "unsupported_command")
        reason = outcome.reason if outcome.result != M.MAV_RESULT_ACCEPTED else ""
        self._ack(msg, cmd.command, outcome.result, reason)
        self._send_all(outcome.follow_up)

    def _command_long(self, msg: Any, snap: VehicleSnapshot) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._run_command(msg, CommandIn(int(msg.command), tuple(float(v) for v in p)), snap)

    def _command_int(self, msg: Any, snap: VehicleSnapshot) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        cmd = CommandIn(int(msg.command), tuple(float(v) for v in p), True, int(msg.frame))
        self._run_command(msg, cmd, snap)

    def _set_mode(self, msg: Any, snap: VehicleSnapshot) -> None:
        custom = int(msg.custom_mode)
        if self._ctx.kind is AutopilotKind.PX4:
            mode = codec.px4_mode_from_custom(custom)
        else:
            mode = codec.arducopter_mode_from_number(custom)
        if mode is None or not int(msg.base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._ack(msg, M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED, "unknown flight mode")
            return
        result = self._ap.set_mode(mode)
        code = M.MAV_RESULT_ACCEPTED if result.accepted else M.MAV_RESULT_FAILED
        self._ack(msg, M.MAV_CMD_DO_SET_MODE, code, result.reason)

    def _position_target(self, msg: Any, snap: VehicleSnapshot) -> None:
        pose = snap.pose
        try:
            target = codec.decode_position_target(
                int(msg.type_mask),
                int(msg.coordinate_frame),
                (msg.x, msg.y, msg.z),
                (msg.vx, msg.vy, msg.vz),
                float(msg.yaw),
                float(msg.yaw_rate),
                (pose.x, pose.y, pose.z, pose.yaw),
            )
        except codec.TargetRejectedError:
            count(self._stats, "bad_setpoint")
            return
        if target.position_enu is not None:
            vx, vy, vz = target.velocity_enu or (0.0, 0.0, 0.0)
            self._ap.set_position_target(
                *target.position_enu, target.yaw_rad, vx, vy, vz, target.yaw_rate_rad_s
            )
        elif target.velocity_enu is not None:
            self._ap.set_velocity_target(*target.velocity_enu, target.yaw_rate_rad_s or 0.0)

    def _external_pose(self, pos_ned: tuple[float, float, float], yaw_ned: float) -> None:
        try:
            x, y, z, yaw = codec.external_pose_enu(pos_ned, yaw_ned)
        except codec.TargetRejectedError:
            count(self._stats, "bad_pose")
            return
        self._ap.external_pose(x, y, z, yaw)

    def _mocap(self, msg: Any, snap: VehicleSnapshot) -> None:
        try:
            yaw = codec.yaw_from_quaternion_wxyz(list(msg.q))
        except codec.TargetRejectedError:
            count(self._stats, "bad_pose")
            return
        self._external_pose((msg.x, msg.y, msg.z), yaw)

    def _vision(self, msg: Any, snap: VehicleSnapshot) -> None:
        self._external_pose((msg.x, msg.y, msg.z), float(msg.yaw))

    def _odometry(self, msg: Any, snap: VehicleSnapshot) -> None:
        if int(msg.frame_id) not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_FRD):
            count(self._stats, "bad_pose")
            return
        try:
            yaw = codec.yaw_from_quaternion_wxyz(list(msg.q))
        except codec.TargetRejectedError:
            count(self._stats, "bad_pose")
            return
        self._external_pose((msg.x, msg.y, msg.z), yaw)

    def _set_origin(self, msg: Any, snap: VehicleSnapshot) -> None:
        lat, lon, alt = int(msg.latitude), int(msg.longitude), int(msg.altitude)
        if not codec.valid_lat_lon_e7(lat, lon) or not -1_000_000 <= alt <= 10_000_000:
            count(self._stats, "out_of_range")
            return
        self._ctx.origin = codec.GeoOrigin(lat * 1e-7, lon * 1e-7, alt / 1000.0)
        self._send_all(tm.gps_global_origin(self._mav, snap, self._ctx))

    def _heartbeat(self, msg: Any, snap: VehicleSnapshot) -> None:
        # ArduPilot's GCS failsafe watches the heartbeats of MAV_GCS_SYSID (255), whatever
        # the sender's type (a companion computer flying the vehicle counts).
        if int(msg.type) == M.MAV_TYPE_GCS or msg.get_srcSystem() == _GCS_SYSID:
            self._ap.gcs_heartbeat()

    def _param_list(self, msg: Any, snap: VehicleSnapshot) -> None:
        self._params.handle_request_list()

    def _timesync(self, msg: Any, snap: VehicleSnapshot) -> None:
        if int(msg.tc1) != 0:
            return  # a reply to a request we never make
        now_ns = int(max(snap.time_s, 0.0) * 1e9)
        self._send(self._mav.timesync_encode(now_ns, int(msg.ts1)))

    def _system_time(self, msg: Any, snap: VehicleSnapshot) -> None:
        unix_us = int(msg.time_unix_usec)
        if unix_us > 0:
            self._ctx.unix_offset_us = unix_us - int(snap.time_s * 1e6)

    def _mission_list(self, msg: Any, snap: VehicleSnapshot) -> None:
        # No mission storage: say so at once, so ground stations do not retry.
        self._send(
            self._mav.mission_count_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, int(msg.mission_type)
            )
        )

    def _mission_ack(self, msg: Any, result: int) -> None:
        self._send(
            self._mav.mission_ack_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), result, int(msg.mission_type)
            )
        )

    def _mission_clear(self, msg: Any, snap: VehicleSnapshot) -> None:
        self._mission_ack(msg, M.MAV_MISSION_ACCEPTED)

    def _mission_upload(self, msg: Any, snap: VehicleSnapshot) -> None:
        if int(msg.count) == 0:
            self._mission_ack(msg, M.MAV_MISSION_ACCEPTED)
        else:
            self._mission_ack(msg, M.MAV_MISSION_UNSUPPORTED)

    def _data_stream(self, msg: Any, snap: VehicleSnapshot) -> None:
        stream = int(msg.req_stream_id)
        rate = float(msg.req_message_rate) if int(msg.start_stop) else 0.0
        groups = list(STREAM_GROUPS) if stream == M.MAV_DATA_STREAM_ALL else [stream]
        for group in groups:
            for name in STREAM_GROUPS.get(group, ()):
                self._sched.set_rate(name, min(rate, 100.0))

    def _ftp(self, msg: Any, snap: VehicleSnapshot) -> None:
        payload = bytes(bytearray(msg.payload))
        seq, session, opcode = struct.unpack_from("<HBB", payload, 0)
        error = FTP_ERR_FILE_NOT_FOUND if opcode == FTP_OPEN_RO else FTP_ERR_FAIL
        reply = struct.pack(
            "<HBBBBBBIB", (seq + 1) & 0xFFFF, session, FTP_NAK, 1, opcode, 0, 0, 0, error
        )
        self._send(
            self._mav.file_transfer_protocol_encode(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply.ljust(251, b"\0"))
            )
        )
        count(self._stats, "ftp_nak")


def finite(*values: float) -> bool:
    """True when every value is finite."""
    return all(math.isfinite(v) for v in values)
