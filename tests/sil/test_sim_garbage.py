"""Robustness: garbage, truncated, corrupted and out-of-range input to every server.

Each server gets a few thousand bad packets; they must be counted in ``stats`` and dropped,
no poll may stall, and a real client must still be served afterwards.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import threading
import time
import uuid
from typing import Any

import can
import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_hil.autopilot import Autopilot, AutopilotKind
from sim_hil.sensors import MultiRangerReading
from sim_hil.servers.can_node import CanRangeNode
from sim_hil.servers.crtp_server import LINK_OPENER, CrtpServer
from sim_hil.servers.mavlink_server import MavlinkServer

pytestmark = pytest.mark.sil
N_RANDOM = 3000
MAX_POLL_S = 0.25


class _Buf:
    def __init__(self) -> None:
        self.data = b""

    def write(self, b: bytes) -> None:
        self.data = bytes(b)


def _packer(srcsys: int = 255, key: bytes | None = None) -> tuple[Any, _Buf]:
    buf = _Buf()
    mav = mavlink2.MAVLink(buf, srcsys, 190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1_420_070_400) * 100_000)
    return mav, buf


def _pack(mav: Any, buf: _Buf, msg: Any) -> bytes:
    mav.send(msg)
    return buf.data


def _mavlink_garbage(rng: np.random.Generator, key: bytes) -> list[bytes]:
    mav, buf = _packer()
    signed, sbuf = _packer(key=bytes(32))  # wrong key
    good = _pack(mav, buf, mav.heartbeat_encode(6, 8, 0, 0, 0))
    out = [rng.bytes(int(rng.integers(0, 300))) for _ in range(N_RANDOM)]
    out += [good[: int(rng.integers(1, len(good)))] for _ in range(200)]  # truncated
    for _ in range(200):  # one flipped payload byte -> bad CRC
        bad = bytearray(good)
        bad[int(rng.integers(10, len(bad) - 2))] ^= 0xFF
        out.append(bytes(bad))
    unknown = bytearray(good)
    unknown[7:10] = (0xFFFFF0).to_bytes(3, "little")  # a message id no dialect has
    out += [bytes(unknown)] * 50
    nan_target = mav.set_position_target_local_ned_encode(
        0, 1, 1, 1, 0b110111111000, math.nan, 0, -1, 0, 0, 0, 0, 0, 0, 0, 0
    )
    far_target = mav.set_position_target_local_ned_encode(
        0, 1, 1, 1, 0b110111111000, 1e9, 0, -1, 0, 0, 0, 0, 0, 0, 0, 0
    )
    nan_mocap = mav.att_pos_mocap_encode(0, [math.nan, 0, 0, 0], 0, 0, 0)
    bad_origin = mav.set_gps_global_origin_encode(1, 2_000_000_000, 0, 0)
    nan_param = mav.param_set_encode(1, 1, b"WPNAV_SPEED", math.nan, 9)
    for msg in (nan_target, far_target, nan_mocap, bad_origin, nan_param):
        out += [_pack(mav, buf, msg)] * 20
    out += [_pack(signed, sbuf, signed.heartbeat_encode(6, 8, 0, 0, 0))] * 20  # bad signature
    return out


@pytest.mark.parametrize("signing", [False, True])
def test_mavlink_survives_garbage_and_keeps_serving(signing: bool) -> None:
    rng = np.random.default_rng(21)
    key = bytes(range(32))
    ap = Autopilot(AutopilotKind.ARDUCOPTER)
    server = MavlinkServer(ap, "udpin:127.0.0.1:0", rng, signing_key=key if signing else None)
    port = int(server.endpoint.rsplit(":", 1)[1])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t, slowest = 0.0, 0.0
    try:
        for i, datagram in enumerate(_mavlink_garbage(rng, key)):
            sock.sendto(datagram, ("127.0.0.1", port))
            if i % 50 == 0:
                t += 0.01
                ap.tick(t)
                start = time.monotonic()
                server.poll(t)
                slowest = max(slowest, time.monotonic() - start)
        for _ in range(50):
            t += 0.01
            ap.tick(t)
            server.poll(t)
        st = server.stats
        assert st["bad_prefix"] > 1000
        assert st["truncated"] >= 150
        assert st["unknown_id"] >= 1
        assert st["bad_crc"] >= 150
        if signing:
            assert st["unsigned"] == 100  # the 5 x 20 unsigned bad-value packets
            assert st["bad_signature"] == 20  # the 20 packets signed with another key
        else:
            assert st["bad_setpoint"] == 40
            assert st["bad_pose"] == 20
            assert st["out_of_range"] == 20
            assert st["non_finite"] == 20
        assert slowest < MAX_POLL_S
        _still_serves(server, ap, port, t, key if signing else None)
    finally:
        sock.close()
        server.close()


def _still_serves(
    server: MavlinkServer, ap: Autopilot, port: int, t: float, key: bytes | None
) -> None:
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    try:
        conn.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        for _ in range(300):
            t += 0.01
            ap.tick(t)
            server.poll(t)
            msg = conn.recv_match(type="COMMAND_ACK", blocking=False)
            if msg is not None:
                assert msg.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
                assert msg.target_system == 250
                return
            time.sleep(0.001)
        raise AssertionError(f"no COMMAND_ACK after the garbage; stats {server.stats}")
    finally:
        conn.close()


def _crtp_garbage(rng: np.random.Generator) -> list[bytes]:
    out = [rng.bytes(int(rng.integers(0, 40))) for _ in range(N_RANDOM)]
    nan = struct.pack("<f", math.nan)
    out += [bytes([0x7C, 7]) + nan * 4] * 20  # position setpoint with NaN
    out += [bytes([0x7C, 10]) + struct.pack("<ffff", 1e6, 0, 0, 0.3)] * 20  # absurd hover
    out += [bytes([0x8C, 12, 0, 0, 0]) + nan * 5] * 20  # GO_TO_2 with NaN
    out += [bytes([0x8C, 7])] * 20  # truncated takeoff
    out += [bytes([0x6C]) + nan * 3] * 20  # extpos NaN
    out += [bytes([0x5D, 6, 1]) + b"\x07\xff\xff"] * 20  # log block with an unknown variable
    out += [bytes([0xAC, 1, 2])] * 20  # port 10: unknown
    out += [b"\x3c" + bytes(40)] * 20  # oversize
    return out


def _serve_in_background(ap: Autopilot, server: CrtpServer, stop: threading.Event) -> None:
    t0 = time.monotonic()
    while not stop.is_set():
        t = time.monotonic() - t0 + 100.0
        ap.tick(t)
        server.poll(t)
        time.sleep(0.001)


def _cflib_connects(uri: str, timeout_s: float = 10.0) -> None:
    """cflib's full connect (TOCs and every param) within a deadline, then close."""
    import cflib.crtp
    from cflib.crazyflie import Crazyflie

    cflib.crtp.init_drivers()
    cf = Crazyflie()
    done = threading.Event()
    cf.fully_connected.add_callback(lambda uri: done.set())
    cf.open_link(uri)
    try:
        assert done.wait(timeout_s), "cflib did not finish connecting"
    finally:
        cf.close_link()


