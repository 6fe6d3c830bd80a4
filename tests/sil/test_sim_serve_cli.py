"""``python -m sim_hil serve`` as a process: bound endpoints, ``ready``, mocap, signing, stats.

The emulator prints ``serving KIND ENDPOINT`` per endpoint with the port it really bound (so
port 0 works), ``ready`` when the loop starts and ``stats KIND ENDPOINT {json}`` at the end.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from flightstack.core.errors import ConfigError
from sim_hil.__main__ import load_signing_key

mavutil.set_dialect("ardupilotmega")
M = mavutil.mavlink
pytestmark = pytest.mark.sil
REPO = Path(__file__).resolve().parents[2]
KEY = bytes(range(100, 132))
MOCAP = struct.Struct("<4sI7d")
REFUSAL = "PreArm: mocap/position not available"


class Serve:
    """A ``sim_hil serve`` child process and the lines it printed."""

    def __init__(self, *args: str) -> None:
        cmd = [sys.executable, "-m", "sim_hil", "serve", "--profile", "arena", "--seed", "3",
               "--speedup", "1", *args]  # fmt: skip
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)  # fmt: skip
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._pump = threading.Thread(target=self._read, daemon=True)
        self._pump.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def until(self, cond: Callable[[str], bool], timeout_s: float = 30.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            if line is None:
                break
            self.lines.append(line)
            if cond(line):
                return line
        raise AssertionError(f"emulator output so far: {self.lines}")

    def endpoints(self) -> dict[str, list[str]]:
        self.until(lambda line: line == "ready")
        out: dict[str, list[str]] = {}
        for line in self.lines:
            if line.startswith("serving "):
                _, kind, endpoint = line.split(" ")
                out.setdefault(kind, []).append(endpoint)
        return out

    def stop(self) -> dict[str, dict[str, int]]:
        """SIGTERM; the ``stats`` lines by endpoint."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=20)
        self._pump.join(timeout=5)
        while not self._queue.empty():
            line = self._queue.get_nowait()
            if line is not None:
                self.lines.append(line)
        stats = {}
        for line in self.lines:
            if line.startswith("stats "):
                _, _kind, endpoint, blob = line.split(" ", 3)
                stats[endpoint] = json.loads(blob)
        return stats

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


@pytest.fixture
def serve() -> Iterator[Callable[..., Serve]]:
    started: list[Serve] = []

    def start(*args: str) -> Serve:
        started.append(Serve(*args))
        return started[-1]

    yield start
    for proc in started:
        proc.kill()


def _gcs(endpoint: str, key: bytes | None = None) -> Any:
    port = int(endpoint.rsplit(":", 1)[1])
    assert port != 0
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                      source_component=190)  # fmt: skip
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return conn


def _wait(conn: Any, cond: Callable[[Any], bool], timeout_s: float = 5.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_msg()
        if msg is None:
            time.sleep(0.002)
        elif cond(msg):
            return msg
    return None


def test_port_zero_endpoints_are_printed_bound_and_serve(
    serve: Callable[..., Serve], tmp_path: Path
) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as mocap:
        mocap.bind(("127.0.0.1", 0))
        mocap.settimeout(5.0)
        mocap_url = f"udp://127.0.0.1:{mocap.getsockname()[1]}"
        emu = serve("--mavlink", "udpin:127.0.0.1:0", "--mavlink", "udpin:127.0.0.1:0",
                    "--crtp", "udp://127.0.0.1:0", "--no-internal-mocap",
                    "--mocap", mocap_url)  # fmt: skip
        endpoints = emu.endpoints()
        assert [line.split(" ")[0] for line in emu.lines[-2:]] == ["world", "ready"]
        assert len(set(endpoints["mavlink"])) == 2
        assert endpoints["mocap"] == [mocap_url]
        (crtp,) = endpoints["crtp"]
        host, port = crtp.removeprefix("udp://").rsplit(":", 1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.settimeout(5.0)
            probe.sendto(b"\xff", (host, int(port)))  # cflib's scan probe
            assert probe.recv(16) == b"\xff"
        frames = [MOCAP.unpack(mocap.recv(256)) for _ in range(20)]
        assert all(f[0] == b"MOCP" for f in frames)
        assert [f[1] for f in frames] == list(range(frames[0][1], frames[0][1] + 20))
        assert 0.15 < frames[-1][2] - frames[0][2] < 0.3  # 100 Hz on the vehicle clock
        conns = [_gcs(e) for e in endpoints["mavlink"]]
        try:
            for conn in conns:
                assert _wait(conn, lambda m: m.get_type() == "HEARTBEAT") is not None
            # No mocap reaches the autopilot: arming is refused, and both endpoints say why.
            conns[0].mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                           1, 0, 0, 0, 0, 0, 0)  # fmt: skip
            for conn in conns:
                text = _wait(conn, lambda m: m.get_type() == "STATUSTEXT" and m.text == REFUSAL)
                assert text is not None
        finally:
            for conn in conns:
                conn.close()
        stats = emu.stop()
    assert emu.proc.returncode == 0
    assert stats[mocap_url]["tx_frames"] >= 20
    assert "handler_error" not in stats[crtp]


def test_signing_key_file_signs_every_endpoint_and_ignores_a_wrong_key(
    serve: Callable[..., Serve], tmp_path: Path
) -> None:
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(KEY.hex() + "\n")
    emu = serve("--mavlink", "udpin:127.0.0.1:0", "--signing-key", str(key_file))
    (endpoint,) = emu.endpoints()["mavlink"]
    good, bad = _gcs(endpoint, KEY), _gcs(endpoint, bytes(32))
    try:
        hb = _wait(good, lambda m: m.get_type() == "HEARTBEAT")
        assert hb is not None
        assert hb.get_signed()
        version_id = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        good.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, version_id, 0, 0, 0, 0, 0, 0)
        ack = _wait(good, lambda m: m.get_type() == "COMMAND_ACK")
        assert ack is not None
        assert ack.result == M.MAV_RESULT_ACCEPTED
        for _ in range(3):
            bad.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        assert _wait(bad, lambda m: m.get_type() == "COMMAND_ACK", timeout_s=1.0) is None
    finally:
        good.close()
        bad.close()
    stats = emu.stop()[endpoint]
    assert emu.proc.returncode == 0
    assert stats["bad_signature"] >= 4  # the wrong key's heartbeat and three commands
    assert stats.get("unsupported_command", 0) == 0


def test_a_bad_signing_key_is_refused_without_echoing_it(
    serve: Callable[..., Serve], tmp_path: Path
) -> None:
    emu = serve("--mavlink", "udpin:127.0.0.1:0", "--signing-key", "ab" * 31)
    assert emu.proc.wait(timeout=30) == 2
    emu.stop()
    assert any("--signing-key" in line for line in emu.lines)
    assert not any("ab" * 31 in line for line in emu.lines)


def test_signing_key_forms(tmp_path: Path) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    assert load_signing_key(str(raw)) == KEY
    hex_file = tmp_path / "hex.key"
    hex_file.write_text(f"  {KEY.hex().upper()}\n")
    assert load_signing_key(str(hex_file)) == KEY
    assert load_signing_key(KEY.hex()) == KEY
    short = tmp_path / "short.key"
    short.write_bytes(KEY[:31])
    for bad in (str(short), str(tmp_path / "missing.key"), "zz" * 32, KEY.hex()[:-2]):
        with pytest.raises(ConfigError, match="signing-key"):
            load_signing_key(bad)
