"""Contract-suite fixtures: the emulator as a subprocess on free loopback ports, and its world.

``python -m sim_hil serve`` runs in its own process (so its physics does not compete for our
GIL), with a world file we write first, so the tests know where the poles are and can compute
the readings an ideal Multi-ranger would give.
"""

from __future__ import annotations

import math
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from flightstack.core.types import Pose, RangeScan
from sim_hil.sensors import MultiRangerConfig, cast_rays
from sim_hil.world import World, world_for_seed

SPEEDUP = 2.0
STARTUP_TIMEOUT_S = 30.0
REPO = Path(__file__).resolve().parents[2]


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port nobody listens on right now (the emulator binds it a moment later)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Emulator:
    """A running ``python -m sim_hil serve``; ``stop()`` ends it (SIGTERM, then SIGKILL)."""

    proc: subprocess.Popen[str]
    lines: list[str] = field(default_factory=list)
    pump: threading.Thread | None = None
    output: queue.Queue[str] | None = None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5.0)
        self._release()

    def kill(self) -> None:
        """Hard stop: the link dies mid-flight."""
        self.proc.kill()
        self.proc.wait(timeout=5.0)
        self._release()

    def _release(self) -> None:
        if self.pump is not None:
            self.pump.join(timeout=2.0)
        while self.output is not None and not self.output.empty():
            self.lines.append(self.output.get_nowait())  # what it printed last (stats)
        if self.proc.stdout is not None and not self.proc.stdout.closed:
            self.proc.stdout.close()


def start_emulator(world_file: Path, *args: str, speedup: float = SPEEDUP) -> Emulator:
    """Start the emulator and wait for its ``world ...`` line (every endpoint is up by then)."""
    cmd = [sys.executable, "-m", "sim_hil", "serve", "--world", str(world_file),
           "--profile", "arena", "--speedup", str(speedup), *args]  # fmt: skip
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    emu = Emulator(proc)
    out: queue.Queue[str] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            out.put(line.rstrip())

    emu.output = out
    emu.pump = threading.Thread(target=pump, daemon=True)
    emu.pump.start()
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while time.monotonic() < deadline:
        try:
            line = out.get(timeout=0.1)
        except queue.Empty:
            if proc.poll() is not None:
                break
            continue
        emu.lines.append(line)
        if line.startswith("world "):
            return emu
    emu.stop()
    raise RuntimeError(f"emulator did not start: {emu.lines}")


@pytest.fixture(scope="session")
def world(tmp_path_factory: pytest.TempPathFactory) -> tuple[World, Path]:
    """An arena world with a few poles, saved for the emulator."""
    w = world_for_seed("arena", "low", 5)  # the start sees two poles within range
    path = tmp_path_factory.mktemp("world") / "world.json"
    w.save(path)
    return w, path


def world_model(w: World) -> Callable[[Pose], RangeScan]:
    """The ideal Multi-ranger reading at a pose in ``w`` (poles only; the arena has no walls)."""
    max_range = MultiRangerConfig.for_profile("arena").max_range_m
    angles = np.array([0.0, math.pi / 2.0, math.pi, -math.pi / 2.0])

    def model(pose: Pose) -> RangeScan:
        d = cast_rays(w.poles_xy, w.pole_radius_m, (pose.x, pose.y), angles + pose.yaw, max_range)
        return RangeScan.from_readings(angles, d, max_range, timestamp_s=pose.timestamp_s)

    return model


@pytest.fixture
def emulator_factory(world: tuple[World, Path]) -> Iterator[Callable[..., Emulator]]:
    """Start emulators in a test; all are stopped at its end."""
    started: list[Emulator] = []

    def make(*args: str, speedup: float = SPEEDUP) -> Emulator:
        emu = start_emulator(world[1], *args, speedup=speedup)
        started.append(emu)
        return emu

    yield make
    for emu in started:
        emu.stop()
