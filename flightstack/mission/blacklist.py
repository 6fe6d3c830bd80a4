"""Frontier blacklist: goals that failed, with the reason, a retry time and an attempt count.

A goal is blacklisted when it turned out ``UNREACHABLE`` (no path), ``TIMEOUT`` (the flight
to it took far too long), ``BLOCKED`` (replanned too often) or ``UNOBSERVABLE`` (reached and
scanned, yet its frontier is still there: the sensor cannot see what it borders).

An entry blocks every frontier goal within ``radius_m`` until its retry time; each further
failure at the same place doubles the delay, and after ``max_attempts`` failures the place is
given up for good. When nothing else is left the mission retries every entry that is not
given up (``release_retryable``) before it declares the exploration complete. This is what
stops the reference's endless retry loop between two unreachable frontiers
(reference_spec.md 10.2, items 2 and 3).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from flightstack.core.errors import ConfigError
from flightstack.core.types import Frontier


class BlacklistReason(enum.Enum):
    """Why a goal was given up."""

    UNREACHABLE = "unreachable"
    TIMEOUT = "timeout"
    BLOCKED = "blocked"
    UNOBSERVABLE = "unobservable"


@dataclass(frozen=True, slots=True)
class BlacklistEntry:
    """One blacklisted place.

    Attributes:
        xy: The goal, m, ENU.
        reason: The latest failure's reason.
        attempts: Failures at this place so far.
        added_s: Time of the latest failure, s.
        retry_at_s: The entry stops blocking at this time, s (inf: given up).
    """

    xy: tuple[float, float]
    reason: BlacklistReason
    attempts: int
    added_s: float
    retry_at_s: float

    @property
    def is_permanent(self) -> bool:
        """True once the place is given up for good."""
        return math.isinf(self.retry_at_s)

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready view."""
        return {
            "x": self.xy[0],
            "y": self.xy[1],
            "reason": self.reason.value,
            "attempts": self.attempts,
            "added_s": self.added_s,
            "retry_at_s": None if self.is_permanent else self.retry_at_s,
        }


class FrontierBlacklist:
    """The blacklist (see the module docstring).

    Args:
        radius_m: Goals this close to an entry are blocked by it, m.
        retry_s: First retry delay, s.
        max_attempts: Failures after which a place is given up.
    """

    def __init__(self, radius_m: float, retry_s: float, max_attempts: int) -> None:
        if not (radius_m > 0.0 and retry_s > 0.0 and max_attempts >= 1):
            raise ConfigError(
                "FrontierBlacklist needs radius_m > 0, retry_s > 0, max_attempts >= 1"
            )
        self._radius = radius_m
        self._retry_s = retry_s
        self._max_attempts = max_attempts
        self._entries: list[BlacklistEntry] = []

    @property
    def entries(self) -> tuple[BlacklistEntry, ...]:
        """Every entry, oldest first."""
        return tuple(self._entries)

    def _find(self, xy: tuple[float, float]) -> int | None:
        for i, entry in enumerate(self._entries):
            if math.dist(entry.xy, xy) <= self._radius:
                return i
        return None

    def add(self, xy: tuple[float, float], reason: BlacklistReason, now_s: float) -> BlacklistEntry:
        """Record a failure at ``xy``; returns the (new or updated) entry."""
        index = self._find(xy)
        attempts = 1 if index is None else self._entries[index].attempts + 1
        if attempts >= self._max_attempts:
            retry_at = math.inf
        else:
            retry_at = now_s + self._retry_s * 2.0 ** (attempts - 1)
        entry = BlacklistEntry(xy, reason, attempts, now_s, retry_at)
        if index is None:
            self._entries.append(entry)
        else:
            self._entries[index] = entry
        return entry

    def blocking(self, xy: tuple[float, float], now_s: float) -> BlacklistEntry | None:
        """The entry that blocks a goal at ``xy`` now, if any."""
        index = self._find(xy)
        if index is None:
            return None
        entry = self._entries[index]
        return entry if now_s < entry.retry_at_s else None

    def split(
        self, frontiers: Sequence[Frontier], now_s: float
    ) -> tuple[list[Frontier], list[Frontier]]:
        """(allowed, blocked) frontiers, each list in the input order."""
        allowed: list[Frontier] = []
        blocked: list[Frontier] = []
        for f in frontiers:
            (blocked if self.blocking(f.goal_xy, now_s) is not None else allowed).append(f)
        return allowed, blocked

    def release_retryable(self, now_s: float) -> int:
        """Make every entry that is not given up retryable now; returns how many.

        ``UNOBSERVABLE`` entries too: a frontier that stays after a scan from its stand-off
        may go with a scan from elsewhere. Each failure there counts an attempt, so a truly
        unobservable place is given up after ``max_attempts``.
        """
        count = 0
        for i, entry in enumerate(self._entries):
            if not entry.is_permanent and entry.retry_at_s > now_s:
                self._entries[i] = replace(entry, retry_at_s=now_s)
                count += 1
        return count

    def forget(self, xy: tuple[float, float]) -> bool:
        """Remove the entry at ``xy`` (the goal was reached after all); True if one was.

        An ``UNOBSERVABLE`` entry stays: reaching the goal is what it failed *after* (the scan
        there left the frontier), so arriving again proves nothing, and forgetting it would
        reset its attempt count, letting a frontier no scan can clear be retried for ever (a
        mission then ends on a coverage plateau instead of complete).
        """
        index = self._find(xy)
        if index is None or self._entries[index].reason is BlacklistReason.UNOBSERVABLE:
            return False
        del self._entries[index]
        return True
