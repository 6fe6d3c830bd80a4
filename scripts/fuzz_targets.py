"""Fuzz targets: every decoder of both sides, called in-process on hypothesis-generated input.

Each ``Target`` builds its decoder once (``setup``), then ``run`` feeds it one generated input.
A run may raise only the decoder's documented error types (``allowed``); anything else is a
crash. Decoders that catch exceptions at their own per-message boundary (the emulator's
servers count them as ``handler_error``) get that boundary re-raising here, so a swallowed
bug is a crash too. Inputs are structured where a decoder checks a checksum (MAVLink packets
are packed with a correct CRC, DroneCAN transfers framed by dronecan) and then mutated, so the
fuzzing reaches the handlers and not only the checksum test.

Used by ``scripts/fuzz.py`` and by ``tests/unit/test_fuzz_decoders.py`` (a short CI run).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import struct
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
from hypothesis import strategies as st

from flightstack.core.errors import FlightstackError

Setup = Callable[[Path], Any]
Run = Callable[[Any, Any], None]


@dataclass
class Target:
    """One decoder under fuzz.

    Attributes:
        name: What ``--decoder`` calls it.
        what: The decoder, in words (module / entry point).
        setup: Builds the decoder's state once, given a scratch folder.
        strategy: hypothesis strategy of one input.
        run: Feeds one input to the decoder.
        allowed: Exception types the decoder documents for bad input.
        time_limit_s: Per-input limit; a longer input is a hang.
    """

    name: str
    what: str
    setup: Setup
    strategy: st.SearchStrategy[Any]
    run: Run
    allowed: tuple[type[BaseException], ...] = (FlightstackError,)
    time_limit_s: float = 2.0
    teardown: Callable[[Any], None] = field(default=lambda state: None)


class SwallowedError(Exception):
    """A decoder's per-message boundary caught this (a bug it survived, still a crash)."""


def _reraise(_key: str, what: str, exc: BaseException) -> None:
    raise SwallowedError(f"{what}: {type(exc).__name__}: {exc}") from exc


def _mutate(data: bytes, ops: list[tuple[int, int, int]]) -> bytes:
    """Apply (kind, position, value) edits: flip a byte, delete one, insert one, truncate."""
    buf = bytearray(data)
    for kind, pos, value in ops:
        if not buf:
            buf.append(value & 0xFF)
            continue
        i = pos % len(buf)
        if kind == 0:
            buf[i] ^= value & 0xFF or 0x01
        elif kind == 1:
            del buf[i]
        elif kind == 2:
            buf.insert(i, value & 0xFF)
        else:
            del buf[i:]
    return bytes(buf)


class Reader:
    """Structure drawn from one hypothesis byte string (cheap: one draw per input).

    hypothesis' byte strings favour zeros, repeats and boundary values, and each decision
    below consumes a byte or a few, so a short string makes a simple input. Past the end every
    read gives zeros.
    """

    def __init__(self, data: bytes) -> None:
        self._data = data
        self._at = 0

    def take(self, n: int) -> bytes:
        """The next ``n`` bytes (zero-padded past the end)."""
        out = self._data[self._at : self._at + n]
        self._at += n
        return out + bytes(n - len(out))

    def u8(self) -> int:
        """One byte."""
        return self.take(1)[0]

    def uint(self, n: int) -> int:
        """An ``n``-byte little-endian unsigned integer."""
        return int.from_bytes(self.take(n), "little")

    def pick(self, options: Any) -> Any:
        """One of ``options``."""
        return options[self.u8() % len(options)]

    def chunk(self, limit: int) -> bytes:
        """A byte string of up to ``limit`` bytes (its length is the next byte)."""
        return self.take(self.u8() % (limit + 1))

    def rest(self) -> bytes:
        """Whatever is left."""
        out = self._data[self._at :]
        self._at = len(self._data)
        return out

    def edits(self, count: int) -> list[tuple[int, int, int]]:
        """Up to ``count`` byte edits for ``_mutate``."""
        return [(self.u8() % 4, self.uint(3), self.u8()) for _ in range(self.u8() % (count + 1))]

    def number(self) -> float | int:
        """A TOML number: an edge value, a small integer, a big one, or any double."""
        kind = self.u8() % 6
        if kind == 0:
            return self.pick([0, 1, -1, 0.5, 1e9, -1e-9, math.nan, math.inf, -math.inf, 1e308])
        if kind == 1:
            return self.u8() - 64
        if kind == 2:
            return int.from_bytes(self.take(8), "little", signed=True)
        if kind == 3:
            return self.u8() / 8.0
        value = struct.unpack("<d", self.take(8))[0]
        return 0.0 if math.isnan(value) and kind == 5 else value

    def value(self, depth: int = 0) -> Any:
        """Any TOML value (numbers most often)."""
        kind = self.u8() % 8
        if kind < 4:
            return self.number()
        if kind == 4:
            return bool(self.u8() & 1)
        if kind == 5:
            return self.chunk(12).decode("utf-8", errors="replace")
        if depth < 2:
            return [self.value(depth + 1) for _ in range(self.u8() % 4)]
        return self.number()


