"""The emulator's UDP mocap stream, decoded from a raw socket with the documented format.

Format (``sim_hil.servers.mocap_stream``, ``firmware_bridge.mocap.sim_source``): 64 bytes,
little-endian ``<4sI7d``: b"MOCP", uint32 sequence, float64 t (vehicle clock, s), x, y, z (ENU,
m), roll, pitch, yaw (rad).
"""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Iterator

import numpy as np
import pytest

from firmware_bridge.mocap.sim_source import SimMocapSource, decode_datagram
from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose
from sim_hil.servers.mocap_stream import MocapStream, encode_frame
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.vehicle_sensors import MocapConfig, MocapSample
from sim_hil.world import World

pytestmark = pytest.mark.sil
FORMAT = struct.Struct("<4sI7d")
START = Pose(1.5, -2.0, 0.0, 0.7)


@pytest.fixture
def listener() -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    yield sock
    sock.close()


def _drain(sock: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(256))
        except BlockingIOError:
            return out


def _run(
    mocap: MocapConfig, sock: socket.socket, duration_s: float
) -> tuple[Simulator, list[tuple[float, bytes]]]:
    """Fly nothing for ``duration_s``; the datagrams with the vehicle time they arrived."""
    world = World(20.0, np.zeros((0, 2)), 0.1, START, "default", "low")
    sim = Simulator(world, SimConfig(mocap=mocap), np.random.default_rng(8))
    stream = MocapStream(f"udp://127.0.0.1:{sock.getsockname()[1]}")
    sim.add_server(stream)
    sim.add_mocap_listener(stream.publish)
    got: list[tuple[float, bytes]] = []
    for _ in range(round(duration_s / 0.002)):
        sim.step(0.002)
        got.extend((sim.time_s, d) for d in _drain(sock))
    assert stream.sent == len(got) == sim.mocap.delivered
    sim.close()
    return sim, got


def test_frames_are_100_hz_vehicle_clock_stamped_noisy_and_delayed(listener: socket.socket) -> None:
    mocap = MocapConfig(position_noise_m=0.01, latency_s=0.03, latency_jitter_s=0.0,
                        dropout_fraction=0.0)  # fmt: skip
    _sim, got = _run(mocap, listener, 2.0)
    assert 195 <= len(got) <= 198  # 100 Hz; the last 30 ms still in flight
    decoded = [FORMAT.unpack(d) for _, d in got]
    assert all(len(d) == 64 and d[:4] == b"MOCP" for _, d in got)
    seqs = [d[1] for d in decoded]
    assert seqs == list(range(len(got)))
    stamps = np.array([d[2] for d in decoded])
    assert stamps[0] == pytest.approx(0.002)  # the first tick, then every 10 ms
    assert np.allclose(np.diff(stamps[1:]), 0.01, atol=1e-9)  # capture time, vehicle clock
    arrival = np.array([t for t, _ in got])
    assert np.allclose(arrival - stamps, 0.03, atol=0.0021)  # latency, to the 2 ms tick
    xyz = np.array([d[3:6] for d in decoded])
    assert np.allclose(xyz.mean(axis=0), (START.x, START.y, 0.0), atol=0.003)
    assert 0.008 < float(xyz[:, 0].std()) < 0.012  # the configured noise
    assert all(d[6:8] == (0.0, 0.0) for d in decoded)  # level on the ground
    assert np.allclose([d[8] for d in decoded], START.yaw, atol=0.02)


def test_dropouts_and_loss_windows_are_never_sent(listener: socket.socket) -> None:
    mocap = MocapConfig(dropout_fraction=0.2, burst_mean_frames=2.0, loss_windows=((1.0, 1.5),))
    sim, got = _run(mocap, listener, 3.0)
    stamps = np.array([FORMAT.unpack(d)[2] for _, d in got])
    assert not np.any((stamps >= 1.0) & (stamps < 1.5))
    assert sim.mocap.dropped > 50 + 20  # the window's 50 frames plus random bursts
    in_flight = sim.mocap.frames - sim.mocap.dropped - len(got)
    assert 0 <= in_flight <= 2  # captured, not yet delivered (10 ms latency)
    seqs = [FORMAT.unpack(d)[1] for _, d in got]
    assert seqs == list(range(len(got)))  # the sequence counts datagrams sent


def test_the_client_decoder_reads_the_same_pose(listener: socket.socket) -> None:
    pose = Pose(1.0, -2.5, 0.75, -1.25, 0.05, -0.1, 12.34)
    data = encode_frame(2**32 + 7, pose)
    assert len(data) == 64
    assert FORMAT.unpack(data) == (b"MOCP", 7, 12.34, 1.0, -2.5, 0.75, 0.05, -0.1, -1.25)
    decoded = decode_datagram(data, received_s=99.0)
    assert decoded is not None
    seq, got = decoded
    assert seq == 7
    assert (got.x, got.y, got.z, got.roll, got.pitch, got.yaw) == (1.0, -2.5, 0.75, 0.05, -0.1,
                                                                   -1.25)  # fmt: skip


BAD_URLS = ["udp://127.0.0.1", "tcp://127.0.0.1:5000", "udp://:5000", "udp://127.0.0.1:0",
            "127.0.0.1:5000", "udp://127.0.0.1:99999"]  # fmt: skip


@pytest.mark.parametrize("url", BAD_URLS)
def test_bad_urls_are_config_errors(url: str) -> None:
    with pytest.raises(ConfigError):
        MocapStream(url)


def test_a_closed_stream_sends_nothing(listener: socket.socket) -> None:
    stream = MocapStream(f"udp://localhost:{listener.getsockname()[1]}")
    assert stream.endpoint.startswith("udp://localhost:")
    stream.close()
    stream.publish(MocapSample(Pose(0.0, 0.0, 0.0), 0.0))
    stream.poll(1.0)
    assert stream.sent == 0
    assert not _drain(listener)


def test_the_flight_stack_source_receives_the_stream() -> None:
    source = SimMocapSource("udp://127.0.0.1:0")
    try:
        world = World(20.0, np.zeros((0, 2)), 0.1, START, "default", "low")
        sim = Simulator(world, SimConfig(internal_mocap=False), np.random.default_rng(9))
        stream = MocapStream(f"udp://127.0.0.1:{source.address[1]}")
        sim.add_server(stream)
        sim.add_mocap_listener(stream.publish)
        sim.step(0.5)
        deadline = time.monotonic() + 2.0
        while source.latest() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        pose = source.latest()
        assert pose is not None
        assert (pose.x, pose.y, pose.yaw) == pytest.approx((START.x, START.y, START.yaw), abs=0.01)
        assert source.dropped == 0
        sim.close()
    finally:
        source.close()
