"""Tests of the emulator loop, its timing, ground truth, CLI and benchmark (sim_hil.simulator)."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose
from sim_hil import bench
from sim_hil.__main__ import main
from sim_hil.autopilot import AutopilotKind
from sim_hil.battery import Battery, BatteryMonitor
from sim_hil.dynamics import VehicleParams
from sim_hil.faults import FaultConfig, WindConfig
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.world import World, world_for_seed

CF = AutopilotKind.CRAZYFLIE
REPO = Path(__file__).resolve().parents[3]


class RecordingServer:
    def __init__(self) -> None:
        self.polls: list[float] = []
        self.closed = False

    def poll(self, now_s: float) -> None:
        self.polls.append(now_s)

    def close(self) -> None:
        self.closed = True


def _fly(sim: Simulator, seconds: float = 6.0) -> None:
    ap = sim.autopilot
    sim.step(0.3)
    assert ap.takeoff(1.0, 2.0).accepted
    sim.step(2.5)
    start = sim.world.start
    ap.notify_setpoint_stop(0)
    assert ap.go_to(start.x + 0.5, start.y, 1.0, None, 2.0).accepted
    sim.step(seconds - 2.8)


def test_same_seed_same_trajectory_and_other_seed_differs() -> None:
    world = world_for_seed("default", "medium", 7)
    wind = FaultConfig(wind=WindConfig((0.2, 0.0, 0.0), 0.2, 1.0))
    runs = []
    for seed in (11, 11, 12):
        sim = Simulator(world, SimConfig(autopilot=CF, faults=wind), np.random.default_rng(seed))
        _fly(sim)
        runs.append(sim.ground_truth()["trajectory"])
    assert runs[0] == runs[1]
    assert runs[0]["x"] != runs[2]["x"]
    assert len(runs[0]["t"]) == pytest.approx(6.0 * 20, abs=2)


def test_servers_are_polled_every_tick_with_the_vehicle_clock() -> None:
    sim = Simulator(world_for_seed("arena", "low", 1), SimConfig(autopilot=CF))
    server = RecordingServer()
    sim.add_server(server)
    sim.step(0.1)
    assert server.polls == pytest.approx([0.002 * i for i in range(1, 51)])
    assert sim.autopilot.snapshot().time_s == pytest.approx(0.1)
    sim.close()
    assert server.closed
    assert not sim.servers


@pytest.mark.parametrize("speedup", [2.0, 10.0])
def test_speedup_paces_the_vehicle_clock_against_the_wall(speedup: float) -> None:
    sim = Simulator(world_for_seed("arena", "low", 1), SimConfig(autopilot=CF))
    server = RecordingServer()
    sim.add_server(server)
    t0 = time.monotonic()
    stats = sim.run(speedup=speedup, until_s=1.0)
    wall = time.monotonic() - t0
    assert sim.time_s == pytest.approx(1.0)
    assert wall >= 1.0 / speedup * 0.97  # never faster than asked
    assert stats.real_time_factor == pytest.approx(speedup, rel=0.35)  # loaded CI machines
    assert len(server.polls) >= 500


def test_lockstep_runs_faster_than_real_time_and_stops_on_event() -> None:
    sim = Simulator(world_for_seed("default", "medium", 2), SimConfig(autopilot=CF))
    stats = sim.run(speedup=None, until_s=5.0)
    assert stats.sim_time_s == pytest.approx(5.0)
    assert stats.real_time_factor > 5.0
    stop = threading.Event()
    stop.set()
    assert sim.run(speedup=1.0, stop_event=stop).ticks == 0
    with pytest.raises(ConfigError, match="never return"):
        sim.run(speedup=1.0)
    with pytest.raises(ConfigError, match="speedup"):
        sim.run(speedup=0.0, until_s=1.0)


def test_collision_with_a_pole_is_a_crash_that_ends_the_flight() -> None:
    world = World(20.0, np.array([[1.0, 0.0]]), 0.25, Pose(0.0, 0.0, 1.0), "default", "low")
    sim = Simulator(world, SimConfig(autopilot=CF), np.random.default_rng(0))
    ap = sim.autopilot
    sim.step(0.3)
    assert ap.takeoff(1.0, 2.0).accepted
    sim.step(2.5)
    assert ap.go_to(3.0, 0.0, 1.0, None, 3.0).accepted
    sim.step(4.0)
    assert ap.crashed
    assert not ap.armed
    assert ap.snapshot().crashed
    gt = sim.ground_truth()
    assert gt["crashed"]
    assert len(gt["collisions"]) == 1
    hit = gt["collisions"][0]
    assert hit["kind"] == "pole"
    assert hit["pole_index"] == 0
    assert hit["x"] == pytest.approx(1.0 - 0.25 - sim.vehicle.radius_m, abs=0.03)
    assert any("Crash detected: hit pole 0" in e["text"] for e in gt["events"])
    assert sim.state.z == 0.0  # fell to the ground
    assert ap.arm().reason == "Arming refused: vehicle crashed, reboot required"


def test_crazyflie_battery_lasts_about_seven_minutes_of_hover() -> None:
    sim = Simulator(world_for_seed("arena", "low", 3), SimConfig(autopilot=CF))
    _fly(sim, 6.0)
    mah_before, t_before = sim.battery.consumed_mah, sim.time_s
    sim.step(20.0)
    hover_current_a = (
        (sim.battery.consumed_mah - mah_before) / 1000.0 / ((sim.time_s - t_before) / 3600.0)
    )
    vp = VehicleParams.crazyflie()
    assert 1.6 < hover_current_a < 2.6  # 7.5 W at ~3.7 V
    assert vp.battery.capacity_ah / hover_current_a * 60.0 == pytest.approx(7.0, abs=1.0)
    battery, monitor = Battery(vp.battery), BatteryMonitor(5.0)
    t = 0.0
    while monitor.level != "critical" and t < 900.0:
        battery.step(vp.hover_power_w, 0.5)
        monitor.update(battery.voltage_v, 3.2, 3.0, 0.5)
        t += 0.5
    assert 6.0 * 60.0 < t < 8.0 * 60.0
    assert battery.thrust_scale * vp.max_total_thrust_n > 0.95 * vp.weight_n  # still flies


def test_internal_mocap_flag_gives_the_autopilot_a_position() -> None:
    world = world_for_seed("arena", "low", 3)
    with_mocap = Simulator(world, SimConfig(autopilot=CF))
    without = Simulator(world, SimConfig(autopilot=CF, internal_mocap=False))
    with_mocap.step(0.2)
    without.step(0.2)
    assert with_mocap.autopilot.snapshot().position_valid
    snap = with_mocap.autopilot.snapshot()
    assert (snap.pose.x, snap.pose.y) == pytest.approx((world.start.x, world.start.y), abs=0.01)
    assert not without.autopilot.snapshot().position_valid


def test_ground_truth_file_is_json_with_the_record(tmp_path: Path) -> None:
    sim = Simulator(world_for_seed("arena", "low", 3), SimConfig(autopilot=CF))
    _fly(sim, 4.0)
    path = tmp_path / "gt.json"
    sim.write_ground_truth(path)
    gt = json.loads(path.read_text(encoding="utf-8"))
    assert gt["format"] == "sim_hil.ground_truth"
    assert gt["autopilot"] == "crazyflie"
    assert gt["world"]["seed"] == 3
    assert gt["collisions"] == []
    assert not gt["crashed"]
    assert max(gt["trajectory"]["z"]) == pytest.approx(1.0, abs=0.1)
    assert gt["summary"]["distance_m"] > 1.0


def test_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="physics_rate_hz"):
        SimConfig(physics_rate_hz=100.0)
    with pytest.raises(ConfigError, match="poll_period_s"):
        SimConfig(poll_period_s=0.01)


def test_cli_world_and_serve_in_lockstep(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    world_path, gt_path = tmp_path / "w.json", tmp_path / "gt.json"
    assert main(["world", "--profile", "arena", "--density", "high", "--seed", "4",
                 "--out", str(world_path)]) == 0  # fmt: skip
    assert World.load(world_path) == world_for_seed("arena", "high", 4)
    code = main(["serve", "--world", str(world_path), "--autopilot", "px4", "--speedup", "0",
                 "--duration", "1.0", "--ground-truth", str(gt_path)])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "autopilot px4" in out
    assert "ground truth written" in out
    gt = json.loads(gt_path.read_text(encoding="utf-8"))
    assert gt["duration_s"] == pytest.approx(1.0)
    assert gt["autopilot"] == "px4"
    assert main(["serve", "--faults", str(tmp_path / "none.toml"), "--duration", "0.1"]) == 2


def test_cli_exits_cleanly_on_sigterm_and_writes_the_ground_truth(tmp_path: Path) -> None:
    gt_path = tmp_path / "gt.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_hil", "serve", "--profile", "arena", "--seed", "1",
         "--autopilot", "crazyflie", "--speedup", "1", "--ground-truth", str(gt_path)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # the banner: the loop is about to run
        assert "autopilot crazyflie" in line
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    assert proc.returncode == 0, err
    assert "ground truth written" in out
    gt = json.loads(gt_path.read_text(encoding="utf-8"))
    assert 0.5 < gt["duration_s"] < 10.0


def test_bench_reports_steps_per_second_and_real_time_factor() -> None:
    args = argparse.Namespace(duration=2.0, physics_rate=1000.0, vehicle="crazyflie",
                              no_lidar=False, speedup=0.0, json=True, repeat=1)  # fmt: skip
    out = bench.run(args)
    assert out["physics_steps"] == 2000
    assert out["physics_steps_per_s"] > 1e4
    assert out["real_time_factor"] > 1.0
    assert not out["crashed"]
    assert math.isfinite(out["full_wall_s"])
