"""Pieces shared by the emulator's protocol servers: counters and link-fault injection.

A server counts what it drops in a ``stats`` dict (``bad_crc``, ``unknown_id``, ...). Link
faults are optional: a ``FaultModel`` (``sim_hil.faults.LinkFaults`` satisfies it) can drop a
packet in either direction and delay outgoing packets on the vehicle clock.

``HandlerErrors`` is what a server calls from the ``except Exception`` at its per-message
boundary (one inbound message, one outgoing telemetry message): it counts the error in
``stats`` and logs it, with the traceback for the first few, so one bad message never ends the
simulator's loop.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
from collections.abc import Callable
from typing import Protocol

import numpy as np

from flightstack.core.errors import ConfigError


class FaultModel(Protocol):
    """What a server needs from ``sim_hil.faults.LinkFaults``."""

    def drop(self, rng: np.random.Generator) -> bool:
        """True when this packet is lost."""
        ...

    def delay_s(self) -> float:
        """Extra one-way latency for this packet, s (vehicle clock)."""
        ...


def count(stats: dict[str, int], key: str, n: int = 1) -> None:
    """Add ``n`` to ``stats[key]``."""
    stats[key] = stats.get(key, 0) + n


class HandlerErrors:
    """Counts and logs the exceptions a server caught at a per-message boundary.

    The first ``traceback_limit`` errors are logged with their traceback, later ones every
    ``log_every``-th time without it (a client repeating a bad request must not flood the log).

    Args:
        server: Name of the server in log lines, e.g. ``mavlink udpin:127.0.0.1:14540``.
        stats: The server's counters.
        logger: Where to log.
        traceback_limit: Errors logged with a traceback.
        log_every: After that, log one error in this many.
    """

    def __init__(
        self,
        server: str,
        stats: dict[str, int],
        logger: logging.Logger,
        traceback_limit: int = 5,
        log_every: int = 1000,
    ) -> None:
        self.server = server
        self._stats = stats
        self._logger = logger
        self._traceback_limit = traceback_limit
        self._log_every = max(1, log_every)
        self.total = 0

    def report(self, key: str, what: str, exc: BaseException) -> None:
        """Count ``exc`` under ``stats[key]`` and log it.

        Args:
            key: The counter, e.g. ``handler_error`` or ``telemetry_error``.
            what: What was being handled, e.g. ``COMMAND_LONG:512``.
            exc: The exception caught.
        """
        count(self._stats, key)
        self.total += 1
        if self.total <= self._traceback_limit:
            self._logger.error(
                "%s: %s while handling %s (counted in stats[%r])",
                self.server,
                type(exc).__name__,
                what,
                key,
                exc_info=exc,
            )
        elif self.total % self._log_every == 0:
            self._logger.error(
                "%s: %d handler errors so far, latest %s while handling %s: %s",
                self.server,
                self.total,
                type(exc).__name__,
                what,
                exc,
            )


class FaultyLink:
    """Applies a ``FaultModel`` to one server's packets and holds delayed ones.

    Args:
        faults: The fault model, or None for a perfect link.
        rng: Source of the drop decisions.
        stats: The server's counters (``fault_drop_rx``, ``fault_drop_tx``).
        send: Puts one outgoing packet on the wire.
    """

    def __init__(
        self,
        faults: FaultModel | None,
        rng: np.random.Generator,
        stats: dict[str, int],
        send: Callable[[bytes], None],
    ) -> None:
        self._faults = faults
        self._rng = rng
        self._stats = stats
        self._send = send
        self._now_s = 0.0
        self._held: list[tuple[float, int, bytes]] = []
        self._tie = itertools.count()

    def set_time(self, now_s: float) -> None:
        """Advance the vehicle clock and release the delayed packets that are due."""
        self._now_s = now_s
        while self._held and self._held[0][0] <= now_s:
            self._send(heapq.heappop(self._held)[2])

    def drop_incoming(self) -> bool:
        """True (and counted) when an incoming packet is lost."""
        if self._faults is not None and self._faults.drop(self._rng):
            count(self._stats, "fault_drop_rx")
            return True
        return False

    def transmit(self, data: bytes) -> None:
        """Send ``data`` now, later, or never, as the fault model says."""
        if self._faults is None:
            self._send(data)
            return
        if self._faults.drop(self._rng):
            count(self._stats, "fault_drop_tx")
            return
        delay = self._faults.delay_s()
        if delay > 0.0:
            heapq.heappush(self._held, (self._now_s + delay, next(self._tie), data))
        else:
            self._send(data)


MAX_TELEMETRY_SCALE = 50.0
"""Above this a scaled 10 Hz stream outruns the emulator's 2 ms poll (500 Hz)."""


def check_telemetry_scale(scale: float) -> None:
    """Validate a telemetry rate multiplier.

    Raises:
        ConfigError: Not a number in [1, ``MAX_TELEMETRY_SCALE``].
    """
    if not (math.isfinite(scale) and 1.0 <= scale <= MAX_TELEMETRY_SCALE):
        raise ConfigError(f"telemetry scale must be in [1, {MAX_TELEMETRY_SCALE:g}], got {scale}")
