"""Range and mocap sources against the emulator.

* DroneCAN ranges from the emulator's range node, across processes over a socat pty pair
  (python-can's serial interface on both ends), checked against the world.
* Mocap closing the loop: with the emulator's internal mocap off, the vehicle cannot fly until
  the bridge forwards external poses (MAVLink ATT_POS_MOCAP / CRTP extpose), here relayed at
  100 Hz from an in-process emulator's ground truth.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from firmware_bridge.mocap.relay import MocapRelay
from firmware_bridge.mocap.sim_source import CallbackMocapSource
from flightstack.app.wiring import open_range_source, open_vehicle
from flightstack.core.types import Pose
from sim_hil.autopilot import AutopilotKind
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.world import World
from tests.contract.conftest import Emulator, free_port, world_model


@pytest.fixture
def pty_pair(tmp_path: Path) -> Iterator[tuple[Path, Path]]:
    if shutil.which("socat") is None:
        pytest.skip("socat not installed")
    a, b = tmp_path / "canA", tmp_path / "canB"
    proc = subprocess.Popen(
        ["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    deadline = time.monotonic() + 5.0
    while not (a.exists() and b.exists()) and time.monotonic() < deadline:
        time.sleep(0.02)
    yield a, b
    proc.terminate()
    proc.wait(timeout=5.0)


def test_can_ranges_from_the_emulator_over_a_pty(
    pty_pair: tuple[Path, Path],
    emulator_factory: Callable[..., Emulator],
    world: tuple[World, Path],
) -> None:
    a, b = pty_pair
    emulator_factory("--can", f"serial:{a}", "--autopilot", "crazyflie", "--vehicle", "crazyflie")
    source = open_range_source(f"can:serial:{b}")
    try:
        deadline = time.monotonic() + 10.0
        while (scan := source.latest()) is None or scan.size < 4:
            assert time.monotonic() < deadline, "no DroneCAN ranges"
            time.sleep(0.05)
    finally:
        source.close()
    start = world[0].start
    expected = world_model(world[0])(Pose(start.x, start.y, 0.0, start.yaw))
    for angle, r, hit in zip(scan.angles_rad, scan.ranges_m, scan.hit, strict=True):
        j = int(np.argmin(np.abs(np.angle(np.exp(1j * (expected.angles_rad - angle))))))
        assert bool(hit) == bool(expected.hit[j]), (angle, r, expected.ranges_m[j])
        if hit:
            assert r == pytest.approx(expected.ranges_m[j], abs=0.15)


@pytest.mark.parametrize("protocol", ["mavlink", "crtp"])
def test_mocap_relay_makes_a_vehicle_without_position_ready(
    protocol: str, world: tuple[World, Path]
) -> None:
    kind = AutopilotKind.ARDUCOPTER if protocol == "mavlink" else AutopilotKind.CRAZYFLIE
    config = SimConfig(autopilot=kind, vehicle="crazyflie", profile="arena", internal_mocap=False)
    sim = Simulator(world[0], config, np.random.default_rng(3))
    port = free_port()
    if protocol == "mavlink":
        from sim_hil.servers.mavlink_server import MavlinkServer

        sim.add_server(MavlinkServer(sim.autopilot, f"udpout:127.0.0.1:{port}", sim.server_rng()))
        uri = f"mavlink:udpin:127.0.0.1:{port}"
    else:
        from sim_hil.servers.crtp_server import CrtpServer

        sim.add_server(CrtpServer(sim.autopilot, "127.0.0.1", port, sim.server_rng()))
        uri = f"crazyflie:udp://127.0.0.1:{port}"
    stop = threading.Event()
    runner = threading.Thread(target=sim.run, kwargs={"speedup": 1.0, "stop_event": stop})
    runner.start()
    vehicle = open_vehicle(uri, timeout_s=10.0)

    def truth() -> Pose:
        s = sim.state
        return Pose(s.x, s.y, s.z, s.yaw, s.roll, s.pitch, time.monotonic())

    relay = MocapRelay(CallbackMocapSource(truth), vehicle.mocap, rate_hz=100.0)
    try:
        assert not vehicle.link.readiness().ready
        relay.start()
        vehicle.link.wait_ready(5.0)
        vehicle.action.arm(timeout_s=3.0)
        pose = vehicle.telemetry.pose()
        assert pose is not None
        assert math.hypot(pose.x - sim.state.x, pose.y - sim.state.y) < 0.05
        assert relay.forwarded > 0
    finally:
        relay.close()
        vehicle.close()
        stop.set()
        runner.join(5.0)
        sim.close()
