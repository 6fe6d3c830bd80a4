"""MAVProxy (a ground station nobody here wrote) against the emulator's MAVLink endpoint.

MAVProxy runs headless as a subprocess reading its console commands from stdin. It forks, so
it is started in its own session and the whole process group is killed at the end.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from flightstack.core.types import Pose
from sim_hil.autopilot import AutopilotKind, LandedState, Mode
from sim_hil.servers.mavlink_server import MavlinkServer
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.world import World

pytestmark = [pytest.mark.sil, pytest.mark.mavproxy]
MODULES = "param,arm,mode,cmdlong,misc,ftp,wp,rally,fence"


def _mavproxy() -> str:
    found = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    if not Path(found).exists():
        pytest.skip("mavproxy.py not installed (pip install --no-deps MAVProxy)")
    return found


class Console:
    """MAVProxy's stdout collected by a reader thread; ``expect`` waits for a line."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._lock:
                self.lines.append(line.rstrip("\n"))

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, text: str, timeout_s: float = 15.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                for line in self.lines:
                    if text in line:
                        return line
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy never printed {text!r}; output:\n" + "\n".join(self.lines))


def _start_mavproxy(exe: str, port: int, state_dir: Path) -> subprocess.Popen[str]:
    """MAVProxy in its own session (it forks: the test kills the whole process group)."""
    return subprocess.Popen(
        [
            exe,
            f"--master=udpout:127.0.0.1:{port}",
            f"--state-basedir={state_dir}",
            f"--default-modules={MODULES}",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def test_mavproxy_shows_mode_and_arms_guided_takeoff(tmp_path: Path) -> None:
    exe = _mavproxy()
    world = World(10.0, np.zeros((0, 2)), 0.1, Pose(0.0, 0.0, 0.0), "default", "low")
    sim = Simulator(world, SimConfig(autopilot=AutopilotKind.ARDUCOPTER), np.random.default_rng(2))
    server = MavlinkServer(sim.autopilot, "udpin:127.0.0.1:0", sim.server_rng())
    sim.add_server(server)
    stop = threading.Event()
    loop = threading.Thread(target=lambda: sim.run(2.0, stop_event=stop), daemon=True)
    loop.start()
    port = server.endpoint.rsplit(":", 1)[1]
    proc = _start_mavproxy(exe, int(port), tmp_path)
    try:
        console = Console(proc)
        console.expect("Detected vehicle 1:1")
        console.expect("Mode STABILIZE")  # it boots in STABILIZE, as ArduCopter does
        console.expect(f"Received {len(sim.autopilot.params)} parameters")  # FTP NAKed first
        console.send("mode guided")
        console.expect("DO_SET_MODE: ACCEPTED")
        console.send("arm throttle")
        console.expect("ARMED")
        console.send("takeoff 1")
        console.expect("NAV_TAKEOFF: ACCEPTED")
        deadline = time.monotonic() + 10.0
        while sim.state.z < 0.9 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert sim.state.z > 0.9
        assert sim.autopilot.mode is Mode.GUIDED
        assert sim.autopilot.armed
        assert sim.autopilot.landed_state in (LandedState.IN_AIR, LandedState.TAKING_OFF)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # MAVProxy and its forked child
        proc.communicate(timeout=5.0)
        stop.set()
        loop.join(timeout=5.0)
        sim.close()
    print("MAVProxy sent:", sorted(server.received.items()))
    assert server.received["FILE_TRANSFER_PROTOCOL"] >= 1
    assert server.stats["ftp_nak"] >= 1
    assert server.received["PARAM_REQUEST_LIST"] >= 1
