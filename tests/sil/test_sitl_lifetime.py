"""No orphans: however ``flightstack sitl`` ends, its emulator is gone within 5 s.

(The flight stack itself may take longer after a SIGTERM or SIGINT: it lands first, then
writes the summary and the map.)

``flightstack sitl`` runs as a child of the test, flies the arena (low density) at 10x real
time, and is ended once the vehicle is exploring (the mission log shows the first spin done):
by SIGKILL (no cleanup of ours runs: the emulator's ``--parent-pid`` lifeline stops it), by
SIGTERM and by SIGINT (Ctrl-C: the mission lands, then the emulator is stopped). An exception
inside the run is tested in-process. The emulator is found by its command line (it names the
run folder's ground-truth file) and waited for by PID; every child is killed by PID in a
``finally``. Also here: ``--faults`` and ``--world`` reach the emulator and the run folder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flightstack.app import sitl
from flightstack.app.fault_inputs import pockets_world

pytestmark = [pytest.mark.sil, pytest.mark.timeout(120)]
REPO = Path(__file__).resolve().parents[2]
GONE_WITHIN_S = 5.0


def _pids_naming(text: str) -> list[int]:
    """PIDs of live processes whose command line contains ``text`` (Linux /proc)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().split(") ", 1)[1][0]
        except (OSError, IndexError):
            continue
        if text in cmdline and state != "Z":
            pids.append(int(entry.name))
    return pids


def _wait_gone(text: str, timeout_s: float) -> float | None:
    """Seconds until no process names ``text`` (None: still there after ``timeout_s``)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if not _pids_naming(text):
            return time.monotonic() - t0
        time.sleep(0.05)
    return None


def _start_sitl(run: Path, *extra: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "flightstack", "sitl", "--link", "mavlink", "--profile", "arena",
           "--density", "low", "--seed", "1", "--selector", "nearest", "--out", str(run),
           "--timeout", "90", *extra]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip


def _wait_exploring(proc: subprocess.Popen[bytes], run: Path, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    log = run / "mission.log"
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"sitl exited early ({proc.returncode})")
        if log.exists() and "SPIN_SCAN --SUCCEEDED" in log.read_text(errors="replace"):
            return
        time.sleep(0.1)
    raise AssertionError("the mission did not start exploring in time")


def _kill_all(proc: subprocess.Popen[bytes], marker: str) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10.0)
    for pid in _pids_naming(marker):
        os.kill(pid, signal.SIGKILL)


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_emulator_is_gone_within_5_s_however_sitl_ends(signum: int, tmp_path: Path) -> None:
    # Arrange
    run = tmp_path / "run"
    marker = str(run / "ground_truth.json")
    proc = _start_sitl(run)
    try:
        _wait_exploring(proc, run)
        assert len(_pids_naming(marker)) == 1  # the emulator runs, named by its run folder
        # Act
        proc.send_signal(signum)
        gone_s = _wait_gone(marker, GONE_WITHIN_S)
        status = proc.wait(timeout=60.0)  # it lands, then writes its summary and map
    finally:
        _kill_all(proc, marker)
    # Assert
    assert gone_s is not None, f"emulator still running {GONE_WITHIN_S} s after {signum}"
    if signum == signal.SIGKILL:
        assert status == -signal.SIGKILL
    else:  # a clean end: the mission landed and the emulator wrote its ground truth
        summary = json.loads((run / "summary.json").read_text())
        assert summary["landed"] is True
        assert "operator interrupt" in summary["termination_reason"]
        assert (run / "ground_truth.json").exists()


def test_emulator_is_stopped_when_the_run_raises(tmp_path: Path, monkeypatch) -> None:
    # Arrange: the link "fails" with an unexpected exception once the emulator runs
    run = tmp_path / "run"
    marker = str(run / "ground_truth.json")
    seen: list[int] = []

    def broken_open(uri: str, timeout_s: float) -> None:
        seen.extend(_pids_naming(marker))
        raise RuntimeError("boom")

    monkeypatch.setattr(sitl, "open_vehicle", broken_open)
    opts = sitl.SitlOptions(profile="arena", density="low", seed=1, selector="nearest", out=run)
    # Act
    with pytest.raises(RuntimeError, match="boom"):
        sitl.run_sitl(opts)
    # Assert
    assert len(seen) == 1  # it was running when the exception came
    assert _wait_gone(marker, GONE_WITHIN_S) is not None


def test_faults_and_world_reach_the_emulator_and_the_run_folder(tmp_path: Path) -> None:
    # Arrange: a world with sealed pockets (more poles than the seed's) and a flat battery
    world = tmp_path / "pockets.json"
    pockets_world("arena", "low", 1, world)
    poles = len(json.loads(world.read_text())["poles_xy"])
    faults = tmp_path / "flat.toml"
    faults.write_text("[battery]\ninitial_soc = 0.01\n")
    run = tmp_path / "run"
    # Act
    done = subprocess.run(
        [sys.executable, "-m", "flightstack", "sitl", "--link", "mavlink", "--world", str(world),
         "--faults", str(faults), "--selector", "nearest", "--out", str(run), "--timeout", "60"],
        cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True, text=True,
        timeout=100, check=False,
    )  # fmt: skip
    # Assert
    summary = json.loads((run / "summary.json").read_text())
    assert summary["faults"] == "faults.toml"
    assert summary["faults_source"] == str(faults)
    assert summary["world_source"] == str(world)
    assert summary["profile"] == "arena"  # taken from the world file
    assert (run / "faults.toml").read_text() == faults.read_text()
    assert json.loads((run / "world.json").read_text()) == json.loads(world.read_text())
    assert f": {poles} poles" in (run / "emulator.log").read_text()  # the emulator flew it
    assert "takeoff" not in summary["states"], done.stdout  # a flat pack does not arm