def test_crtp_survives_garbage_and_cflib_still_connects() -> None:
    rng = np.random.default_rng(22)
    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    server = CrtpServer(ap, "127.0.0.1", 0, rng)
    port = int(server.endpoint.rsplit(":", 1)[1])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    t, slowest = 0.0, 0.0
    try:
        # open the link as cflib does, so the garbage comes from the client and reaches the
        # handlers (a stranger's is dropped unread: test_telemetry_scale)
        sock.sendto(LINK_OPENER, ("127.0.0.1", port))
        for i, datagram in enumerate(_crtp_garbage(rng)):
            sock.sendto(datagram, ("127.0.0.1", port))
            if i % 50 == 0:
                t += 0.01
                ap.tick(t)
                start = time.monotonic()
                server.poll(t)
                slowest = max(slowest, time.monotonic() - start)
                while True:  # drain the replies sent to us
                    try:
                        sock.recv(64)
                    except BlockingIOError:
                        break
        ap.tick(t + 0.01)
        server.poll(t + 0.01)
        st = server.stats
        assert st["bad_packet"] >= 100
        assert st["bad_length"] >= 20
        assert st["unknown_port"] >= 20
        assert slowest < MAX_POLL_S
        stop = threading.Event()
        loop = threading.Thread(target=_serve_in_background, args=(ap, server, stop), daemon=True)
        loop.start()
        try:
            _cflib_connects(server.endpoint)
        finally:
            stop.set()
            loop.join(timeout=2.0)
    finally:
        sock.close()
        server.close()


def test_can_node_ignores_foreign_frames() -> None:
    channel = f"garbage-{uuid.uuid4().hex[:8]}"
    rng = np.random.default_rng(23)
    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    node = CanRangeNode(ap, f"virtual:{channel}", rng)
    noise = can.Bus(interface="virtual", channel=channel)
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        for i in range(2000):
            extended = bool(rng.integers(0, 2))
            ident = int(rng.integers(0, 1 << (29 if extended else 11)))
            data = rng.bytes(int(rng.integers(0, 9)))
            noise.send(can.Message(arbitration_id=ident, is_extended_id=extended, data=data))
            if i % 100 == 0:
                t = 0.05 * (i // 100 + 1)
                ap.tick(t)
                ap.set_ranges(MultiRangerReading(1.0, 1.0, 1.0, 1.0, 1.0), t)
                node.poll(t)
        assert node.stats["rx_frames"] >= 1900
        assert node.stats["ignored_frames"] >= 900
        assert node.stats["tx_transfers"] >= 20  # kept publishing throughout
        seen = 0
        while listener.recv(timeout=0.0) is not None:
            seen += 1
        assert seen > 2000  # the noise plus our multi-frame measurements
    finally:
        noise.shutdown()
        listener.shutdown()
        node.close()
