"""LinkClock (vehicle time from message stamps), SetpointMeter, RoomWorld geometry."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from flightstack.core.types import Pose
from flightstack.transport.fake_world import RoomWorld
from flightstack.transport.timing import LinkClock, SetpointMeter


class _Host:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_link_clock_measures_a_sitl_running_four_times_real_time() -> None:
    host = _Host()
    clock = LinkClock(host, window_s=2.0)
    assert clock.now_s() == 0.0  # nothing received yet
    for i in range(100):  # 30 Hz vehicle messages at 4x
        host.t = 100.0 + i / 120.0
        clock.stamp(5.0 + i / 30.0)
    assert clock.rate == pytest.approx(4.0, rel=1e-6)
    host.t += 1.0 / 240.0
    assert clock.now_s() == pytest.approx(5.0 + 99 / 30.0 + 1.0 / 60.0, abs=1e-9)


def test_link_clock_refits_its_window_a_few_times_a_second_not_per_message(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A 10x SITL sends thousands of stamped messages a second; a full-window refit on each
    took half the flight process's CPU. The clock stays right and never behind a stamp."""
    host = _Host()
    clock = LinkClock(host, window_s=4.0)
    refits = 0
    full = clock._refit

    def counted() -> None:
        nonlocal refits
        refits += 1
        full()

    monkeypatch.setattr(clock, "_refit", counted)
    for i in range(3000):  # 3 s at 1 kHz, vehicle at 10x with up to 6 ms of jitter
        host.t = 100.0 + i / 1000.0
        mapped = clock.stamp(i / 100.0 + 0.001 * (i % 7))
        assert clock.now_s() >= mapped - 1e-9  # never behind a received stamp
    assert refits <= 3.0 / 0.05 + 2
    assert clock.rate == pytest.approx(10.0, rel=1e-3)


def test_link_clock_learns_a_10x_rate_within_a_quarter_second_of_host_time() -> None:
    """Until it has a rate the clock runs at 1x and a 10x SITL ticks at a tenth of its rate:
    the take-off and first spin of every mission used to run at 2 Hz of vehicle time."""
    host = _Host()
    clock = LinkClock(host, window_s=4.0)
    assert not clock.rate_measured
    for i in range(250):  # 0.25 s of host time, 1 kHz of stamps at 10x with 3 ms jitter
        host.t = 100.0 + i / 1000.0
        clock.stamp(i / 100.0 - 0.003 * (i % 4 == 0))
    assert clock.rate == pytest.approx(10.0, rel=0.05)
    assert clock.rate_measured  # what MavlinkVehicle.connect waits for
    host.t += 0.005  # 5 ms of host time later: 50 ms of vehicle time
    assert clock.now_s() == pytest.approx(2.49 + 0.05, abs=0.01)


def test_link_clock_keeps_1x_on_a_few_bunched_handshake_stamps() -> None:
    host = _Host()
    clock = LinkClock(host, window_s=4.0)
    for i in range(6):  # 0.3 s of host time, six stamps that barely advance
        host.t = 100.0 + i * 0.06
        clock.stamp(2.0 + i * 0.001)
    assert clock.rate == 1.0  # not 0.02: too few stamps for an early fit
    assert not clock.rate_measured
    for i in range(4500):  # then the log blocks run at 10x, until the handshake leaves the window
        host.t = 100.4 + i / 1000.0
        clock.stamp(3.0 + i / 100.0)
    assert clock.rate == pytest.approx(10.0, rel=1e-3)


def test_link_clock_holds_during_a_short_stall_then_shows_staleness() -> None:
    host = _Host()
    clock = LinkClock(host, max_lead_s=0.1, hold_host_s=0.25)
    for i in range(50):
        host.t = 100.0 + i * 0.1
        clock.stamp(i * 0.1)
    last = 4.9
    host.t += 0.2  # a short stall: the clock does not run away from the vehicle
    assert clock.now_s() == pytest.approx(last + 0.1)
    host.t += 2.0  # a long silence: staleness grows
    assert clock.now_s() > last + 1.5


def test_link_clock_is_monotonic_across_a_vehicle_reboot() -> None:
    host = _Host()
    clock = LinkClock(host)
    for i in range(20):
        host.t = 100.0 + i * 0.1
        clock.stamp(50.0 + i * 0.1)
    before = clock.now_s()
    host.t += 0.1
    mapped = clock.stamp(0.01)  # rebooted: its time starts over
    assert mapped >= before
    assert clock.now_s() >= before


def test_setpoint_meter_rate_and_gap() -> None:
    meter = SetpointMeter(window_s=10.0)
    times = [i * 0.05 for i in range(20)] + [1.5]
    for t in times:
        meter.record(t)
    stats = meter.stats()
    assert stats.sent == 21
    assert stats.max_gap_s == pytest.approx(0.55)
    assert stats.rate_hz == pytest.approx(20 / 1.5)
    meter.reset()
    assert meter.stats().sent == 0


def test_room_world_known_distances() -> None:
    world = RoomWorld(poles=((1.0, 0.0, 0.1),))
    scan = world(Pose(0.0, 0.0, 1.0, yaw=0.0))
    front, left, back, right = scan.ranges_m
    assert front == pytest.approx(0.9)
    assert left == pytest.approx(2.5)
    assert back == pytest.approx(2.5)
    assert right == pytest.approx(2.5)
    turned = world(Pose(0.0, 0.0, 1.0, yaw=math.pi / 2.0))
    assert turned.ranges_m[3] == pytest.approx(0.9)  # the right beam now faces east


@given(st.floats(-2.4, 2.4), st.floats(-2.4, 2.4), st.floats(-math.pi, math.pi))
def test_room_world_beams_end_on_the_walls(x: float, y: float, yaw: float) -> None:
    world = RoomWorld(max_range_m=20.0)
    for k in range(4):
        heading = yaw + k * math.pi / 2.0
        d = world.distance(x, y, heading)
        hx, hy = x + d * math.cos(heading), y + d * math.sin(heading)
        assert max(abs(hx), abs(hy)) == pytest.approx(2.5, abs=1e-9)


def test_link_clock_newest_is_the_last_stamp_never_the_extrapolation() -> None:
    host = _Host()
    clock = LinkClock(host, max_lead_s=0.5, hold_host_s=0.25)
    assert clock.newest_s() == 0.0
    for i in range(200):
        host.t = 100.0 + i * 0.02
        clock.stamp(i * 0.1)  # 5x
    assert clock.rate == pytest.approx(5.0)
    host.t += 0.2  # a stall: now_s() leads, newest_s() does not
    assert clock.now_s() == pytest.approx(19.9 + 0.5)
    assert clock.newest_s() == pytest.approx(19.9)
