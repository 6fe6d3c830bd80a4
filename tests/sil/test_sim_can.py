"""The DroneCAN rangefinder node against dronecan's own node as the flight controller.

In one process over python-can's virtual bus; across processes over a socat pty pair with the
``serial`` and ``slcan`` interfaces (this machine's kernel has no SocketCAN).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import dronecan
import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from sim_hil.autopilot import Autopilot, AutopilotKind
from sim_hil.sensors import MultiRangerReading
from sim_hil.servers.can_node import CanRangeNode, parse_channel_spec

pytestmark = pytest.mark.sil
READING = MultiRangerReading(1.5, None, 0.75, 2.25, 0.5)
EXPECTED = {0: 1.5, 1: 0.75, 2: 4.0, 3: 2.25, 4: 0.5, 5: 0.4}  # sensor_id -> range (2 = too far)


def _feed(ap: Autopilot, node: CanRangeNode, t: float) -> None:
    ap.tick(t)
    ap.set_ranges(READING, t)
    ap.set_zrange(0.4)
    node.poll(t)


@pytest.fixture
def virtual_pair() -> Iterator[tuple[Autopilot, CanRangeNode, Any]]:
    channel = f"sim-{uuid.uuid4().hex[:8]}"
    ap = Autopilot(AutopilotKind.CRAZYFLIE)
    node = CanRangeNode(ap, f"virtual:{channel}", np.random.default_rng(5))
    # The flight controller side: dronecan's own python-can driver, passive (it only listens,
    # so it never hits the VirtualBus flush_tx_buffer snag), spun with timeout 0.
    fc = dronecan.make_node(channel, bustype="virtual", bitrate=1_000_000)
    yield ap, node, fc
    node.close()
    fc.close()


def test_measurements_per_beam_and_node_status_on_virtual_bus(virtual_pair: Any) -> None:
    ap, node, fc = virtual_pair
    got: dict[int, Any] = {}
    status: list[Any] = []
    fc.add_handler(
        dronecan.uavcan.equipment.range_sensor.Measurement,
        lambda e: got.__setitem__(e.message.sensor_id, e),
    )
    fc.add_handler(dronecan.uavcan.protocol.NodeStatus, lambda e: status.append(e))
    for i in range(1, 30):
        _feed(ap, node, 0.1 * i)
        fc.spin(0)
    assert set(got) == set(EXPECTED)
    for sensor_id, event in got.items():
        msg = event.message
        assert event.transfer.source_node_id == 42
        assert msg.range == pytest.approx(EXPECTED[sensor_id], abs=2e-3)  # float16 on the wire
        assert msg.sensor_type == msg.SENSOR_TYPE_LIDAR
        expected_type = msg.READING_TYPE_TOO_FAR if sensor_id == 2 else msg.READING_TYPE_VALID_RANGE
        assert msg.reading_type == expected_type
        assert msg.beam_orientation_in_body_frame.orientation_defined
    yaw = {
        s: list(got[s].message.beam_orientation_in_body_frame.fixed_axis_roll_pitch_yaw)
        for s in got
    }
    assert yaw[0] == [0, 0, 0]
    assert yaw[3] == [0, 0, 6]
    assert yaw[1] == [0, 0, -6]
    assert yaw[2] == [0, 0, 12]
    assert yaw[4] == [0, 6, 0]
    assert yaw[5] == [0, -6, 0]
    assert got[0].message.timestamp.usec == pytest.approx(2.9e6, abs=1.0)
    assert status
    assert status[-1].message.uptime_sec == 2
    assert status[-1].message.mode == status[-1].message.MODE_OPERATIONAL
    assert node.stats["tx_transfers"] >= 6


def test_get_node_info_is_answered(virtual_pair: Any) -> None:
    ap, node, _listener = virtual_pair
    channel = node.endpoint.split(":")[2].split("#")[0]
    fc = dronecan.make_node(channel, bustype="virtual", bitrate=1_000_000, node_id=10)
    # dronecan's python-can driver calls flush_tx_buffer after each send, which VirtualBus
    # does not implement: patch this one test instance (the emulator's own driver avoids it).
    fc.can_driver._bus.flush_tx_buffer = lambda: None
    replies: list[Any] = []
    try:
        fc.request(dronecan.uavcan.protocol.GetNodeInfo.Request(), 42, replies.append)
        for i in range(1, 100):
            _feed(ap, node, 0.05 * i)
            fc.spin(0)
            if replies:
                break
            time.sleep(0.005)
    finally:
        fc.close()
    assert replies
    assert replies[0] is not None
    assert replies[0].response.name.decode() == "org.forest.sim_rangefinder"
    assert replies[0].response.status.mode == replies[0].response.status.MODE_OPERATIONAL


def test_channel_specs_are_validated() -> None:
    assert parse_channel_spec("serial:/dev/pts/5") == ("serial", "/dev/pts/5")
    assert parse_channel_spec("socketcan:can0") == ("socketcan", "can0")
    for bad in ("vcan0", "udp:x", "virtual:"):
        with pytest.raises(ConfigError):
            parse_channel_spec(bad)


_RECEIVER = r"""
import json, sys, time, dronecan
interface, channel = sys.argv[1], sys.argv[2]
# dronecan's own python-can driver with python-can's serial or slcan interface; passive.
node = dronecan.make_node(channel, bustype=interface, bitrate=1000000)
seen = {}
status = []
node.add_handler(dronecan.uavcan.equipment.range_sensor.Measurement,
                 lambda e: seen.__setitem__(e.message.sensor_id, e.message.range))
