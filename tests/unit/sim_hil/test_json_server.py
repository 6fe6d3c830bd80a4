"""The JSON physics server over UDP on loopback, with a stand-in for ArduPilot's SITL."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from flightstack.core.types import Pose
from sim_hil.json_physics import JsonPhysics, PhysicsConfig
from sim_hil.json_protocol import encode_servo_packet
from sim_hil.json_server import PhysicsServer
from sim_hil.world import World


def _world() -> World:
    return World(20.0, np.zeros((0, 2)), 0.25, Pose(0.5, -1.0, 0.0, 0.0), "default", "medium", 0)


def test_one_reply_per_packet_to_the_sender_in_lockstep() -> None:
    server = PhysicsServer(JsonPhysics(_world(), PhysicsConfig()), "127.0.0.1", 0)
    stop = threading.Event()
    thread = threading.Thread(target=server.serve, args=(stop,), daemon=True)
    thread.start()
    port = int(server.endpoint.rsplit(":", 1)[1])
    sitl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sitl.settimeout(5.0)
    try:
        sitl.sendto(b"garbage", ("127.0.0.1", port))
        stamps = []
        for count in range(1, 201):
            sitl.sendto(encode_servo_packet(400, count, [1000] * 16), ("127.0.0.1", port))
            reply = json.loads(sitl.recv(4096))
            stamps.append(reply["timestamp"])
        sitl.sendto(encode_servo_packet(400, 200, [1000] * 16), ("127.0.0.1", port))  # resend
        assert json.loads(sitl.recv(4096))["timestamp"] == stamps[-1]
    finally:
        stop.set()
        thread.join(timeout=5.0)
        sitl.close()
        server.close()
    assert stamps == pytest.approx([i / 400 for i in range(1, 201)])
    stats = server.stats()
    assert (stats["frames"], stats["resends"], stats["malformed"]) == (200, 1, 1)
    assert stats["frames_per_s"] > 0


def test_physics_command_line_serves_and_writes_ground_truth(tmp_path: Path) -> None:
    world = tmp_path / "world.json"
    _world().save(world)
    gt = tmp_path / "gt.json"
    cmd = [sys.executable, "-m", "sim_hil", "physics", "--autopilot", "arducopter", "--world",
           str(world), "--port", "0", "--ground-truth", str(gt), "--duration", "0.5"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline().split()
        assert first[:2] == ["serving", "json"]
        port = int(first[2].rsplit(":", 1)[1])
        lines = [proc.stdout.readline().strip() for _ in range(2)]
        assert lines[0].startswith("world default/medium")
        assert lines[1] == "ready"
        sitl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sitl.settimeout(5.0)
        for count in range(1, 201):  # 0.5 s at 400 Hz: the --duration
            sitl.sendto(encode_servo_packet(400, count, [1000] * 16), ("127.0.0.1", port))
            sitl.recv(4096)
        sitl.close()
        out, _ = proc.communicate(timeout=30.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
    assert "stopped at t=0.50 s" in out
    data = json.loads(gt.read_text())
    assert data["autopilot"] == "arducopter-sitl"
    assert data["summary"]["physics_frames"] == 200
    assert data["crashed"] is False


def test_a_busy_port_is_a_clear_error() -> None:
    from flightstack.core.errors import ConfigError

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=f"cannot bind UDP 127.0.0.1:{port}"):
            PhysicsServer(JsonPhysics(_world(), PhysicsConfig()), "127.0.0.1", port)
