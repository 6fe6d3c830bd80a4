"""The one contract: the link-test sequence passes on every ``Vehicle`` implementation.

connect, arm, take off to 1 m, hold within 0.1 m for 5 s, move 1 m toward the most open
direction and arrive within 0.1 m, ranges consistent with the world, land, disarm; against the
fake, against MAVLink (ArduCopter-like and PX4-like) to the emulator, and against CRTP (cflib)
to the emulator.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest

from flightstack.app.linktest import report_from_outcome
from flightstack.app.linktest_checks import CheckStatus, LinktestConfig, SequenceOutcome
from flightstack.app.linktest_sequence import run_sequence
from flightstack.app.wiring import make_vehicle
from flightstack.core.clock import ManualClock
from flightstack.transport import Vehicle
from flightstack.transport.fake import FakeVehicle
from flightstack.transport.fake_world import RoomWorld
from sim_hil.world import World
from tests.contract.conftest import Emulator, free_port, world_model

RANGE_STEPS = ("ranges", "ranges_consistent")


def _run(vehicle: Vehicle, world: Callable[..., object] | None, label: str) -> SequenceOutcome:
    t0 = time.monotonic()
    try:
        outcome = run_sequence(vehicle, LinktestConfig(), world=world, connect_timeout_s=15.0)  # type: ignore[arg-type]
    finally:
        vehicle.close()
    print(report_from_outcome(label, outcome, time.monotonic() - t0, False).to_text())
    return outcome


def _assert_passed(outcome: SequenceOutcome) -> None:
    failed = [c for c in outcome.checks if c.status not in (CheckStatus.PASS, CheckStatus.SKIP)]
    assert not failed, failed
    assert outcome.passed


def test_fake_with_rangefinders() -> None:
    room = RoomWorld(poles=((1.2, 0.4, 0.1),))
    vehicle = FakeVehicle(ManualClock(), range_model=room)
    outcome = _run(vehicle, room, "fake:room+pole")
    _assert_passed(outcome)
    assert all(c.status is CheckStatus.PASS for c in outcome.checks)
    assert outcome.setpoint_rate_hz == pytest.approx(30.0, rel=0.01)


def test_fake_without_rangefinders_skips_the_range_steps() -> None:
    outcome = _run(FakeVehicle(ManualClock()), None, "fake:")
    _assert_passed(outcome)
    statuses = {c.name: c.status for c in outcome.checks}
    assert all(statuses[name] is CheckStatus.SKIP for name in RANGE_STEPS)
    assert statuses["move"] is CheckStatus.PASS


@pytest.mark.parametrize("autopilot", ["arducopter", "px4"])
def test_mavlink_to_the_emulator(
    autopilot: str, emulator_factory: Callable[..., Emulator], world: tuple[World, object]
) -> None:
    port = free_port()
    emulator_factory("--mavlink", f"udpout:127.0.0.1:{port}", "--autopilot", autopilot)
    vehicle = make_vehicle(f"mavlink:udpin:127.0.0.1:{port}")
    outcome = _run(vehicle, world_model(world[0]), f"mavlink ({autopilot})")
    _assert_passed(outcome)
    assert outcome.autopilot == ("px4" if autopilot == "px4" else "ardupilot")
    assert outcome.setpoint_rate_hz is not None
    assert outcome.setpoint_rate_hz >= 10.0


def test_crtp_to_the_emulator(
    emulator_factory: Callable[..., Emulator], world: tuple[World, object]
) -> None:
    port = free_port()
    emulator_factory("--crtp", f"udp://127.0.0.1:{port}", "--autopilot", "crazyflie",
                     "--vehicle", "crazyflie")  # fmt: skip
    vehicle = make_vehicle(f"crazyflie:udp://127.0.0.1:{port}")
    outcome = _run(vehicle, world_model(world[0]), "crazyflie (CRTP)")
    _assert_passed(outcome)
    assert outcome.setpoint_rate_hz is not None
    assert outcome.setpoint_rate_hz >= 20.0
