"""The tick loop: drive a ``MissionExecutive`` at its rate on the vehicle clock until DONE.

It is also the last line of defence around the executive:

* ``KeyboardInterrupt`` (Ctrl-C) aborts the mission, which lands; the loop keeps ticking so
  the landing is supervised. A second Ctrl-C escalates (LAND -> EMERGENCY_LAND).
* An unexpected exception from a tick (a bug, not a ``FlightstackError``) aborts likewise;
  if ticks keep failing, the vehicle is told to land directly and the error is re-raised.
* A wall-clock limit aborts a mission that runs far too long (and stops waiting after a
  grace period for the landing).

Between ticks it waits for the vehicle clock to reach the next tick of a fixed grid
(``next_due``), but on a link clock (one with a measured ``rate``) never longer than that
wait's host time (``wait / rate``):
such a clock holds still while telemetry is late (it may not run ahead of the newest
sample), and waiting for it then would stop the setpoint stream while the vehicle's own time
runs on (at 10x real time, 50 ms of late telemetry is a 0.5 s setpoint gap, enough for a
Crazyflie's watchdog to level out). The extra tick re-sends the setpoint with ``dt = 0``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from flightstack.core.clock import Clock, MonotonicClock
from flightstack.core.errors import ConfigError, FlightstackError
from flightstack.mission.executive import MissionExecutive
from flightstack.mission.states import MissionState
from flightstack.transport.vehicle import VehicleClock

logger = logging.getLogger(__name__)

_MAX_FAILED_TICKS = 20
_MAX_SLEEP_HOST_S = 0.05
"""Longest single host sleep of the wait between ticks, s."""


@runtime_checkable
class RatedClock(Protocol):
    """A vehicle clock that knows its measured rate (vehicle seconds per host second)."""

    @property
    def rate(self) -> float:
        """Vehicle seconds per host second."""
        ...


@dataclass(frozen=True, slots=True)
class RunLimits:
    """Limits of one run.

    Attributes:
        period_s: Tick period on the vehicle clock, s.
        wall_timeout_s: Abort after this much wall time, s.
        landing_grace_s: After an abort for time, stop waiting this much later, s.
    """

    period_s: float = 0.05
    wall_timeout_s: float = 3600.0
    landing_grace_s: float = 60.0

    def __post_init__(self) -> None:
        """All limits must be > 0."""
        if not (self.period_s > 0.0 and self.wall_timeout_s > 0.0 and self.landing_grace_s > 0.0):
            raise ConfigError("RunLimits values must be > 0")


@dataclass
class TickStats:
    """Wall-clock health of the tick loop (a late tick is a late setpoint).

    Attributes:
        ticks: Ticks run.
        max_tick_s: Longest tick, s (wall).
        max_gap_s: Longest wall time between the end of one tick and the start of the next, s.
        slow: (wall duration, state) of ticks longer than ``slow_tick_s``, the latest 50.
        slow_tick_s: Threshold of a slow tick, s.
        tick_s: Every tick's wall duration, s (for percentiles; 8 bytes a tick).
        interval_s: Vehicle time between successive tick starts, s (the setpoint interval the
            vehicle sees: a host stall shows here as a long interval).
    """

    ticks: int = 0
    max_tick_s: float = 0.0
    max_gap_s: float = 0.0
    slow: list[tuple[float, str]] = field(default_factory=list)
    slow_tick_s: float = 0.05
    tick_s: list[float] = field(default_factory=list)
    interval_s: list[float] = field(default_factory=list)

    def record(
        self, tick_s: float, gap_s: float, state: str, interval_s: float | None = None
    ) -> None:
        """Account for one tick (``interval_s``: vehicle time since the previous tick, s)."""
        self.ticks += 1
        self.max_tick_s = max(self.max_tick_s, tick_s)
        self.max_gap_s = max(self.max_gap_s, gap_s)
        self.tick_s.append(tick_s)
        if interval_s is not None:
            self.interval_s.append(interval_s)
        if tick_s > self.slow_tick_s:
            self.slow = [*self.slow[-49:], (tick_s, state)]
            logger.warning("slow tick: %.0f ms in %s", tick_s * 1e3, state)

    def percentile_ms(self, q: float, vehicle: bool = False) -> float:
        """A percentile of the tick durations (wall) or of the intervals between ticks, ms.

        Args:
            q: Percentile, 0..100 (100 is the maximum).
            vehicle: True for the vehicle-time intervals between tick starts.

        Returns:
            The value in ms; 0.0 before any tick.
        """
        values = self.interval_s if vehicle else self.tick_s
        if not values:
            return 0.0
        ordered = sorted(values)
        index = min(len(ordered) - 1, max(0, math.ceil(q / 100.0 * len(ordered)) - 1))
        return ordered[index] * 1e3


def run_mission(
    executive: MissionExecutive,
    clock: VehicleClock,
    limits: RunLimits,
    on_tick: Callable[[MissionExecutive], None] | None = None,
    wall: Clock | None = None,
    stats: TickStats | None = None,
) -> MissionState:
    """Tick until DONE (see the module docstring); returns the final state."""
    wall_clock = wall if wall is not None else MonotonicClock()
    stats = stats if stats is not None else TickStats()
    start = wall_clock.now_s()
    failed_ticks = 0
    timed_out = False
    last_wall = wall_clock.now_s()
    last_now: float | None = None
    due: float | None = None
    while not executive.is_done:
        try:
            now = clock.now_s()
            host_tick = time.monotonic()
            t0 = wall_clock.now_s()
            executive.tick(now)
            t1 = wall_clock.now_s()
            interval = None if last_now is None else now - last_now
            stats.record(t1 - t0, t0 - last_wall, executive.state.value, interval)
            last_wall, last_now = t1, now
            failed_ticks = 0
            if on_tick is not None:
                on_tick(executive)
            elapsed = wall_clock.now_s() - start
            if elapsed > limits.wall_timeout_s and not timed_out:
                timed_out = True
                executive.abort(f"wall-clock limit of {limits.wall_timeout_s:.0f} s reached")
            if elapsed > limits.wall_timeout_s + limits.landing_grace_s:
                logger.error("landing not confirmed %.0f s after the limit", limits.landing_grace_s)
                break
            due = next_due(due, now, limits.period_s)
            rate = clock.rate if isinstance(clock, RatedClock) else math.nan
            host_wait = max(0.0, due - now) / rate if rate > 0.0 else 0.0
            wait_next_tick(clock, due, host_tick + host_wait)
        except KeyboardInterrupt:
            _interrupted(executive)
        except Exception as e:
            if is_interrupt(e):
                _interrupted(executive)
                continue
            failed_ticks += 1
            logger.exception("tick failed (%d in a row)", failed_ticks)
            executive.abort(f"internal error: {type(e).__name__}: {e}")
            if failed_ticks >= _MAX_FAILED_TICKS:
                _land_directly(executive)
                raise
    return executive.state


def is_interrupt(error: BaseException) -> bool:
    """True for a Ctrl-C (or SIGTERM) that reached us wrapped in another exception.

    A ``KeyboardInterrupt`` raised by the signal handler while a numba-compiled function runs
    comes out of its dispatcher as ``SystemError: CPUDispatcher(...) returned a result with
    an exception set``, the interrupt chained to it (CI: a SIGINT during ``beam_end_points``
    ended a mission as "internal error" instead of "operator interrupt").
    """
    seen: set[int] = set()
    e: BaseException | None = error
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _interrupted(executive: MissionExecutive) -> None:
    logger.warning("interrupted: landing (Ctrl-C again escalates)")
    executive.abort("operator interrupt (Ctrl-C)")


def next_due(due_s: float | None, now_s: float, period_s: float) -> float:
    """Vehicle time of the next tick: one period after the tick just due, not after ``now_s``.

    Counting each period from the tick's actual start let every late wake-up (the sleep's
    overshoot, a clock that advances in steps) push all later ticks back: 20 Hz ticks ran at
    19.9 Hz, and a 1-s window held 19 setpoints (``scripts/load_test.py``). Ticks stay on a
    fixed grid while they are less than one period off it; beyond that (a host stall, a
    held link clock) the grid restarts at ``now_s``, so the loop never bursts to catch up.

    Args:
        due_s: When the tick that just ran was due (None before the first), s.
        now_s: The vehicle time it started at, s.
        period_s: Tick period, s.

    Returns:
        When the next tick is due, s (vehicle clock).
    """
    if due_s is None or abs(now_s - due_s) >= period_s:
        return now_s + period_s
    return due_s + period_s


def wait_next_tick(clock: VehicleClock, until_s: float, host_deadline_s: float) -> None:
    """Wait until vehicle time ``until_s``; on a ``RatedClock`` no later than a host time.

    Args:
        clock: The vehicle clock.
        until_s: Vehicle time of the next tick, s.
        host_deadline_s: ``time.monotonic()`` by which to return anyway (a ``RatedClock``
            only: the host time the period takes at the clock's rate), s.
    """
    rate = clock.rate if isinstance(clock, RatedClock) else math.nan
    if not (math.isfinite(rate) and rate > 0.0):
        clock.sleep_s(max(0.0, until_s - clock.now_s()))
        return
    while True:
        remaining = until_s - clock.now_s()
        host_left = host_deadline_s - time.monotonic()
        if remaining <= 0.0 or host_left <= 0.0:
            return
        time.sleep(min(remaining / rate, host_left, _MAX_SLEEP_HOST_S))


def _land_directly(executive: MissionExecutive) -> None:
    try:
        executive.ctx.vehicle.action.land(timeout_s=executive.ctx.config.command_timeout_s)
    except FlightstackError:
        logger.exception("direct landing command failed too")
