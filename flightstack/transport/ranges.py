"""The ``RangeSource`` interface: rangefinder beams that do not come through the vehicle link.

Rigs whose rangefinders sit on a CAN bus (``firmware_bridge.can``) read them through a
``RangeSource``; the source stamps its scans with a clock the caller picks (e.g. the vehicle's
``clock.now_s``), so they line up with the vehicle's telemetry.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from flightstack.core.types import RangeScan


@runtime_checkable
class RangeSource(Protocol):
    """The latest horizontal scan of a set of rangefinders."""

    def latest(self) -> RangeScan | None:
        """The newest scan (body frame; ``timestamp_s`` on the source's clock) or None."""
        ...

    def close(self) -> None:
        """Stop receiving (idempotent, bounded in time)."""
        ...
