"""A signed MAVLink link end to end: the emulator as a process, the bridge, and an intruder.

``python -m sim_hil serve --signing-key HEX --accept-from 255:191`` and a ``MavlinkVehicle``
with the same key: the bridge connects, the vehicle becomes ready and arms. Meanwhile an
intruder sends both sides unsigned, wrongly signed and replayed packets (and, to the emulator,
correctly signed ones from foreign ids); each side must count every one by kind and act on
none. The emulator's counters come from the ``stats mavlink ...`` line it prints on exit; the
key must appear in none of its output.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from firmware_bridge.mavlink.signing import wall_timestamp
from firmware_bridge.mavlink.vehicle import MavlinkVehicle

pytestmark = pytest.mark.sil
REPO = Path(__file__).resolve().parents[2]
KEY = bytes(range(7, 39))
N = 5  # intruder packets of each kind


class _Capture:
    def __init__(self) -> None:
        self.data = b""

    def write(self, data: bytes) -> None:
        self.data = bytes(data)


def _packer(key: bytes | None, src: tuple[int, int], stamp: int | None = None) -> Any:
    out = _Capture()
    mav = mavlink2.MAVLink(out, *src)
    mav.out = out
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.link_id = 9
        mav.signing.timestamp = wall_timestamp() if stamp is None else stamp
    return mav


def _disarm(mav: Any) -> bytes:
    mav.command_long_send(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)  # forced disarm
    return bytes(mav.out.data)


def _heartbeat(mav: Any) -> bytes:
    mav.heartbeat_send(2, 3, 0, 0, 4)
    return bytes(mav.out.data)


def _intrude(
    sock: socket.socket, dest: tuple[str, int], src: tuple[int, int], foreign: bool
) -> None:
    """N of each: unsigned, another key, replayed (a genuine packet sent N + 1 times)."""
    for _ in range(N):
        sock.sendto(_disarm(_packer(None, src)), dest)
        sock.sendto(_disarm(_packer(bytes(32), src)), dest)
    genuine = _heartbeat(_packer(KEY, src))
    for _ in range(N + 1):
        sock.sendto(genuine, dest)
    if foreign:  # correctly signed, from ids the emulator must not obey
        for i in range(N):
            sock.sendto(_disarm(_packer(KEY, (200, 1 + i))), dest)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_signed_link_refuses_and_counts_every_intruder_packet_on_both_sides(
    tmp_path: Path,
) -> None:
    port = _free_port()
    cmd = [sys.executable, "-m", "sim_hil", "serve", "--profile", "arena", "--density", "low",
           "--seed", "1", "--speedup", "2", "--mavlink", f"udpout:127.0.0.1:{port}",
           "--signing-key", KEY.hex(), "--accept-from", "255:191", "--duration", "120"]  # fmt: skip
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    lines: list[str] = []
    pump = threading.Thread(target=lambda: lines.extend(proc.stdout or []), daemon=True)
    pump.start()
    key_file = tmp_path / "key"
    key_file.write_bytes(KEY)
    vehicle = MavlinkVehicle(f"udpin:127.0.0.1:{port}", signing_key_file=key_file)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        vehicle.connect(timeout_s=30.0)
        vehicle.link.wait_ready(60.0)
        (emulator_addr,) = vehicle.io._conn.clients  # where the emulator sends from
        _intrude(sock, emulator_addr, (255, 191), foreign=True)
        _intrude(sock, ("127.0.0.1", port), (1, 1), foreign=False)
        vehicle.action.arm(timeout_s=10.0)
        time.sleep(1.0)
        state = vehicle.telemetry.state()
        assert state is not None
        assert state.armed  # no intruder's disarm got through
        bridge = vehicle.link.stats()
        vehicle.action.disarm(timeout_s=10.0)
    finally:
        sock.close()
        vehicle.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20.0)
        pump.join(timeout=5.0)
        if proc.stdout is not None:
            proc.stdout.close()
    stats_line = next(line for line in lines if line.startswith("stats mavlink "))
    emulator = json.loads(stats_line.split(" ", 3)[3])
    assert emulator["unsigned"] == N
    assert emulator["bad_signature"] == N
    assert emulator["replayed"] == N
    assert emulator["foreign_sender"] == N
    assert emulator.get("rx_messages", 0) > 10  # the bridge's own packets were handled
    assert bridge.get("unsigned") == N
    assert bridge.get("bad_signature") == N
    assert bridge.get("replayed") == N
    output = "".join(lines)
    assert KEY.hex() not in output
    assert KEY.hex() not in " ".join(str(a) for a in vehicle.config.__dict__.values())