node.add_handler(dronecan.uavcan.protocol.NodeStatus, lambda e: status.append(e.message.uptime_sec))
print("ready", flush=True)
deadline = time.monotonic() + 8.0
while time.monotonic() < deadline and not (len(seen) == 6 and status):
    node.spin(0)
    time.sleep(0.002)
print(json.dumps({"seen": seen, "status": status}), flush=True)
"""


@pytest.fixture
def pty_pair(tmp_path: Path) -> Iterator[tuple[str, str]]:
    socat = shutil.which("socat")
    if socat is None:
        pytest.skip("socat not installed (apt-get install -y socat)")
    a, b = tmp_path / "canA", tmp_path / "canB"
    proc = subprocess.Popen(
        [socat, f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 5.0
        while not (a.exists() and b.exists()) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert a.exists(), "socat did not create the pty pair"
        assert b.exists(), "socat did not create the pty pair"
        yield str(a), str(b)
    finally:
        proc.terminate()
        proc.wait(timeout=5.0)


@pytest.mark.parametrize("interface", ["serial", "slcan"])
def test_measurements_cross_processes_over_a_pty(pty_pair: tuple[str, str], interface: str) -> None:
    a, b = pty_pair
    receiver = subprocess.Popen(
        [sys.executable, "-c", _RECEIVER, interface, b],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert receiver.stdout is not None
        assert receiver.stdout.readline().strip() == "ready"
        ap = Autopilot(AutopilotKind.CRAZYFLIE)
        node = CanRangeNode(ap, f"{interface}:{a}", np.random.default_rng(6))
        t0 = time.monotonic()
        while receiver.poll() is None and time.monotonic() - t0 < 10.0:
            _feed(ap, node, time.monotonic() - t0 + 1.0)
            time.sleep(0.02)
        node.close()
        out, err = receiver.communicate(timeout=10.0)
    finally:
        if receiver.poll() is None:
            receiver.kill()
            receiver.communicate(timeout=5.0)
    result = json.loads(out.strip().splitlines()[-1])
    seen = {int(k): v for k, v in result["seen"].items()}
    assert set(seen) == set(EXPECTED), err[-2000:]
    assert all(math.isclose(seen[k], EXPECTED[k], abs_tol=2e-3) for k in seen)
    assert result["status"]
