"""After ``kill -9`` of ``flightstack fly`` in mid-air, the vehicle's own failsafe brings it down.

The emulator runs on its own (as a vehicle would), ``flightstack fly --yes`` flies the arena
against it, and is killed by SIGKILL once it is exploring: nothing of the flight stack runs
after that. The emulator's ground truth then says where the vehicle ended:

* MAVLink (ArduCopter): the bridge set the GCS failsafe to LAND on connect; with our
  heartbeats gone the vehicle lands by itself ``FS_GCS_TIMEOUT`` (10 s) later;
* CRTP (Crazyflie): the stock firmware has no landing of its own (its commander watchdog
  levels the vehicle after 0.5 s without setpoints and stops the motors after 2 s, a free fall
  from the cruise height); the project's onboard app (``linkwd``, enabled by the bridge on
  connect) hovers on the high-level commander 0.3 s after the last setpoint and lands 9 s
  later (``sim_hil.onboard_app``, ``firmware_bridge/crazyflie/onboard_app``).

Every child is stopped by PID in a ``finally``; every wait has a timeout.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from flightstack.app.sitl import free_udp_port

pytestmark = [pytest.mark.sil, pytest.mark.timeout(150)]
REPO = Path(__file__).resolve().parents[2]
CF_CONFIG = REPO / "docs" / "examples" / "flight_arena_sitl.toml"
SPEEDUP = "5"
MAVLINK_CONFIG = """
[link]
connect_timeout_s = 10.0
[mission]
profile = "arena"
unknown_clearance_m = 0.45
standoff_max_m = 1.5
[mission.map]
side_m = 5.0
[mission.planner]
robot_radius_m = 0.55
[mission.failsafe]
safety_distance_m = 0.42
stop_reaction_s = 0.5
brake_decel_m_s2 = 1.5
[mission.pose_filter]
stale_after_s = 0.75
reinit_after_s = 0.45
[mission.selection]
selector = "nearest"
"""


def _stop(proc: subprocess.Popen[bytes], signum: int = signal.SIGINT) -> None:
    if proc.poll() is None:
        proc.send_signal(signum)
        try:
            proc.wait(timeout=15.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10.0)


def _emulator(link: str, tmp: Path) -> tuple[subprocess.Popen[bytes], list[str], Path]:
    """Start ``sim_hil serve``; its process, the fly link/mocap args and the truth path."""
    port, mocap = free_udp_port(), free_udp_port()
    gt = tmp / "ground_truth.json"
    cmd = [sys.executable, "-m", "sim_hil", "serve", "--profile", "arena", "--density", "low",
           "--seed", "3", "--speedup", SPEEDUP, "--ground-truth", str(gt)]  # fmt: skip
    if link == "mavlink":
        cmd += ["--mavlink", f"udpout:127.0.0.1:{port}"]
        config = tmp / "mavlink.toml"
        config.write_text(MAVLINK_CONFIG)
        fly = ["--config", str(config), "--link", f"mavlink:udpin:127.0.0.1:{port}"]
    else:
        cmd += ["--crtp", f"udp://127.0.0.1:{port}", "--mocap", f"udp://127.0.0.1:{mocap}",
                "--no-internal-mocap"]  # fmt: skip
        fly = ["--config", str(CF_CONFIG), "--link", f"crazyflie:udp://127.0.0.1:{port}",
               "--mocap", f"simmocap:udp://127.0.0.1:{mocap}"]  # fmt: skip
    log = tmp / "emulator.log"
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 30.0
    while "ready" not in log.read_text().split():
        if proc.poll() is not None or time.monotonic() > deadline:
            _stop(proc)
            raise AssertionError(f"emulator not ready: {log.read_text()}")
        time.sleep(0.1)
    return proc, fly, gt


def _wait_airborne(fly: subprocess.Popen[bytes], out: Path, timeout_s: float = 60.0) -> None:
    """Until the preflight said GO, then 3 s more (15 vehicle s: climbed, scanning or flying).

    Not later: the generic quad's arena mission (0.55 m planner radius) has ended "complete"
    20 vehicle s in, at 16 % known, in some runs, and a mission already over has nothing to
    kill.
    """
    deadline = time.monotonic() + timeout_s
    while "result    GO" not in out.read_text(errors="replace"):
        if fly.poll() is not None or time.monotonic() > deadline:
            raise AssertionError(f"fly did not start ({fly.poll()}): {out.read_text()[-2000:]}")
        time.sleep(0.1)
    time.sleep(3.0)
    if fly.poll() is not None:
        tail = out.read_text(errors="replace")[-2000:]
        raise AssertionError(f"fly ended before the kill ({fly.returncode}): {tail}")


def _kill_in_flight(link: str, tmp: Path) -> dict[str, Any]:
    emulator, fly_args, gt = _emulator(link, tmp)
    out_path = tmp / "fly.out"
    try:
        with out_path.open("wb") as out:
            fly = subprocess.Popen(
                [sys.executable, "-m", "flightstack", "fly", "--yes", "--out", str(tmp / "run"),
                 *fly_args],
                cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1"),
                stdout=out, stderr=subprocess.STDOUT,
            )  # fmt: skip
        try:
            _wait_airborne(fly, out_path)
            fly.kill()  # SIGKILL: no landing of ours, no cleanup
            fly.wait(timeout=10.0)
        finally:
            _stop(fly, signal.SIGKILL)
        time.sleep(25.0 / float(SPEEDUP) + 6.0)  # 25 s of vehicle time, and a margin
    finally:
        _stop(emulator)
    return dict(json.loads(gt.read_text()))


def _down_safely(gt: dict[str, Any], disarmed: bool = True) -> None:
    traj = gt["trajectory"]
    assert max(traj["z"]) > 0.5  # it was flying
    assert traj["z"][-1] < 0.1
    assert max(abs(v) for v in traj["vz"][-20:]) < 0.05  # at rest on the ground
    if disarmed:  # ArduCopter disarms on landing; a Crazyflie stops its motors, armed
        assert not traj["armed"][-1]
    assert gt["collisions"] == []
    assert gt["crashed"] is False


def test_mavlink_vehicle_lands_by_itself_after_the_flight_stack_is_killed(
    tmp_path: Path,
) -> None:
    gt = _kill_in_flight("mavlink", tmp_path)
    _down_safely(gt)
    assert any(e["text"] == "GCS Failsafe" for e in gt["events"])


def test_crazyflie_vehicle_comes_down_safely_after_the_flight_stack_is_killed(
    tmp_path: Path,
) -> None:
    gt = _kill_in_flight("crazyflie", tmp_path)
    _down_safely(gt, disarmed=False)
    texts = [e["text"] for e in gt["events"]]
    assert any(t.startswith("LINKWD: no setpoint for") and t.endswith("hovering") for t in texts)
    assert any(t.startswith("LINKWD:") and t.endswith("landing") for t in texts)
    assert not any(t.startswith("Watchdog:") for t in texts)  # never levelled out or fell
    assert texts[-1] == "Landed"
