"""Faults against the emulator: each gives a typed error with a clear message within its timeout.

Refused arm (no position source: the emulator's internal mocap is off), a link lost mid-flight
(the emulator process is killed), a closed port. Unit tests cover the rest (unknown scheme,
no heartbeat, closed TCP port) without an emulator.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest

from flightstack.app.wiring import make_vehicle, open_vehicle
from flightstack.core.errors import CommandRejected, LinkTimeout, TransportError
from flightstack.core.types import Setpoint
from flightstack.transport import LinkEventKind, LinkLost, LinkState, NotReady, Vehicle
from tests.contract.conftest import Emulator, free_port


def _mavlink(emulator_factory: Callable[..., Emulator], *extra: str) -> tuple[Emulator, Vehicle]:
    port = free_port()
    emu = emulator_factory("--mavlink", f"udpout:127.0.0.1:{port}", *extra)
    return emu, open_vehicle(f"mavlink:udpin:127.0.0.1:{port}", timeout_s=15.0)


def _crtp(emulator_factory: Callable[..., Emulator], *extra: str) -> tuple[Emulator, Vehicle]:
    port = free_port()
    emu = emulator_factory("--crtp", f"udp://127.0.0.1:{port}", "--autopilot", "crazyflie",
                           "--vehicle", "crazyflie", *extra)  # fmt: skip
    return emu, open_vehicle(f"crazyflie:udp://127.0.0.1:{port}", timeout_s=15.0)


def _fly(vehicle: Vehicle) -> None:
    vehicle.link.wait_ready(10.0)
    vehicle.action.arm(timeout_s=5.0)
    vehicle.action.takeoff(1.0, timeout_s=5.0)
    deadline = time.monotonic() + 10.0
    while (p := vehicle.telemetry.pose()) is None or p.z < 0.5:
        assert time.monotonic() < deadline, "no take-off"
        time.sleep(0.02)
    vehicle.offboard.start(Setpoint(p.x, p.y, 1.0, p.yaw), timeout_s=5.0)


def _until_lost(vehicle: Vehicle, budget_s: float) -> float:
    """Stream setpoints until the bridge raises LinkLost; returns the time it took."""
    t0 = time.monotonic()
    p = vehicle.telemetry.pose()
    assert p is not None
    while time.monotonic() - t0 < budget_s:
        if vehicle.link.status().state is LinkState.LOST:
            break
        vehicle.offboard.send(Setpoint(p.x, p.y, 1.0, p.yaw))
        time.sleep(0.05)
    took = time.monotonic() - t0
    with pytest.raises(LinkLost, match="link lost"):
        vehicle.offboard.send(Setpoint(p.x, p.y, 1.0, p.yaw))
    return took


def test_mavlink_without_a_position_is_not_ready_and_refuses_to_arm(
    emulator_factory: Callable[..., Emulator],
) -> None:
    _, vehicle = _mavlink(emulator_factory, "--no-internal-mocap")
    try:
        t0 = time.monotonic()
        with pytest.raises(NotReady, match="waiting for") as not_ready:
            vehicle.link.wait_ready(1.0)
        assert time.monotonic() - t0 < 2.0
        print(not_ready.value)
        with pytest.raises(CommandRejected) as refused:
            vehicle.action.arm(timeout_s=3.0)
        print(refused.value)
        assert "position" in refused.value.reason.lower()
    finally:
        vehicle.close()


def test_crtp_without_a_position_refuses_to_arm(emulator_factory: Callable[..., Emulator]) -> None:
    _, vehicle = _crtp(emulator_factory, "--no-internal-mocap")
    try:
        with pytest.raises(NotReady, match="can be armed"):
            vehicle.link.wait_ready(1.0)
        with pytest.raises(CommandRejected, match="supervisor refused arming") as refused:
            vehicle.action.arm(timeout_s=3.0)
        print(refused.value)
    finally:
        vehicle.close()


@pytest.mark.parametrize("protocol", ["mavlink", "crtp"])
def test_link_lost_mid_flight(protocol: str, emulator_factory: Callable[..., Emulator]) -> None:
    emu, vehicle = (_mavlink if protocol == "mavlink" else _crtp)(emulator_factory)
    try:
        _fly(vehicle)
        emu.kill()
        took = _until_lost(vehicle, budget_s=6.0)
        print(f"{protocol}: LinkLost {took:.2f} s after the emulator died")
        assert took < 5.0
        assert any(e.kind is LinkEventKind.LOST for e in vehicle.link.poll_events())
        with pytest.raises(LinkLost):
            vehicle.action.land(timeout_s=1.0)
    finally:
        vehicle.close()


def test_crtp_closed_port_fails_within_the_timeout() -> None:
    vehicle = make_vehicle(f"crazyflie:udp://127.0.0.1:{free_port()}")
    t0 = time.monotonic()
    with pytest.raises((TransportError, LinkTimeout)) as info:
        vehicle.connect(timeout_s=2.0)
    print(info.value)
    assert time.monotonic() - t0 < 3.0
