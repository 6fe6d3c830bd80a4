"""Latest-value snapshot store and event queue, the seam between a bridge's thread and callers.

A bridge's I/O thread writes into a ``TelemetryStore`` and pushes ``LinkEvent``s into an
``EventQueue``; the executive's thread reads them. Values are immutable dataclasses, so a
lock around each swap is all the synchronisation needed.

Range scans are the exception to "latest value": each one is a slice of the map, so the
store also queues them (``new_ranges``, bounded) for a reader that falls behind: a tick loop
late by more than a reading interval (a loaded machine, a high emulator speed-up) would
otherwise fuse only the last scan of each tick.
"""

from __future__ import annotations

import collections
import threading

from flightstack.core.types import Pose, RangeScan, Twist
from flightstack.transport.vehicle import BatteryState, LinkEvent, VehicleState

RANGES_QUEUE_LEN = 256
"""Scans ``new_ranges`` keeps for a slow reader (12.8 s of a 20 Hz rangefinder)."""


class TelemetryStore:
    """Thread-safe latest-value telemetry; implements the ``Telemetry`` protocol."""

    def __init__(self, ranges_queue_len: int = RANGES_QUEUE_LEN) -> None:
        self._lock = threading.Lock()
        self._scans: collections.deque[RangeScan] = collections.deque(maxlen=ranges_queue_len)
        self._pose: Pose | None = None
        self._velocity: Twist | None = None
        self._ranges: RangeScan | None = None
        self._battery: BatteryState | None = None
        self._state: VehicleState | None = None

    def set_pose(self, pose: Pose) -> None:
        """Publish a pose."""
        with self._lock:
            self._pose = pose

    def set_velocity(self, velocity: Twist) -> None:
        """Publish a velocity."""
        with self._lock:
            self._velocity = velocity

    def set_ranges(self, ranges: RangeScan) -> None:
        """Publish a range scan (also queued for ``new_ranges``)."""
        with self._lock:
            self._ranges = ranges
            self._scans.append(ranges)

    def set_battery(self, battery: BatteryState) -> None:
        """Publish a battery state."""
        with self._lock:
            self._battery = battery

    def set_state(self, state: VehicleState) -> None:
        """Publish an armed / flying state."""
        with self._lock:
            self._state = state

    def pose(self) -> Pose | None:
        """Latest pose, ENU."""
        with self._lock:
            return self._pose

    def velocity(self) -> Twist | None:
        """Latest velocity, ENU."""
        with self._lock:
            return self._velocity

    def ranges(self) -> RangeScan | None:
        """Latest range scan, body frame."""
        with self._lock:
            return self._ranges

    def new_ranges(self) -> list[RangeScan]:
        """Every scan published since the last call, oldest first.

        The oldest beyond the queue's length are dropped.
        """
        with self._lock:
            scans = list(self._scans)
            self._scans.clear()
            return scans

    def battery(self) -> BatteryState | None:
        """Latest battery state."""
        with self._lock:
            return self._battery

    def state(self) -> VehicleState | None:
        """Latest armed / flying state."""
        with self._lock:
            return self._state


class EventQueue:
    """A bounded, thread-safe FIFO of ``LinkEvent`` (the oldest are dropped when full)."""

    def __init__(self, maxlen: int = 256) -> None:
        self._lock = threading.Lock()
        self._events: collections.deque[LinkEvent] = collections.deque(maxlen=maxlen)

    def push(self, event: LinkEvent) -> None:
        """Queue one event."""
        with self._lock:
            self._events.append(event)

    def drain(self) -> list[LinkEvent]:
        """Remove and return every queued event, oldest first."""
        with self._lock:
            events = list(self._events)
            self._events.clear()
            return events
