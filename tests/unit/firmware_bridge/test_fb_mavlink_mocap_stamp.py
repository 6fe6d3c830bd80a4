"""External-pose stamps never run ahead of a stalled SITL (ArduPilot's jitter filter)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from firmware_bridge.mavlink.offboard import MavlinkMocap
from flightstack.transport.timing import LinkClock


class _Host:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _mocap(clock: LinkClock) -> MavlinkMocap:
    return MavlinkMocap(SimpleNamespace(clock=clock, io=SimpleNamespace(boot_host_s=0.0)))  # type: ignore[arg-type]


def test_a_stalled_sitl_gets_pose_stamps_near_its_own_time_not_the_extrapolated_clock() -> None:
    # A SITL at 5x stalls for 0.1 s of host time (its time stops): our clock runs on to its
    # 0.5 s lead. ArduPilot's jitter filter takes a stamp from its future as a shorter link
    # lag, and then maps its next 100 poses 0.49 s into the past; the stamp stays within
    # 50 ms of the newest vehicle time instead.
    host = _Host()
    clock = LinkClock(host, max_lead_s=0.5, hold_host_s=0.25)
    for i in range(400):  # 28 Hz of vehicle telemetry at 5x, 2.9 s of host time
        host.t = 100.0 + i / 140.0
        clock.stamp(30.0 + i / 28.0)
    newest = 30.0 + 399 / 28.0
    mocap = _mocap(clock)
    host.t += 0.004  # between two messages: the extrapolated clock, as before
    assert mocap._stamp_usec() == int(clock.now_s() * 1e6)
    host.t += 0.1  # the stall
    assert clock.now_s() == pytest.approx(newest + 0.5)
    assert clock.newest_s() == pytest.approx(newest)
    assert mocap._stamp_usec() <= int((newest + 0.05) * 1e6)
