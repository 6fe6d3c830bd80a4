"""The emulated Crazyflie logs pitch with the real firmware's sign: positive nose-up.

``kalman_core.c`` externalizes ``-pitch`` of the right-handed (FLU) attitude, so when the
vehicle accelerates forward (nose down) ``stateEstimate.pitch`` and ``stabilizer.pitch`` are
negative, and positive when it brakes. The test flies the whole ``Simulator`` in lockstep over
raw CRTP-over-UDP (hover setpoints as cflib's MotionCommander sends them, a v2 log block).
"""

from __future__ import annotations

import math
import socket
import struct
from collections.abc import Iterator

import numpy as np
import pytest

from flightstack.core.types import Pose
from sim_hil.autopilot import AutopilotKind
from sim_hil.servers.crtp_server import LINK_OPENER, CrtpServer
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.world import World

pytestmark = pytest.mark.sil
P_LOG, P_GENERIC = 5, 7
LOG_FLOAT = 7
VARIABLES = ("stateEstimate.pitch", "stabilizer.pitch", "stateEstimate.roll", "stateEstimate.vx")
BLOCK = 9


def _header(port: int, channel: int) -> int:
    return (port << 4) | 0x0C | channel


class RawCrtp:
    """A bare CRTP-over-UDP client: one packet per datagram, as cflib's udp driver."""

    def __init__(self, endpoint: str) -> None:
        host, port = endpoint.removeprefix("udp://").rsplit(":", 1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect((host, int(port)))
        self.sock.settimeout(1.0)
        self.sock.send(LINK_OPENER)  # a link begins as cflib begins it

    def send(self, port: int, channel: int, payload: bytes) -> None:
        self.sock.send(bytes([_header(port, channel)]) + payload)

    def request(self, port: int, channel: int, payload: bytes, sim: Simulator) -> bytes:
        """Send, let the simulator answer, return the first reply on (port, channel)."""
        self.send(port, channel, payload)
        for _ in range(50):
            sim.step(0.002)
            for data in self.drain():
                if data[0] == _header(port, channel) and data[1:2] == payload[:1]:
                    return data[1:]
        raise AssertionError(f"no reply to {payload!r} on port {port} channel {channel}")

    def drain(self) -> list[bytes]:
        out = []
        self.sock.setblocking(False)
        try:
            while True:
                out.append(self.sock.recv(64))
        except BlockingIOError:
            pass
        finally:
            self.sock.settimeout(1.0)
        return out

    def hover(self, vx_m_s: float, z_m: float) -> None:
        """Generic commander type 10: body vx, vy (m/s), yaw rate (deg/s), absolute z (m)."""
        self.send(P_GENERIC, 0, bytes([10]) + struct.pack("<ffff", vx_m_s, 0.0, 0.0, z_m))


@pytest.fixture
def flight() -> Iterator[tuple[Simulator, RawCrtp]]:
    world = World(20.0, np.zeros((0, 2)), 0.1, Pose(0.0, 0.0, 0.0, 0.0), "default", "low")
    sim = Simulator(world, SimConfig(autopilot=AutopilotKind.CRAZYFLIE), np.random.default_rng(4))
    server = CrtpServer(sim.autopilot, "127.0.0.1", 0, sim.server_rng())
    sim.add_server(server)
    client = RawCrtp(server.endpoint)
    yield sim, client
    client.sock.close()
    sim.close()


def _toc_ids(client: RawCrtp, sim: Simulator) -> dict[str, int]:
    info = client.request(P_LOG, 0, b"\x03", sim)  # TOC info v2: [3, count u16, crc u32, ...]
    n = struct.unpack_from("<H", info, 1)[0]
    ids = {}
    for ident in range(n):
        item = client.request(P_LOG, 0, struct.pack("<BH", 2, ident), sim)
        group, name = item[4:].split(b"\0")[:2]
        ids[f"{group.decode()}.{name.decode()}"] = ident
    return ids


def _start_log(client: RawCrtp, sim: Simulator) -> None:
    ids = _toc_ids(client, sim)
    ops = b"".join(struct.pack("<BH", (LOG_FLOAT << 4) | LOG_FLOAT, ids[v]) for v in VARIABLES)
    assert client.request(P_LOG, 1, bytes([6, BLOCK]) + ops, sim) == bytes([6, BLOCK, 0])
    assert client.request(P_LOG, 1, bytes([8, BLOCK]) + struct.pack("<H", 10), sim)[2] == 0


def _fly(sim: Simulator, client: RawCrtp, vx: float, duration_s: float) -> list[dict[str, float]]:
    """Hover setpoints at 10 Hz for ``duration_s``; the log samples (with the true pitch)."""
    samples = []
    for i in range(round(duration_s / 0.01)):
        if i % 10 == 0:
            client.hover(vx, 0.5)
        sim.step(0.01)
        for data in client.drain():
            if data[0] != _header(P_LOG, 2) or data[1] != BLOCK:
                continue
            values = struct.unpack_from(f"<{len(VARIABLES)}f", data, 5)
            sample = dict(zip(VARIABLES, values, strict=True))
            sample["truth_pitch_deg"] = math.degrees(sim.state.pitch)
            samples.append(sample)
    return samples


def test_logged_pitch_is_negative_nose_down_when_accelerating_forward(
    flight: tuple[Simulator, RawCrtp],
) -> None:
    sim, client = flight
    _start_log(client, sim)
    _fly(sim, client, 0.0, 2.5)  # take off and settle at 0.5 m
    assert sim.state.z == pytest.approx(0.5, abs=0.1)
    accelerating = _fly(sim, client, 1.0, 0.4)
    braking = _fly(sim, client, 0.0, 0.6)
    assert len(accelerating) >= 30
    # Forward acceleration tilts the nose down; the firmware calls that negative pitch.
    nose_down = min(accelerating, key=lambda s: s["stateEstimate.pitch"])
    assert nose_down["stateEstimate.pitch"] < -3.0
    assert nose_down["truth_pitch_deg"] > 3.0  # FLU pitch is positive nose-down
    assert accelerating[-1]["stateEstimate.vx"] > 0.3
    nose_up = max(braking, key=lambda s: s["stateEstimate.pitch"])
    assert nose_up["stateEstimate.pitch"] > 3.0
    for s in accelerating + braking:
        assert s["stabilizer.pitch"] == s["stateEstimate.pitch"]
        assert s["stateEstimate.pitch"] == pytest.approx(-s["truth_pitch_deg"], abs=2.0)
        assert abs(s["stateEstimate.roll"]) < 1.0
