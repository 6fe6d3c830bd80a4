"""The behaviour protocol: ``on_enter`` / ``update(ctx, dt_s) -> Outcome | None`` / ``on_exit``.

``update`` returns None while the behaviour is still running. Each behaviour has a
deadline (``timeout_s``, measured from ``on_enter`` on the vehicle clock); the executive
turns a passed deadline into ``Outcome.TIMED_OUT``. Faults are ``FlightstackError``
exceptions, which the executive turns into ``Outcome.FAILED``.
"""

from __future__ import annotations

import math
from typing import Protocol

from flightstack.mission.context import MissionContext
from flightstack.mission.states import Outcome


class Behavior(Protocol):
    """One state's behaviour."""

    def timeout_s(self, ctx: MissionContext) -> float:
        """Deadline from entry, s (``math.inf`` for none)."""
        ...

    def on_enter(self, ctx: MissionContext) -> None:
        """Called once when the state is entered."""
        ...

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """One tick; None while still running."""
        ...

    def on_exit(self, ctx: MissionContext) -> None:
        """Called once when the state is left."""
        ...


class BaseBehavior:
    """No-op hooks and no deadline; subclasses override what they need."""

    def timeout_s(self, ctx: MissionContext) -> float:
        """No deadline."""
        return math.inf

    def on_enter(self, ctx: MissionContext) -> None:
        """Nothing to do."""

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """Still running."""
        return None

    def on_exit(self, ctx: MissionContext) -> None:
        """Nothing to do."""