def fuzz_bytes(max_size: int) -> st.SearchStrategy[bytes]:
    """The one strategy every target draws from."""
    return st.binary(max_size=max_size)


# --- MAVLink -------------------------------------------------------------------------------


_SIZES = {"char": 1, "float": 4, "double": 8, "uint8_t_mavlink_version": 1}
_SIZES.update({f"{s}int{b}_t": b // 8 for s in ("", "u") for b in (8, 16, 32, 64)})


def _offsets(cls: Any) -> dict[str, int]:
    """Payload offset of each field of a pymavlink message class (wire order)."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    lengths = dict(zip(cls.fieldnames, cls.array_lengths, strict=True))
    out, at = {}, 0
    for name in cls.ordered_fieldnames:
        out[name] = at
        at += _SIZES[types[name]] * max(1, lengths[name])
    return out


def _frame(
    cls: Any,
    payload: bytes,
    src: tuple[int, int],
    seq: int,
    target: Any,
    sign: tuple[bytes, int, int] | None = None,
) -> bytes:
    """One MAVLink 2 packet of ``cls`` with a correct CRC around ``payload``.

    ``sign`` = (key, timestamp, link id) appends a signature block made with that key.
    """
    from pymavlink.mavutil import x25crc

    body = bytearray(payload[: cls.unpacker.size])
    offsets = _offsets(cls)
    for name, value in zip(("target_system", "target_component"), target or (), strict=False):
        at = offsets.get(name)
        if at is not None and at < len(body):
            body[at] = value
    msgid = cls.id
    flags = 0x01 if sign is not None else 0
    head = struct.pack("<BBBBBBBHB", 0xFD, len(body), flags, 0, seq, src[0], src[1],
                       msgid & 0xFFFF, msgid >> 16)  # fmt: skip
    crc = x25crc(head[1:] + bytes(body))
    crc.accumulate(bytes([cls.crc_extra]))
    packet = head + bytes(body) + struct.pack("<H", crc.crc)
    if sign is None:
        return packet
    key, stamp, link_id = sign
    block = bytes([link_id]) + (stamp & ((1 << 48) - 1)).to_bytes(6, "little")
    return packet + block + hashlib.sha256(key + packet + block).digest()[:6]


_FRESH = itertools.count(100)  # keeps "fresh" signing timestamps increasing


def mavlink_datagram(
    r: Reader,
    classes: list[Any],
    target: tuple[int, int],
    sources: list[tuple[int, int]],
    key: bytes | None = None,
) -> bytes:
    """1-3 MAVLink 2 packets with a correct CRC around a random payload.

    The targets are mostly ``target``, the senders mostly ``sources``; some packets are edited
    after packing, some are plain noise. With ``key``, most packets are signed: with the key
    and a fresh, an old or any timestamp, or with another key.
    """
    out = b""
    for _ in range(1 + r.u8() % 3):
        mode = r.u8() % 8
        if mode == 0:
            out += r.chunk(64)
            continue
        cls = r.pick(classes)
        src = r.pick(sources) if r.u8() < 200 else (r.u8(), r.u8())
        tgt = r.pick([target, target, (0, 0), None])
        sign = None
        if key is not None and r.u8() < 200:
            now = int((time.time() - 1_420_070_400) * 100_000) + next(_FRESH)
            stamp = r.pick([now, now, now, now - 10_000_000, r.uint(4)])
            sign = (key if r.u8() < 220 else bytes(32), stamp, r.pick([0, 0, 1, r.u8()]))
        packet = _frame(cls, r.chunk(255), src, r.u8(), tgt, sign)
        out += _mutate(packet, r.edits(3)) if mode == 1 else packet
    return out


def _classes(names: list[str]) -> list[Any]:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    return [mavlink2.mavlink_map[getattr(mavlink2, f"MAVLINK_MSG_ID_{n}")] for n in names]


EMULATOR_HANDLED = [
    "COMMAND_LONG",
    "COMMAND_INT",
    "SET_MODE",
    "SET_POSITION_TARGET_LOCAL_NED",
    "ATT_POS_MOCAP",
    "VISION_POSITION_ESTIMATE",
    "ODOMETRY",
    "SET_GPS_GLOBAL_ORIGIN",
    "PARAM_REQUEST_LIST",
    "PARAM_REQUEST_READ",
    "PARAM_SET",
    "TIMESYNC",
    "SYSTEM_TIME",
    "MISSION_REQUEST_LIST",
    "MISSION_CLEAR_ALL",
    "MISSION_COUNT",
    "MISSION_ITEM_INT",
    "REQUEST_DATA_STREAM",
    "FILE_TRANSFER_PROTOCOL",
    "HEARTBEAT",
    "STATUSTEXT",
]
BRIDGE_HANDLED = [
    "HEARTBEAT",
    "ATTITUDE",
    "LOCAL_POSITION_NED",
    "DISTANCE_SENSOR",
    "SYS_STATUS",
    "EXTENDED_SYS_STATE",
    "STATUSTEXT",
    "GPS_RAW_INT",
    "GPS_GLOBAL_ORIGIN",
    "EKF_STATUS_REPORT",
    "GLOBAL_POSITION_INT",
    "HOME_POSITION",
    "COMMAND_ACK",
    "BATTERY_STATUS",
    "ODOMETRY",
    "TIMESYNC",
    "SYSTEM_TIME",
]


FUZZ_KEY = bytes(range(32))


def _emulator_setup(_tmp: Path, key: bytes | None = None) -> Any:
    from sim_hil.autopilot import Autopilot, AutopilotKind
    from sim_hil.servers.mavlink_config import MavlinkServerConfig
    from sim_hil.servers.mavlink_server import MavlinkServer

    ap = Autopilot(AutopilotKind.ARDUCOPTER)
    ap.tick(0.1)
    config = MavlinkServerConfig(accept_from=(255, 190) if key else None)
    server = MavlinkServer(
        ap, "udpin:127.0.0.1:0", np.random.default_rng(0), signing_key=key, config=config
    )
    server._errors.report = _reraise  # type: ignore[method-assign]
    server.fuzz_classes = _classes(EMULATOR_HANDLED)
    server.fuzz_key = key
    return server


def _emulator_run(server: Any, data: bytes) -> None:
    r = Reader(data)
    stream = r.u8() & 1 == 1
    packets = mavlink_datagram(
        r, server.fuzz_classes, (1, 1), [(255, 190), (255, 191)], server.fuzz_key
    )
    server.feed(packets, ("127.0.0.1", 14550), is_stream=stream)


class _Capture:
    def __init__(self) -> None:
        self.data = b""

    def write(self, data: bytes) -> None:
        self.data = bytes(data)


class _Datagrams:
    """The bridge's pymavlink connection, fed from memory instead of a UDP socket."""

    def __new__(cls) -> Any:
        from pymavlink import mavutil

        class Conn(mavutil.mavfile):  # type: ignore[misc]
            recv_msg = mavutil.mavudp.recv_msg  # the UDP link's receive path, unchanged

            def __init__(self) -> None:
                super().__init__(None, "fuzz", source_system=255, source_component=191)
                self.pending: list[bytes] = []

            def recv(self, n: int | None = None) -> bytes:
                return self.pending.pop(0) if self.pending else b""

        return Conn()


def _bridge_setup(_tmp: Path, key: bytes | None = None) -> Any:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from firmware_bridge.mavlink.connection import install_codec
    from firmware_bridge.mavlink.link import _drain
    from firmware_bridge.mavlink.vehicle import MavlinkVehicle

    vehicle = MavlinkVehicle("udpin:127.0.0.1:9")  # never opened: no socket
    conn = _Datagrams()
    install_codec(conn, 255, 191, key)
    hb = _Capture()
    sender = mavlink2.MAVLink(hb, 1, 1)
    if key is not None:
        sender.signing.secret_key, sender.signing.sign_outgoing = key, True
        sender.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
    sender.heartbeat_send(2, 3, 0x81, 4, 4)
    conn.pending.append(hb.data)
    for msg in _drain(conn):
        vehicle.io._dispatch(msg)  # the vehicle's first HEARTBEAT: it becomes the target
    return vehicle, conn, _classes(BRIDGE_HANDLED), key


def _bridge_run(state: Any, data: bytes) -> None:
    from firmware_bridge.mavlink.link import _drain

    vehicle, conn, classes, key = state
    conn.pending.append(mavlink_datagram(Reader(data), classes, (255, 191), [(1, 1)], key))
    for msg in _drain(conn):
        vehicle.io._dispatch(msg)


# --- CRTP ----------------------------------------------------------------------------------


def _crtp_emulator_setup(_tmp: Path) -> Any:
    from sim_hil.autopilot import Autopilot, AutopilotKind
    from sim_hil.servers.crtp_server import CrtpServer

    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    ap.tick(0.1)
    server = CrtpServer(ap, "127.0.0.1", 0, np.random.default_rng(0))
    server._errors.report = _reraise  # type: ignore[method-assign]
    return server


_CRTP_PORTS = [0, 2, 3, 4, 5, 6, 7, 8, 13, 15]


def _crtp_emulator_run(server: Any, data: bytes) -> None:
    r = Reader(data)
    if r.u8() < 200:  # a header on a used port and channel, a command byte, a payload
        head = (r.pick(_CRTP_PORTS) & 0x0F) << 4 | 0x0C | r.u8() & 0x03
        data = bytes([head, r.u8() % 13]) + r.rest()
    else:
        data = r.rest()
    server.feed(data, ("127.0.0.1", 40000), now_s=1.0)


def _crtp_bridge_setup(_tmp: Path) -> Any:
    from cflib.crazyflie.log import LogConfig

    from firmware_bridge.crazyflie import codec
    from firmware_bridge.crazyflie.vehicle import CrazyflieVehicle

    vehicle = CrazyflieVehicle("udp://127.0.0.1:9")  # never connected
    confs = []
    for i, block in enumerate(
        codec.pack_blocks([*codec.POSE_VARS, *codec.RANGE_VARS, *codec.STATUS_VARS])
    ):
        conf = LogConfig(name=f"fuzz{i}", period_in_ms=10)
        for name, fetch in block:
            conf.add_variable(name, fetch)
        conf.data_received_cb.add_callback(vehicle._on_log)
        confs.append((conf, codec.block_bytes(block)))
    return vehicle, confs


def _crtp_bridge_run(state: Any, raw: bytes) -> None:
    from cflib.crtp.crtpstack import CRTPPacket

    vehicle, confs = state
    r = Reader(raw)
    kind, selector, data = r.u8() % 3, r.uint(4), r.rest()[:30]
    if kind == 0:
        conf, size = confs[selector % len(confs)]
        payload = (data * (size // max(1, len(data)) + 1))[:size] if data else bytes(size)
        conf.unpack_log_data(payload, selector & 0xFFFFFFFF)  # cflib -> our _on_log
    elif kind == 1:
        vehicle._on_supervisor(CRTPPacket(0x90, data))
    else:
        vehicle._on_console(data.decode("latin-1"))


# --- DroneCAN ------------------------------------------------------------------------------


def _can_transfer_frames(kind: int, node_id: int, src: int, tid: int, values: Any) -> list[Any]:
    import dronecan
    from dronecan import transport

    if kind == 0:
        msg = dronecan.uavcan.equipment.range_sensor.Measurement()
        msg.sensor_id, msg.reading_type, msg.range = values[0] % 256, values[1] % 8, values[2]
        msg.beam_orientation_in_body_frame.orientation_defined = values[0] % 2
        msg.beam_orientation_in_body_frame.fixed_axis_roll_pitch_yaw = [
            v % 32 - 16 for v in values[3]
        ]
        service = False
    elif kind == 1:
        msg = dronecan.uavcan.protocol.GetNodeInfo.Request()
        service = True
    else:
        msg = dronecan.uavcan.protocol.NodeStatus()
        msg.uptime_sec, msg.health = values[1], values[0] % 4
        service = False
    xfer = transport.Transfer(
        payload=msg,
        source_node_id=src,
        dest_node_id=node_id if service else None,
        transfer_id=tid,
        transfer_priority=values[0] % 32,
        service_not_message=service,
        request_not_response=True,
    )
    return [(f.message_id, bytes(f.bytes)) for f in xfer.to_frames()]


def can_frames(r: Reader, node_id: int) -> list[tuple[int, bytes]]:
    """A few CAN frames: a dronecan-framed transfer (maybe edited) or raw extended frames."""
    if r.u8() < 60:
        return [(r.uint(4) & ((1 << 29) - 1), r.chunk(8)) for _ in range(r.u8() % 5)]
    rpy = [r.u8() for _ in range(3)]
    values = (r.u8(), r.uint(4), struct.unpack("<e", r.take(2))[0], rpy)
    try:
        frames = _can_transfer_frames(r.u8() % 3, node_id, 1 + r.u8() % 127, r.u8() % 32, values)
    except (ValueError, OverflowError, struct.error):
        return []
    if r.u8() & 1:
        drop = r.u8() % 6 - 1
        frames = [(i, _mutate(d, r.edits(2))[:8]) for k, (i, d) in enumerate(frames) if k != drop]
    return frames


def _virtual_bus(channel: str) -> Any:
    import can

    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


def _send_frames(bus: Any, frames: list[tuple[int, bytes]]) -> None:
    import can

    for ident, data in frames:
        bus.send(can.Message(arbitration_id=ident, data=data, is_extended_id=True))


def _can_emulator_setup(_tmp: Path) -> Any:
    from sim_hil.autopilot import Autopilot, AutopilotKind
    from sim_hil.servers.can_node import CanRangeNode

    channel = f"fuzz-{uuid.uuid4().hex[:8]}"
    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    ap.tick(0.1)
    node = CanRangeNode(ap, f"virtual:{channel}", np.random.default_rng(0))
    node._errors.report = _reraise  # type: ignore[method-assign]
    return node, _virtual_bus(channel), [0.2]


def _can_emulator_run(state: Any, data: bytes) -> None:
    node, bus, clock = state
    frames = can_frames(Reader(data), 42)
    _send_frames(bus, frames)
    clock[0] += 0.01
    node.poll(clock[0])
    while bus.recv(timeout=0) is not None:  # what the node sent back: drain it
        pass


def _can_bridge_setup(_tmp: Path) -> Any:
    from firmware_bridge.can.range_source import CanRangeSource

    channel = f"fuzz-{uuid.uuid4().hex[:8]}"
    source = CanRangeSource(f"virtual:{channel}", start=False)
    return source, _virtual_bus(channel)


def _can_bridge_run(state: Any, data: bytes) -> None:
    source, bus = state
    frames = can_frames(Reader(data), 42)
    _send_frames(bus, frames)
    for _ in range(len(frames) + 1):
        source.spin_once(0.0)
    source.latest()


def _close_pair(state: Any) -> None:
    state[0].close()
    state[1].shutdown()


# --- TOML files ----------------------------------------------------------------------------


def _toml_key(key: str) -> str:
    return (
        key
        if key.replace("_", "").replace("-", "").isalnum() and key.isascii()
        else json.dumps(key)
    )


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def to_toml(table: dict[str, Any], prefix: str = "") -> str:
    """A small TOML writer: scalars first, then sub-tables and arrays of tables."""
    lines: list[str] = []
    subs: list[str] = []
    for key, value in table.items():
        name = f"{prefix}.{_toml_key(key)}" if prefix else _toml_key(key)
        if isinstance(value, dict):
            subs.append(f"[{name}]\n" + to_toml(value, name))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            subs.extend(f"[[{name}]]\n" + to_toml(v, name) for v in value)
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    return "\n".join(lines) + "\n" + "".join(subs)


Schema = dict[str, Any]
"""Keys of a table -> None (a value) or a sub-schema (a table, or a list of one: an array of
tables)."""


def dataclass_schema(cls: type, depth: int = 0) -> Schema:
    """The keys of a config dataclass, nested dataclasses as sub-tables."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    out: Schema = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        kind = hints[f.name]
        nested = dataclasses.is_dataclass(kind) and isinstance(kind, type) and depth < 3
        out[f.name] = dataclass_schema(kind, depth + 1) if nested else None
    return out


def table(r: Reader, schema: Schema, depth: int = 0) -> dict[str, Any]:
    """A table with some of ``schema``'s keys (and now and then an unknown one), any values."""
    keys = [*schema, "bogus"]
    out: dict[str, Any] = {}
    for _ in range(r.u8() % 6):
        key = r.pick(keys)
        sub = schema.get(key)
        if isinstance(sub, dict) and r.u8() < 220 and depth < 4:
            out[key] = table(r, sub, depth + 1)
        elif isinstance(sub, list) and r.u8() < 220:
            out[key] = [table(r, sub[0], depth + 1) for _ in range(r.u8() % 3)]
        else:
            out[key] = r.value()
    return out


def toml_text(r: Reader, schema: Schema, base: dict[str, Any] | None = None) -> str:
    """TOML of a generated table, sometimes edited into broken TOML, sometimes any text."""
    mode = r.u8() % 8
    if mode == 0:
        return r.rest().decode("utf-8", errors="replace")
    text = to_toml({**(base or {}), **table(r, schema)})
    if mode == 1:
        text = _mutate(text.encode(), r.edits(3)).decode("utf-8", errors="replace")
    return text


_LINK: Schema = {"packet_loss_pct": None, "latency_s": None, "jitter_s": None, "down": None}
_SENSOR: Schema = {"dropout_pct": None, "spike_pct": None, "dead": None}
FAULT_SCHEMA: Schema = {
    "link": _LINK,
    "mavlink": _LINK,
    "crtp": _LINK,
    "can": _LINK,
    "multiranger": _SENSOR,
    "lidar": _SENSOR,
    "mocap": {"loss": None, "dropout_pct": None, "extra_latency_s": None},
    "wind": {
        "mean_m_s": None,
        "turbulence_sigma_m_s": None,
        "turbulence_time_constant_s": None,
        "gusts": [{"start_s": None, "duration_s": None, "velocity_m_s": None}],
    },
    "battery": {
        "initial_soc": None,
        "extra_resistance_ohm": None,
        "sag": [{"start_s": None, "end_s": None, "drop_v": None}],
    },
}
"""The fault file's tables and keys (``sim_hil.faults``)."""


def _faults_run(_state: Any, data: bytes) -> None:
    from sim_hil.faults import FaultConfig

    FaultConfig.from_toml(toml_text(Reader(data), FAULT_SCHEMA))


def _mission_setup(_tmp: Path) -> Schema:
    from flightstack.mission.config import MissionConfig

    return {"profile": None, **dataclass_schema(MissionConfig)}


def _mission_run(schema: Schema, data: bytes) -> None:
    import tomllib

    from flightstack.app.config import mission_from_table

    r = Reader(data)
    text = toml_text(r, schema, {"profile": r.pick(["default", "arena", "paper", "nope"])})
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return  # the TOML parser's own refusal (the flight loader turns it into ConfigError)
    mission_from_table(table)


def _flight_setup(tmp: Path) -> Any:
    from flightstack.mission.config import MissionConfig

    schema: Schema = {
        "link": {"uri": None, "connect_timeout_s": None},
        "mocap": {"uri": None, "rate_hz": None},
        "mission": {"profile": None, **dataclass_schema(MissionConfig)},
        "log_dir": None,
    }
    return tmp, schema


def _flight_run(state: Any, data: bytes) -> None:
    from flightstack.app.config import load_flight_config

    tmp, schema = state
    path = tmp / "flight.toml"
    path.write_text(toml_text(Reader(data), schema), encoding="utf-8", errors="surrogatepass")
    load_flight_config(path)


# --- ONNX model ----------------------------------------------------------------------------

SEED_DIR = Path(__file__).resolve().parent / "fuzz_seeds"


def _onnx_setup(tmp: Path) -> Any:
    return tmp, (SEED_DIR / "tiny_policy.onnx").read_bytes()


def edited(seed: bytes, data: bytes) -> bytes:
    """``seed`` with a few byte edits anywhere and maybe a run of bytes spliced in."""
    r = Reader(data)
    out = _mutate(seed, r.edits(6))
    if r.u8() & 1:
        at, run = r.uint(3) % (len(out) + 1), r.chunk(16)
        out = out[:at] + run + out[at + len(run) :]
    return out


def _onnx_run(state: Any, edit: bytes) -> None:
    from flightstack.policy.onnx_selector import OnnxPolicySelector

    tmp, seed = state
    path = tmp / "model.onnx"
    path.write_bytes(edited(seed, edit))
    OnnxPolicySelector(path)


# --- flight log ----------------------------------------------------------------------------


def _log_setup(tmp: Path) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    from flightstack.app import plots

    plots.save_map_png = lambda target, *a, **k: target  # drawing is not decoding: skip it
    return tmp, (SEED_DIR / "small_flight.mcap").read_bytes()


def _log_run(state: Any, edit: bytes) -> None:
    from flightstack.app import plots
    from flightstack.app.replay import read_log

    tmp, seed = state
    path = tmp / "flight.mcap"
    path.write_bytes(edited(seed, edit))
    read_log(path)
    plots.plot_log(path, tmp / "map.png")


def _path_state(tmp: Path) -> Path:
    return tmp


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target(
            "mavlink-emulator",
            "sim_hil.servers.mavlink_server.MavlinkServer.feed (pymavlink parser + handlers)",
            _emulator_setup,
            fuzz_bytes(600),
            _emulator_run,
            teardown=lambda s: s.close(),
        ),
        Target(
            "mavlink-emulator-signed",
            "the same with a signing key and accept_from (255, 190): SigningParser",
            lambda tmp: _emulator_setup(tmp, FUZZ_KEY),
            fuzz_bytes(600),
            _emulator_run,
            teardown=lambda s: s.close(),
        ),
        Target(
            "mavlink-bridge",
            "firmware_bridge.mavlink: pymavlink UDP receive + MavlinkLink dispatch (MavlinkState)",
            _bridge_setup,
            fuzz_bytes(600),
            _bridge_run,
        ),
        Target(
            "mavlink-bridge-signed",
            "the same with a signing key: CheckedMAVLink",
            lambda tmp: _bridge_setup(tmp, FUZZ_KEY),
            fuzz_bytes(600),
            _bridge_run,
        ),
        Target(
            "crtp-emulator",
            "sim_hil.servers.crtp_server.CrtpServer.feed",
            _crtp_emulator_setup,
            fuzz_bytes(40),
            _crtp_emulator_run,
            teardown=lambda s: s.close(),
        ),
        Target(
            "crtp-bridge",
            "firmware_bridge.crazyflie.vehicle log blocks (cflib LogConfig), supervisor, console",
            _crtp_bridge_setup,
            fuzz_bytes(40),
            _crtp_bridge_run,
        ),
        Target(
            "can-emulator",
            "sim_hil.servers.can_node.CanRangeNode.poll on a virtual bus",
            _can_emulator_setup,
            fuzz_bytes(64),
            _can_emulator_run,
            teardown=_close_pair,
        ),
        Target(
            "can-bridge",
            "firmware_bridge.can.range_source.CanRangeSource.spin_once on a virtual bus",
            _can_bridge_setup,
            fuzz_bytes(64),
            _can_bridge_run,
            teardown=_close_pair,
        ),
        Target(
            "faults-toml",
            "sim_hil.faults.FaultConfig.from_toml",
            _path_state,
            fuzz_bytes(400),
            _faults_run,
        ),
        Target(
            "mission-toml",
            "flightstack.app.config.mission_from_table (MissionConfig.for_profile + overrides)",
            _mission_setup,
            fuzz_bytes(400),
            _mission_run,
        ),
        Target(
            "flight-toml",
            "flightstack.app.config.load_flight_config",
            _flight_setup,
            fuzz_bytes(400),
            _flight_run,
        ),
        Target(
            "onnx-model",
            "flightstack.policy.onnx_selector.OnnxPolicySelector (load, checks, trial run)",
            _onnx_setup,
            fuzz_bytes(64),
            _onnx_run,
            time_limit_s=5.0,
        ),
        Target(
            "flight-log",
            "flightstack.app.replay.read_log and flightstack.app.plots.plot_log (MCAP)",
            _log_setup,
            fuzz_bytes(64),
            _log_run,
            time_limit_s=5.0,
        ),
    )
}
