"""``flightstack linktest``: report, exit status, JSON, failures; one run against the emulator."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable

import pytest

from flightstack.app.linktest import main, report_from_outcome, run_linktest
from flightstack.app.linktest_checks import CheckStatus, LinktestConfig
from flightstack.app.linktest_sequence import run_sequence
from flightstack.core.clock import ManualClock
from flightstack.transport.fake import FakeVehicle
from flightstack.transport.fake_world import RoomWorld
from tests.contract.conftest import REPO, Emulator, free_port


def test_main_passes_on_the_fake(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--link", "fake:room"]) == 0
    out = capsys.readouterr().out
    assert "RESULT: PASS" in out
    assert "setpoint rate 30.0 Hz" in out


def test_json_report_is_one_object(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--link", "fake:", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["passed"] is True
    statuses = {c["name"]: c["status"] for c in report["checks"]}
    assert statuses["ranges"] == "skip"
    assert statuses["move"] == "pass"
    assert report["setpoint_rate_hz"] == pytest.approx(30.0, rel=0.01)


def test_bad_link_fails_with_the_typed_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--link", "bogus:thing"]) == 1
    out = capsys.readouterr().out
    assert "FAIL    connect" in out
    assert "UnsupportedLink: unknown link scheme 'bogus'" in out
    report = run_linktest("mavlink:nowhere", timeout_s=1.0, json_out=True)
    assert not report.passed
    assert json.loads(report.render())["checks"][0]["status"] == "fail"


def test_refused_arm_stops_the_sequence_on_the_ground() -> None:
    vehicle = FakeVehicle(ManualClock(), range_model=RoomWorld())
    vehicle.faults.refuse_arm = "PreArm: battery low"
    outcome = run_sequence(vehicle)
    statuses = {c.name: c.status for c in outcome.checks}
    assert statuses["arm"] is CheckStatus.FAIL
    assert "PreArm: battery low" in outcome.checks[3].detail
    assert all(s is CheckStatus.NOT_RUN for n, s in statuses.items() if n not in
               ("connect", "ready", "telemetry", "arm"))  # fmt: skip
    assert not outcome.passed


def test_link_loss_mid_flight_fails_fast_and_tries_to_land() -> None:
    clock = ManualClock()
    vehicle = FakeVehicle(clock, range_model=RoomWorld())
    original = vehicle.offboard.send
    calls = {"n": 0}

    def send_then_lose(sp: object) -> None:
        calls["n"] += 1
        if calls["n"] == 40:
            vehicle.lose_link()
        original(sp)  # type: ignore[arg-type]

    vehicle.offboard.send = send_then_lose  # type: ignore[method-assign]
    t0 = clock.now_s()
    outcome = run_sequence(vehicle, LinktestConfig())
    statuses = {c.name: c.status for c in outcome.checks}
    assert statuses["hold"] is CheckStatus.FAIL
    assert "LinkLost" in next(c.detail for c in outcome.checks if c.name == "hold")
    assert statuses["land"] is CheckStatus.FAIL  # attempted, and the error says why
    assert "link lost" in next(c.detail for c in outcome.checks if c.name == "land")
    assert clock.now_s() - t0 < 30.0  # nothing hangs: bounded by the step timeouts
    text = report_from_outcome("fake:", outcome, 0.0, False).to_text()
    assert "RESULT: FAIL" in text


def test_linktest_command_against_the_emulator(emulator_factory: Callable[..., Emulator]) -> None:
    port = free_port()
    emulator_factory("--mavlink", f"udpout:127.0.0.1:{port}", "--autopilot", "arducopter")
    cmd = [sys.executable, "-m", "flightstack.app.linktest", "--link",
           f"mavlink:udpin:127.0.0.1:{port}", "--json", "--timeout", "20"]  # fmt: skip
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=90, check=False)
    report = json.loads(done.stdout)
    print(json.dumps(report, indent=1))
    assert done.returncode == 0, done.stdout + done.stderr
    assert report["passed"] is True
    assert report["latency_s"] is not None
