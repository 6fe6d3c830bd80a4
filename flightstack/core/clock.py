"""Clocks: where the executive's time comes from.

The executive never calls ``time.time()`` itself; it asks a ``Clock``. In SITL the clock is
the vehicle's (so a mission runs faster than real time), in unit tests a ``ManualClock``.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """A source of time in seconds."""

    def now_s(self) -> float:
        """Current time, s (monotonic on this clock)."""
        ...


class MonotonicClock:
    """Wall-clock monotonic time (``time.monotonic``)."""

    def now_s(self) -> float:
        """Current monotonic time, s."""
        return time.monotonic()


class ManualClock:
    """A clock that moves only when told to (tests, lockstep simulation)."""

    def __init__(self, start_s: float = 0.0) -> None:
        """Start at ``start_s`` seconds."""
        self._now_s = start_s

    def now_s(self) -> float:
        """Current time, s."""
        return self._now_s

    def advance(self, dt_s: float) -> float:
        """Move time forward by ``dt_s`` (>= 0) seconds and return the new time."""
        if dt_s < 0.0:
            raise ValueError(f"ManualClock cannot go backwards (dt_s={dt_s})")
        self._now_s += dt_s
        return self._now_s
