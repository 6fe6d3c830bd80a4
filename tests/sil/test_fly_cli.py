"""``python -m flightstack fly`` as a process against ``python -m sim_hil serve`` over CRTP.

The emulator and the fly command are separate processes, as on a bench: cflib's real UDP
driver talks CRTP to the emulator, and the emulator's mocap stream (``simmocap:``) is relayed
back to it as extpos, with the emulator's own mocap feed to its autopilot switched off
(``--no-internal-mocap``), as on a real Crazyflie whose only position comes over the radio.
Every child is stopped by PID in a ``finally`` and every wait has a timeout.

* a confirmed flight: the preflight report, the prompt, ``yes``, the mission, the landing;
* a refusal (``no``, then a closed stdin): nothing armed, as the ground truth shows;
* bad link URIs: a clear error naming the URI, a non-zero status, quickly.

The arena (5 x 5 m, low density, seed 3) at 5x real time keeps the file near 60 s.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flightstack.app.coverage import TrueWorld, reachable_free
from flightstack.app.sitl import free_udp_port
from flightstack.core.types import GridSpec
from flightstack.mapping.grid import CellState

pytestmark = [pytest.mark.sil, pytest.mark.timeout(180)]
REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "docs" / "examples" / "flight_arena_sitl.toml"
PROMPT = "Type 'yes': "
REPORT = ("PREFLIGHT", "link ", "battery ", "decks ", "tracking ", "arming ", "result ")
SPEEDUP = "5"


@dataclass
class Emulator:
    """A ``sim_hil serve`` child: its ports, ground-truth file and output."""

    proc: subprocess.Popen[str]
    crtp_port: int
    mocap_port: int
    ground_truth: Path
    log: Path

    @property
    def link(self) -> str:
        return f"crazyflie:udp://127.0.0.1:{self.crtp_port}"

    @property
    def mocap(self) -> str:
        return f"simmocap:udp://127.0.0.1:{self.mocap_port}"

    def stop(self, timeout_s: float = 15.0) -> dict[str, Any]:
        """SIGINT (it writes its ground truth), SIGKILL if it ignores it; the ground truth."""
        _stop(self.proc, timeout_s)
        return dict(json.loads(self.ground_truth.read_text()))


def _stop(proc: subprocess.Popen[str], timeout_s: float) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)


def _kill(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10.0)


@pytest.fixture
def emulator(tmp_path: Path) -> Iterator[Emulator]:
    crtp = mocap = free_udp_port()
    while mocap == crtp:
        mocap = free_udp_port()
    log = tmp_path / "emulator.log"
    gt = tmp_path / "ground_truth.json"
    cmd = [sys.executable, "-m", "sim_hil", "serve", "--profile", "arena", "--density", "low",
           "--seed", "3", "--speedup", SPEEDUP, "--crtp", f"udp://127.0.0.1:{crtp}",
           "--mocap", f"udp://127.0.0.1:{mocap}", "--no-internal-mocap",
           "--ground-truth", str(gt)]  # fmt: skip
    with log.open("w") as out:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=out, stderr=subprocess.STDOUT, text=True)
    emu = Emulator(proc, crtp, mocap, gt, log)
    try:
        deadline = time.monotonic() + 30.0
        while "ready" not in log.read_text().split():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"emulator not ready: {log.read_text()}")
            time.sleep(0.1)
        yield emu
    finally:
        _stop(proc, 15.0)


class Fly:
    """A ``python -m flightstack fly`` child; its stdout collected as it comes (no newline
    ends the prompt, so it is read in chunks, not lines)."""

    def __init__(self, *args: str) -> None:
        cmd = [sys.executable, "-m", "flightstack", "fly", *args]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)  # fmt: skip
        self._out: list[str] = []
        self._err: list[str] = []
        self._lock = threading.Lock()
        self._pumps = [threading.Thread(target=self._pump, args=(s, b), daemon=True)
                       for s, b in ((self.proc.stdout, self._out),
                                    (self.proc.stderr, self._err))]  # fmt: skip
        for pump in self._pumps:
            pump.start()

    def _pump(self, stream: Any, sink: list[str]) -> None:
        while chunk := os.read(stream.fileno(), 4096):
            with self._lock:
                sink.append(chunk.decode(errors="replace"))

    @property
    def stdout(self) -> str:
        with self._lock:
            return "".join(self._out)

    @property
    def stderr(self) -> str:
        with self._lock:
            return "".join(self._err)

    def wait_for(self, text: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while text not in self.stdout:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError(f"no {text!r}; stdout {self.stdout!r} stderr {self.stderr!r}")
            time.sleep(0.05)

    def answer(self, text: str) -> None:
        assert self.proc.stdin is not None
        if text:
            self.proc.stdin.write(text)
        self.proc.stdin.close()

    def wait(self, timeout_s: float) -> int:
        status = self.proc.wait(timeout=timeout_s)
        for pump in self._pumps:
            pump.join(timeout=5.0)
        return status

    def close(self) -> None:
        """Kill it by PID if it still runs, and close its pipes."""
        _kill(self.proc)
        for pump in self._pumps:
            pump.join(timeout=5.0)
        for stream in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if stream is not None and not stream.closed:
                stream.close()


def _report_lines(stdout: str) -> list[str]:
    lines = stdout.splitlines()
    start = lines.index("PREFLIGHT")
    return lines[start : start + len(REPORT)]


def _coverage(run: Path, tmp_path: Path) -> float:
    world_path = tmp_path / "world.json"
    cmd = [sys.executable, "-m", "sim_hil", "world", "--profile", "arena", "--density", "low",
           "--seed", "3", "--out", str(world_path)]  # fmt: skip
    subprocess.run(cmd, cwd=REPO, check=True, capture_output=True, timeout=60)
    saved = np.load(run / "map.npz")
    states = saved["states"]
    spec = GridSpec(float(saved["origin_x"]), float(saved["origin_y"]),
                    float(saved["resolution_m"]), *states.shape)  # fmt: skip
    area = reachable_free(TrueWorld.load(world_path), spec)
    return float(np.count_nonzero(area & (states != CellState.UNKNOWN)) / area.sum())


def test_confirmed_flight_lands_after_the_report_without_collision(
    emulator: Emulator, tmp_path: Path
) -> None:
    # Arrange
    run = tmp_path / "run"
    fly = Fly("--config", str(CONFIG), "--link", emulator.link, "--mocap", emulator.mocap,
              "--out", str(run))  # fmt: skip
    try:
        # Act
        fly.wait_for(PROMPT, timeout_s=60.0)
        before_yes = fly.stdout
        fly.answer("yes\n")
        status = fly.wait(timeout_s=80.0)
    finally:
        fly.close()
    gt = emulator.stop()
    # Assert
    assert status == 0, (fly.stdout, fly.stderr[-3000:])
    report = _report_lines(before_yes)
    assert [line.split(" ")[0] for line in report] == [r.strip() for r in REPORT]
    assert report[1] == f"link      {emulator.link}: connected (crazyflie/crazyflie)"
    assert report[3] == "decks     rangefinders present"
    assert report[4].startswith("tracking  mocap fresh at (")
    assert report[5] == "arming    the vehicle reports it can arm"
    assert report[6] == "result    GO"
    assert "LANDED" not in before_yes  # nothing flew before the answer
    assert "LANDED: complete" in fly.stdout.split(PROMPT, 1)[1]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["landed"] is True
    assert summary["crashed"] is False
    assert summary["termination_reason"] == "complete"
    assert summary["states"][:2] == ["arm", "takeoff"]
    assert summary["states"][-1] == "done"
    assert gt["collisions"] == []
    assert gt["crashed"] is False
    armed = np.asarray(gt["trajectory"]["armed"], dtype=bool)
    assert armed.any()
    assert not armed[-1]
    assert gt["trajectory"]["z"][-1] < 0.1
    assert _coverage(run, tmp_path) >= 0.85
    assert (run / "flight.mcap").stat().st_size > 10_000
    assert (run / "map.png").stat().st_size > 10_000


def test_refusal_arms_nothing(emulator: Emulator, tmp_path: Path) -> None:
    # Arrange
    runs = [tmp_path / "no", tmp_path / "eof"]
    results: list[tuple[int, str]] = []
    # Act: "no", then a closed stdin, one after the other on the same emulator
    for run, answer in zip(runs, ("no\n", ""), strict=True):
        fly = Fly("--config", str(CONFIG), "--link", emulator.link, "--mocap", emulator.mocap,
                  "--out", str(run))  # fmt: skip
        try:
            fly.wait_for(PROMPT, timeout_s=60.0)
            fly.answer(answer)
            results.append((fly.wait(timeout_s=20.0), fly.stdout))
        finally:
            fly.close()
    gt = emulator.stop()
    # Assert
    (no_status, no_out), (eof_status, eof_out) = results
    assert no_status == 1
    assert eof_status == 1
    assert "answer 'no' is not 'yes'" in no_out
    assert no_out.rstrip().endswith("not armed")
    assert "no answer (input closed)" in eof_out
    assert eof_out.rstrip().endswith("not armed")
    assert not any(run.exists() for run in runs)  # no run folder: no flight log was started
    assert not any(gt["trajectory"]["armed"])
    assert max(gt["trajectory"]["z"]) < 0.05
    assert not [e for e in gt["events"] if "Arming" in e["text"] or "Takeoff" in e["text"]]


@pytest.mark.parametrize(
    ("uri", "status", "message"),
    [
        ("crazyflie:udp://127.0.0.1:1", 1, "did not come up"),  # nothing listens there
        ("crazyflie:udp:/127.0.0.1:1", 2, "expected radio://"),  # malformed target
        ("udp://127.0.0.1:1", 2, "unknown link scheme"),  # no bridge scheme
    ],
)
def test_bad_uri_fails_fast_naming_it(uri: str, status: int, message: str, tmp_path: Path) -> None:
    # Arrange
    run = tmp_path / "run"
    t0 = time.monotonic()
    fly = Fly("--config", str(CONFIG), "--link", uri, "--out", str(run))
    try:
        # Act
        fly.answer("yes\n")  # must not matter: nothing gets as far as asking
        got = fly.wait(timeout_s=30.0)
    finally:
        fly.close()
    elapsed = time.monotonic() - t0
    # Assert
    assert got == status, (fly.stdout, fly.stderr)
    error = [line for line in fly.stderr.splitlines() if line.startswith("error: ")]
    assert error, fly.stderr
    assert uri in error[-1]
    assert message in error[-1]
    assert PROMPT not in fly.stdout
    assert not run.exists()
    assert elapsed < 10.0 + 8.0  # the config's connect timeout, plus start-up
