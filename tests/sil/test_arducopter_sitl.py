"""Real ArduCopter SITL on sim_hil's JSON physics (needs the binary: ``$ARDUCOPTER_SITL``).

Skipped unless ``ARDUCOPTER_SITL`` names an ArduCopter SITL build (CI has none; the README's
"Real ArduPilot in the loop" says how to build one). With it: the firmware boots on our
physics, its EKF aligns on the relayed mocap (external navigation), it reports our six
rangefinder beams as DISTANCE_SENSOR with the shipped orientations, and ``flightstack
linktest`` passes every check against it.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

from flightstack.app.ardupilot import ENV_VAR, ArduPilotStack
from flightstack.app.linktest import run_linktest
from flightstack.app.sitl import SitlOptions, write_world
from flightstack.app.wiring import open_vehicle
from sim_hil.world import World

BINARY = os.environ.get(ENV_VAR, "")
pytestmark = [
    pytest.mark.sil,
    pytest.mark.timeout(300),
    pytest.mark.skipif(
        not BINARY,
        reason=f"needs an ArduCopter SITL binary: set {ENV_VAR} (README: Real ArduPilot in the loop)",  # noqa: E501
    ),
]


def _stack(tmp_path: Path, seed: int = 3, speedup: float = 5.0) -> tuple[ArduPilotStack, World]:
    opts = SitlOptions(seed=seed, speedup=speedup, out=tmp_path, autopilot="arducopter")
    write_world(opts, tmp_path / "world.json")
    return ArduPilotStack(opts, tmp_path, tmp_path / "world.json"), World.load(
        tmp_path / "world.json"
    )


def test_ekf_aligns_on_mocap_and_ranges_come_from_distance_sensor(tmp_path: Path) -> None:
    stack, world = _stack(tmp_path)
    with stack:
        stack.start()
        vehicle = open_vehicle(stack.uri, timeout_s=30.0, **stack.vehicle_opts)
        try:
            stack.on_connect(vehicle)
            vehicle.link.wait_ready(120.0)
            pose = vehicle.telemetry.pose()
            start = world.start
            assert pose is not None
            assert math.hypot(pose.x - start.x, pose.y - start.y) < 0.2
            assert abs(math.remainder(pose.yaw - start.yaw, math.tau)) < 0.1
            scan = vehicle.telemetry.ranges()
            assert scan is not None
            # Four horizontal beams (front, left, back, right) from ArduPilot's rangefinders.
            assert sorted(round(math.degrees(a)) % 360 for a in scan.angles_rad) == [
                0,
                90,
                180,
                270,
            ]
        finally:
            vehicle.close()


def test_linktest_passes_every_check_with_no_skips(tmp_path: Path) -> None:
    stack, _ = _stack(tmp_path, seed=7, speedup=5.0)
    with stack:
        stack.start()
        mocap = f"simmocap:udp://127.0.0.1:{stack.mocap_port}"
        report = run_linktest(stack.uri, timeout_s=120.0, json_out=False, mocap_uri=mocap,
                              **stack.vehicle_opts)  # fmt: skip
    statuses = {c.name: c.status.value for c in report.checks}
    assert all(s == "pass" for s in statuses.values()), (statuses, report.messages)
    assert report.setpoint_rate_hz is not None
    assert report.setpoint_rate_hz > 15.0
