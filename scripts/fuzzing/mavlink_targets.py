"""MAVLink fuzz targets: the emulator's server and the bridge, plain and signed.

Inputs are MAVLink 2 packets packed with a correct CRC (and, with a key, a signature) around
a random payload, then sometimes edited, so the fuzzing reaches the message handlers and not
only the checksum test. The emulator's ``MavlinkServer.feed`` gets them as UDP datagrams; the
bridge's pymavlink connection is fed from memory (no socket) and dispatched as
``MavlinkVehicle`` does.
"""

from __future__ import annotations

import hashlib
import itertools
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np

from fuzzing.harness import Reader, Target, fuzz_bytes, mutate, reraise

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
        out += mutate(packet, r.edits(3)) if mode == 1 else packet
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
    server._errors.report = reraise  # type: ignore[method-assign]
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


TARGETS: tuple[Target, ...] = (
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
)
"""This family's targets, in ``--decoder all`` order: mavlink-emulator,
mavlink-emulator-signed, mavlink-bridge, mavlink-bridge-signed."""
