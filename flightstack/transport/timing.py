"""Clocks and rate meters shared by vehicles.

* ``ManualVehicleClock`` wraps a ``ManualClock`` for the fake: ``sleep_s`` advances it.
* ``LinkClock`` is a bridge's vehicle clock, estimated from the timestamps the vehicle puts
  in its messages (MAVLink ``time_boot_ms``, CRTP log ticks): a SITL running at 5x real time
  gives a clock running at 5x, so an executive ticking on it behaves as on the real vehicle.
  When the link goes silent the clock keeps running at the last measured rate, so telemetry
  timestamps fall behind it and staleness is visible.
* ``SetpointMeter`` measures what an offboard stream really sent.
"""

from __future__ import annotations

import collections
import itertools
import threading
import time
from collections.abc import Callable

from flightstack.core.clock import ManualClock
from flightstack.core.errors import ConfigError
from flightstack.transport.vehicle import SetpointStats

_MIN_RATE = 0.05
_MAX_RATE = 1000.0
_REBOOT_JUMP_S = 1.0
_REFIT_EVERY_S = 0.05
"""Host time between two full refits of the clock model, s. The refit scans the whole window
(every sample of the last ``window_s``): done on every stamp, at a 10x SITL's few thousand
messages a second, it took half the flight process's CPU."""
_FIRST_FIT_SPAN_S = 0.2
"""Host time of samples the first rate estimate needs, s (later fits use a quarter window).

Until the rate is measured the clock runs at 1x, so a 10x SITL's executive ticks at a tenth
of its rate: with a 1 s first fit, take-off and the first spin-scan ran at 2 Hz (vehicle
time) and fused one range reading in five. 0.2 s of 10x telemetry is hundreds of stamps;
the refits that follow, every ``_REFIT_EVERY_S``, take over as the window fills.
"""
_FIRST_FIT_MIN_SAMPLES = 50
"""Stamps the early fit needs: a few stamps from the connection handshake (a real link at
1x, or a link that has not started its log blocks yet) keep the 1x default until the
quarter window, instead of a rate fitted to two or three bunched stamps."""


class ManualVehicleClock:
    """A vehicle clock over a ``ManualClock``: time moves only when someone sleeps."""

    def __init__(self, clock: ManualClock) -> None:
        self._clock = clock

    @property
    def manual(self) -> ManualClock:
        """The wrapped manual clock."""
        return self._clock

    def now_s(self) -> float:
        """Current time, s."""
        return self._clock.now_s()

    def sleep_s(self, dt_s: float) -> None:
        """Advance the clock by ``dt_s`` seconds (negative values are treated as zero)."""
        self._clock.advance(max(0.0, dt_s))


