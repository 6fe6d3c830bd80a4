"""The ArduCopter SITL launcher (flightstack.app.ardupilot), without the binary."""

from __future__ import annotations

import os
import signal
import stat
import sys
import time
from pathlib import Path

import pytest

from flightstack.app import ardupilot
from flightstack.app.ardupilot import (
    BUILD_HINT,
    ENV_VAR,
    PARAM_FILES,
    GroupProcess,
    copy_param_files,
    find_arducopter,
    free_tcp_base,
)
from flightstack.app.cli import main
from flightstack.app.sitl import SitlOptions
from flightstack.core.errors import ConfigError
from sim_hil.json_physics import PhysicsConfig
from sim_hil.json_protocol import RANGEFINDER_ORIENTATIONS
from sim_hil.servers.mavlink_telemetry import BEAMS, ZRANGE_SENSOR_ID


def _params(path: Path) -> dict[str, float]:
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, value = line.split()
            out[name] = float(value)
    return out


def test_missing_binary_says_how_to_build_one(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    with pytest.raises(ConfigError, match=r"\./waf configure --board sitl"):
        find_arducopter(None)
    with pytest.raises(ConfigError, match="not an executable file"):
        find_arducopter("/nonexistent/arducopter")
    assert "./waf copter" in BUILD_HINT
    assert ENV_VAR in BUILD_HINT


def test_binary_from_the_argument_or_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    binary = tmp_path / "arducopter"
    binary.write_text("#!/bin/sh\n")
    with pytest.raises(ConfigError, match="not an executable"):
        find_arducopter(binary)
    binary.chmod(binary.stat().st_mode | stat.S_IXUSR)
    assert find_arducopter(binary) == binary
    monkeypatch.setenv(ENV_VAR, str(binary))
    assert find_arducopter(None) == binary


def test_cli_reports_a_missing_binary_in_one_line(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    status = main(["sitl", "--autopilot", "arducopter", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("error: no ArduCopter SITL binary")
    assert "./waf copter" in err
    assert "Traceback" not in err


def test_arducopter_needs_the_mavlink_generic_quad() -> None:
    with pytest.raises(ConfigError, match="generic quad"):
        SitlOptions(link="crazyflie", autopilot="arducopter")
    with pytest.raises(ConfigError, match="generic quad"):
        SitlOptions(link="mavlink", vehicle="crazyflie", autopilot="arducopter")
    with pytest.raises(ConfigError, match="--autopilot"):
        SitlOptions(autopilot="px4")
    assert SitlOptions(autopilot="arducopter").airframe == "generic"


def test_shipped_parameter_files_match_the_physics(tmp_path: Path) -> None:
    paths = copy_param_files(tmp_path)
    assert [p.name for p in paths] == list(PARAM_FILES)
    params: dict[str, float] = {}
    for p in paths:
        params.update(_params(p))
    # Rangefinder n is rng_n of the JSON reply, with the emulator's DISTANCE_SENSOR rotations.
    emulated = [rot for _, rot, _ in BEAMS] + [25]
    assert len(BEAMS) == ZRANGE_SENSOR_ID
    for i, orient in enumerate(RANGEFINDER_ORIENTATIONS, start=1):
        assert params[f"RNGFND{i}_TYPE"] == 100  # SITL driver: reads rng_i
        assert params[f"RNGFND{i}_ORIENT"] == orient == emulated[i - 1]
        assert params[f"RNGFND{i}_MAX"] == 4.0
    assert params["MOT_THST_EXPO"] == PhysicsConfig().thrust_expo
    assert (params["FRAME_CLASS"], params["FRAME_TYPE"]) == (1, 1)  # quad X
    assert params["EK3_SRC1_POSXY"] == 6
    assert params["EK3_SRC1_YAW"] == 6
    assert params["VISO_TYPE"] == 1
    assert params["GPS1_TYPE"] == 0
    checks = int(params["ARMING_CHECK"])
    assert checks & (1 << 3) == 0
    assert checks & (1 << 2) == 0
    assert checks & (1 << 4)
    assert checks & (1 << 15)
    assert checks & (1 << 18)


def test_shipped_flight_envelope_is_the_emulated_autopilots(tmp_path: Path) -> None:
    from sim_hil.autopilot import Autopilot, AutopilotKind

    params = _params(copy_param_files(tmp_path)[PARAM_FILES.index("guided.parm")])
    emulated = Autopilot(AutopilotKind.ARDUCOPTER).params
    for name, value in params.items():
        assert emulated.get(name) == value, name
    assert {"WPNAV_SPEED", "WPNAV_ACCEL", "WPNAV_SPEED_UP", "LAND_SPEED"} <= set(params)


def test_free_tcp_base_leaves_serial_ports_free() -> None:
    base = free_tcp_base()
    assert all(ardupilot._tcp_free(base + k) for k in (0, 2, 3))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped by its parent) counts as gone.
    status = Path(f"/proc/{pid}/stat")
    return not (status.exists() and status.read_text().split(")")[-1].split()[0] == "Z")


@pytest.mark.skipif(sys.platform != "linux", reason="process groups and /proc")
def test_stop_ends_the_whole_process_group(tmp_path: Path) -> None:
    pid_file = tmp_path / "grandchild.pid"
    script = f"sleep 60 & echo $! > {pid_file}; echo started; wait"
    proc = GroupProcess("test", ["sh", "-c", script], tmp_path / "log.txt", tmp_path)
    deadline = time.monotonic() + 10.0
    while not (pid_file.exists() and pid_file.read_text().strip()):
        assert time.monotonic() < deadline
        time.sleep(0.02)
    grandchild = int(pid_file.read_text())
    assert _alive(grandchild)
    proc.stop(signal.SIGTERM, timeout_s=5.0)
    deadline = time.monotonic() + 5.0
    while _alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not _alive(grandchild)
    assert proc.proc.poll() is not None


def test_wait_for_reports_an_early_exit(tmp_path: Path) -> None:
    import re

    from flightstack.core.errors import FlightstackError

    proc = GroupProcess("quitter", ["sh", "-c", "echo boom; exit 3"], tmp_path / "l.txt", tmp_path)
    with pytest.raises(FlightstackError, match=r"quitter exited \(3\): boom"):
        proc.wait_for(re.compile("never"), timeout_s=10.0)
    proc.stop()


def test_the_defaults_are_absolute_so_a_relative_run_folder_works(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # ArduCopter runs in the run folder: `flightstack sitl --out runs/x` gave it paths
    # relative to our folder and it panicked ("Failed to load defaults").
    monkeypatch.chdir(tmp_path)
    run = Path("runs") / "x"
    run.mkdir(parents=True)
    params = ardupilot.copy_param_files(run)
    value = ardupilot.defaults_arg(params)
    paths = [Path(p) for p in value.split(",")]
    assert all(p.is_absolute() and p.is_file() for p in paths)
    assert [p.name for p in paths] == [p.name for p in params]
