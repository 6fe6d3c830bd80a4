"""Why exploration ends: no reachable frontier, a coverage plateau, or a budget.

Reasons (the summary's ``termination_reason``):

* ``complete``: no reachable frontier is left (blacklisted ones were retried first), and
  none is held back but as unobservable (reached and scanned, and still there);
* ``frontiers unreachable``: no frontier is left to fly to, but some are held back because
  no path led there, their paths stayed blocked or their flights timed out: the map is not
  known to be complete (SITL, generic airframe, high density: a vehicle squeezed between a
  pole and the fence had every path blocked and ended at 23 % known; in 188 "complete"
  ends of the arena and default runs of 2026-12-25 the only two that held frontiers back
  ended at 23 % and 41 % known);
* ``coverage plateau``: the known fraction grew less than ``plateau_min_gain`` over the last
  ``plateau_decisions`` decisions that flew somewhere or arrived at their goal (a choice
  rejected at once, e.g. an unreachable goal, is not counted; a goal reached where the
  vehicle already is, is);
* ``time budget`` / ``distance budget`` / ``battery budget``: a budget of ``BudgetConfig``;
* set by failsafes: ``battery reserve``, ``geofence``.
"""

from __future__ import annotations

from collections import deque

from flightstack.mission.config import BudgetConfig
from flightstack.mission.context import MissionContext

COMPLETE = "complete"
HELD_BACK = "frontiers unreachable"
PLATEAU = "coverage plateau"


class TerminationMonitor:
    """Checks the budgets and the plateau at each decision."""

    def __init__(self, config: BudgetConfig) -> None:
        self.config = config
        self._known: deque[float] = deque(maxlen=config.plateau_decisions + 1)
        self._sampled_at: tuple[float, int] | None = None

    def check(self, ctx: MissionContext, known_fraction: float) -> str:
        """The reason to stop exploring now, or "" to go on (records the coverage)."""
        cfg = self.config
        progress = (ctx.distance_m, ctx.arrivals)
        last = self._sampled_at
        if last is None or progress[0] > last[0] or progress[1] > last[1]:
            self._known.append(known_fraction)
            self._sampled_at = progress
        if ctx.flight_time_s >= cfg.max_flight_time_s:
            return f"time budget ({cfg.max_flight_time_s:.0f} s)"
        if ctx.distance_m >= cfg.max_distance_m:
            return f"distance budget ({cfg.max_distance_m:.0f} m)"
        battery = ctx.tel.battery
        frac = battery.remaining_frac if battery is not None else None
        if frac is not None and frac < cfg.min_battery_frac:
            return f"battery budget ({frac:.0%} < {cfg.min_battery_frac:.0%})"
        if len(self._known) == self._known.maxlen:
            gain = self._known[-1] - self._known[0]
            if gain < cfg.plateau_min_gain:
                return PLATEAU
        return ""