class LinkClock:
    """Vehicle time estimated from the vehicle's own message timestamps.

    Thread-safe: the bridge's I/O thread calls ``stamp``, anyone calls ``now_s``. The model is
    ``vehicle = offset + rate * host`` fitted over a sliding window of samples; the offset is
    taken from the least-delayed sample so that ``now_s()`` is never behind a received stamp.
    A vehicle reboot (its time going back by more than a second) starts a new epoch so the
    clock stays monotonic.
    """

    def __init__(
        self,
        host_clock: Callable[[], float] = time.monotonic,
        window_s: float = 4.0,
        max_lead_s: float = 0.5,
        hold_host_s: float = 0.25,
    ) -> None:
        if window_s <= 0.0 or max_lead_s <= 0.0 or hold_host_s < 0.0:
            raise ConfigError("LinkClock needs window_s > 0, max_lead_s > 0, hold_host_s >= 0")
        self._host = host_clock
        self._window_s = window_s
        self._max_lead_s = max_lead_s
        self._hold_host_s = hold_host_s
        self._lock = threading.Lock()
        self._samples: collections.deque[tuple[float, float]] = collections.deque()
        self._rate = 1.0
        self._offset = 0.0
        self._epoch_s = 0.0
        self._last_raw: float | None = None
        self._last_host = 0.0
        self._last_now = 0.0
        self._refit_host = -float("inf")
        self._measured = False

    @property
    def rate(self) -> float:
        """Measured vehicle seconds per host second (1.0 until measured)."""
        with self._lock:
            return self._rate

    @property
    def rate_measured(self) -> bool:
        """Whether ``rate`` comes from the vehicle's stamps yet (not the 1.0 it starts at)."""
        with self._lock:
            return self._measured

    def stamp(self, vehicle_time_s: float) -> float:
        """Record a vehicle timestamp as just received and return it on this clock, s."""
        host_now = self._host()
        with self._lock:
            if self._last_raw is not None and vehicle_time_s < self._last_raw - _REBOOT_JUMP_S:
                self._epoch_s = max(self._last_now, self._last_mapped()) - vehicle_time_s
                self._samples.clear()
            self._last_raw = vehicle_time_s
            mapped = vehicle_time_s + self._epoch_s
            self._last_host = host_now
            self._samples.append((host_now, mapped))
            while self._samples and host_now - self._samples[0][0] > self._window_s:
                self._samples.popleft()
            if len(self._samples) == 1 or host_now - self._refit_host >= _REFIT_EVERY_S:
                self._refit()
                self._refit_host = host_now
            else:
                # Between refits the rate is fixed, so the least-delayed sample is a running
                # max; samples leaving the window only lower it, which waits for the refit.
                self._offset = max(self._offset, mapped - self._rate * host_now)
            return mapped

    def _last_mapped(self) -> float:
        return self._samples[-1][1] if self._samples else 0.0

    def newest_s(self) -> float:
        """The newest vehicle timestamp received, on this clock, s (0.0 before any).

        Unlike ``now_s()`` it is never ahead of the vehicle: while a lockstep SITL is stalled
        (its time stops) ``now_s()`` keeps extrapolating, up to ``max_lead_s`` past it.
        """
        with self._lock:
            return self._last_mapped()

    def _refit(self) -> None:
        first_host, first_veh = self._samples[0]
        last_host, last_veh = self._samples[-1]
        span = last_host - first_host
        early = span >= _FIRST_FIT_SPAN_S and len(self._samples) >= _FIRST_FIT_MIN_SAMPLES
        if (early or span >= 0.25 * self._window_s) and last_veh > first_veh:
            rate = (last_veh - first_veh) / (last_host - first_host)
            self._rate = min(_MAX_RATE, max(_MIN_RATE, rate))
            self._measured = True
        self._offset = max(veh - self._rate * host for host, veh in self._samples)

    def now_s(self) -> float:
        """Current vehicle time, s (monotonic; 0.0 until the first vehicle timestamp).

        Between samples the clock extrapolates at the measured rate, but runs at most
        ``max_lead_s`` ahead of the newest sample until the vehicle has been silent for
        ``hold_host_s`` of host time: a simulator that stalls (its time stops) then does not
        appear to have advanced, while a silent link still makes telemetry visibly stale.
        """
        host_now = self._host()
        with self._lock:
            if not self._samples:
                return self._last_now
            newest = self._samples[-1][1]
            silent_host = max(0.0, host_now - self._last_host - self._hold_host_s)
            cap = newest + self._max_lead_s + silent_host * self._rate
            now = max(self._last_now, min(self._offset + self._rate * host_now, cap))
            self._last_now = now
            return now

    def sleep_s(self, dt_s: float) -> None:
        """Sleep until the vehicle clock has advanced by ``dt_s`` seconds."""
        self.sleep_until(self.now_s() + dt_s)

    def sleep_until(self, t_s: float) -> None:
        """Sleep until ``now_s() >= t_s`` (re-reading the rate, so a rate change is followed)."""
        while True:
            remaining = t_s - self.now_s()
            if remaining <= 0.0:
                return
            time.sleep(min(remaining / self.rate, 0.05))


class SetpointMeter:
    """Counts setpoints and measures their rate over a sliding window (thread-safe)."""

    def __init__(self, window_s: float = 2.0) -> None:
        if window_s <= 0.0:
            raise ConfigError(f"SetpointMeter window_s must be > 0, got {window_s}")
        self._window_s = window_s
        self._lock = threading.Lock()
        self._times: collections.deque[float] = collections.deque()
        self._sent = 0

    def reset(self) -> None:
        """Forget everything (a new stream starts)."""
        with self._lock:
            self._times.clear()
            self._sent = 0

    def record(self, t_s: float) -> None:
        """Record one setpoint sent at ``t_s`` (vehicle clock)."""
        with self._lock:
            self._sent += 1
            self._times.append(t_s)
            while self._times and t_s - self._times[0] > self._window_s:
                self._times.popleft()

    def stats(self) -> SetpointStats:
        """Rate and worst gap over the window."""
        with self._lock:
            times = list(self._times)
            sent = self._sent
        if len(times) < 2:
            return SetpointStats(sent, 0.0, 0.0, times[-1] if times else None)
        span = times[-1] - times[0]
        rate = (len(times) - 1) / span if span > 0.0 else 0.0
        gap = max(b - a for a, b in itertools.pairwise(times))
        return SetpointStats(sent, rate, gap, times[-1])
