"""The ``MocapSource`` interface: the latest pose of one rigid body, with its timestamp.

Implementations live in ``firmware_bridge.mocap`` (libmotioncapture systems: OptiTrack,
Vicon, Qualisys, VRPN; the emulator's own mocap stream in SITL). A source owns its receive
thread and publishes the latest sample; ``close()`` stops it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from flightstack.core.types import Pose


@runtime_checkable
class MocapSource(Protocol):
    """A motion-capture stream for one rigid body."""

    def latest(self) -> Pose | None:
        """The newest pose, or ``None`` before the first sample.

        The pose is in the ENU world frame; ``timestamp_s`` is on the receiving host's
        monotonic clock.
        """
        ...

    def close(self) -> None:
        """Stop receiving (idempotent, bounded in time)."""
        ...
