"""MAVLink 2 signing on the bridge: each kind of refused packet is dropped and counted.

The bridge's own receive path (pymavlink's UDP ``recv_msg`` on a connection carrying our codec,
then ``MavlinkLink``'s dispatch) is fed datagrams from memory; the vehicle side packs with
pymavlink's own signing. A loopback test checks the same over a real UDP socket.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from firmware_bridge.mavlink.connection import install_codec
from firmware_bridge.mavlink.link import _drain
from firmware_bridge.mavlink.signing import wall_timestamp
from firmware_bridge.mavlink.vehicle import MavlinkVehicle

KEY = bytes(range(32))
OTHER_KEY = bytes(32)
MINUTE = 60 * 100_000


class _Capture:
    def __init__(self) -> None:
        self.data = b""

    def write(self, data: bytes) -> None:
        self.data = bytes(data)


class _Datagrams(mavutil.mavfile):  # type: ignore[misc]
    recv_msg = mavutil.mavudp.recv_msg

    def __init__(self) -> None:
        super().__init__(None, "test", source_system=255, source_component=191)
        self.pending: list[bytes] = []

    def recv(self, n: int | None = None) -> bytes:
        return self.pending.pop(0) if self.pending else b""


def _autopilot(key: bytes | None, stamp: int | None = None, src: tuple[int, int] = (1, 1)) -> Any:
    out = _Capture()
    mav = mavlink2.MAVLink(out, *src)
    mav.out = out
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.timestamp = wall_timestamp() if stamp is None else stamp
    return mav


def _heartbeat(mav: Any) -> bytes:
    mav.heartbeat_send(2, 3, 0x81, 4, 4)  # quadrotor, ArduPilot, armed GUIDED, active
    return bytes(mav.out.data)


def _position(mav: Any, x: float) -> bytes:
    mav.local_position_ned_send(1000, x, 0.0, -1.0, 0.0, 0.0, 0.0)
    return bytes(mav.out.data)


def _bridge(key: bytes | None = KEY) -> tuple[MavlinkVehicle, Any]:
    vehicle = MavlinkVehicle("udpin:127.0.0.1:9")  # never opened
    conn = _Datagrams()
    install_codec(conn, 255, 191, key, 1)
    return vehicle, conn


def _feed(vehicle: MavlinkVehicle, conn: Any, *datagrams: bytes) -> None:
    conn.pending.extend(datagrams)
    for msg in _drain(conn):
        vehicle.io._dispatch(msg)


def test_signed_packets_from_the_vehicle_are_used() -> None:
    vehicle, conn = _bridge()
    ap = _autopilot(KEY)
    _feed(vehicle, conn, _heartbeat(ap), _position(ap, 2.0))
    assert vehicle.state.target == (1, 1)
    pose = vehicle.telemetry.pose()
    assert pose is not None
    assert abs(pose.y - 2.0) < 1e-6
    assert vehicle.link.stats() == {}


def test_unsigned_wrongly_signed_and_replayed_packets_are_counted_apart() -> None:
    vehicle, conn = _bridge()
    ap = _autopilot(KEY)
    first = _heartbeat(ap)
    _feed(vehicle, conn, first)
    _feed(vehicle, conn, _position(_autopilot(None), 5.0))  # unsigned
    _feed(vehicle, conn, _position(_autopilot(OTHER_KEY), 6.0))  # another key
    _feed(vehicle, conn, first)  # replayed: the same timestamp again
    _feed(vehicle, conn, _position(_autopilot(KEY, wall_timestamp() - 2 * MINUTE, (1, 2)), 7.0))
    assert vehicle.link.stats() == {"unsigned": 1, "bad_signature": 1, "replayed": 2}
    assert vehicle.telemetry.pose() is None  # none of the refused positions got through


def test_a_forged_future_timestamp_does_not_block_the_vehicle() -> None:
    vehicle, conn = _bridge()
    _feed(vehicle, conn, _heartbeat(_autopilot(OTHER_KEY, wall_timestamp() + 1000 * MINUTE)))
    _feed(vehicle, conn, _heartbeat(_autopilot(KEY)))
    assert vehicle.link.stats() == {"bad_signature": 1}
    assert vehicle.state.target == (1, 1)


def test_without_a_key_packets_from_other_senders_are_counted() -> None:
    vehicle, conn = _bridge(key=None)
    _feed(vehicle, conn, _heartbeat(_autopilot(None)), _position(_autopilot(None, src=(7, 1)), 1))
    assert vehicle.state.target == (1, 1)
    assert vehicle.link.stats() == {"not_from_vehicle": 1}


def test_refusals_are_counted_over_a_real_udp_link(tmp_path: Path) -> None:
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    vehicle = MavlinkVehicle(f"udpin:127.0.0.1:{port}", signing_key_file=key_file)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        vehicle.io.open(2.0)
        ap = _autopilot(KEY)
        good = _heartbeat(ap)
        for packet in (good, _heartbeat(_autopilot(None)), _heartbeat(_autopilot(OTHER_KEY)), good):
            sock.sendto(packet, ("127.0.0.1", port))
        deadline = time.monotonic() + 5.0
        want = {"unsigned": 1, "bad_signature": 1, "replayed": 1}
        while vehicle.link.stats() != want and time.monotonic() < deadline:
            time.sleep(0.02)
        assert vehicle.link.stats() == want
        assert vehicle.io.wait_heartbeat(0.0)
    finally:
        sock.close()
        vehicle.io.close()
