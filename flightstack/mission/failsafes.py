"""Failsafes, checked on every tick in the air, in an explicit priority order.

=====  =====================================  ==================  ==========================
Prio   Condition                              Outcome             Cause
=====  =====================================  ==================  ==========================
0      vehicle disarmed in the air (crash)    LAND_NOW            ``disarmed``
1      battery critical                       LAND_NOW            ``battery_critical``
2      far outside the geofence               LAND_NOW            ``geofence``
3      link lost                              HOLD_REQUIRED       ``link``
4      tracking stale (no accepted fix)       HOLD_REQUIRED       ``tracking``
5      outside the geofence                   RETURN_REQUIRED     ``geofence``
6      battery at the reserve the way home    RETURN_REQUIRED     ``battery_reserve``
       needs, or the vehicle's "low" flag
=====  =====================================  ==================  ==========================

The first condition that holds wins, and the executive lets a failsafe outcome override the
behaviour's only when it is more severe (``states.SEVERITY``); the transition table never
lets ``HOLD_REQUIRED`` or ``RETURN_REQUIRED`` pull the vehicle out of a landing. So a
geofence hold never overrides a critical-battery landing. Proximity ("a range below the
safety distance stops and replans") is not a failsafe: the flying behaviours handle it.

Battery reserve: once the vehicle has flown long enough to measure its consumption (state
of charge per second), the reserve is the charge needed to fly home along the last planned
way home (``MissionContext.home_path_m``, never less than the straight line) and land,
times ``battery_margin``, plus ``battery_reserve_frac``. The vehicle's own "low" flag (its
loaded voltage below the threshold its operator set, filtered by the firmware) returns too,
whatever the state of charge says: a state of charge is counted from the current drawn and
assumes the pack's rated capacity, so an aged or sagging pack reads "plenty" while its
voltage says otherwise (the fault matrix's ``battery_reserve`` row: a voltage sag mid-flight
with the counted charge still above 80 % went on exploring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.mission.config import FailsafeConfig
from flightstack.mission.context import MissionContext
from flightstack.mission.states import Outcome
from flightstack.transport.vehicle import BatteryLevel

_MIN_RATE_WINDOW_S = 20.0
GEOFENCE_FIX_AGE_S = 0.25
"""The soft geofence (return) acts on an estimate at most this far past its last fix, s."""
_LAND_SPEED_M_S = 0.3
_LAND_OVERHEAD_S = 5.0


@dataclass(frozen=True, slots=True)
class Verdict:
    """A failsafe that fired.

    Attributes:
        outcome: What the executive should do.
        cause: Short machine name (``battery_critical``, ``geofence``, ``link``, ...).
        reason: Plain-words explanation.
    """

    outcome: Outcome
    cause: str
    reason: str


class BatteryTracker:
    """Estimates the consumption rate (state of charge per second) while in the air."""

    def __init__(self) -> None:
        self._first: tuple[float, float] | None = None
        self._last: tuple[float, float] | None = None

    def record(self, t_s: float, frac: float | None) -> None:
        """Record one state-of-charge sample (None is ignored)."""
        if frac is None or not math.isfinite(frac):
            return
        if self._first is None:
            self._first = (t_s, frac)
        self._last = (t_s, frac)

    def rate_per_s(self) -> float | None:
        """Charge used per second (>= 0), or None before enough flight time."""
        if self._first is None or self._last is None:
            return None
        dt = self._last[0] - self._first[0]
        if dt < _MIN_RATE_WINDOW_S:
            return None
        return max(0.0, (self._first[1] - self._last[1]) / dt)


class FailsafeMonitor:
    """Evaluates the table of the module docstring.

    Args:
        config: Thresholds.
        speed_m_s: Cruise speed used to time the way home, m/s.
    """

    def __init__(self, config: FailsafeConfig, speed_m_s: float) -> None:
        self.config = config
        self._speed = speed_m_s
        self.battery = BatteryTracker()

    def check(self, ctx: MissionContext) -> Verdict | None:
        """The highest-priority failsafe that holds now, or None."""
        battery = ctx.tel.battery
        if battery is not None:
            self.battery.record(ctx.now_s, battery.remaining_frac)
        for check in (
            self._disarmed,
            self._battery_critical,
            self._geofence_land,
            self._link,
            self._tracking,
            self._geofence_return,
            self._battery_reserve,
        ):
            verdict = check(ctx)
            if verdict is not None:
                return verdict
        return None

    def cause_cleared(self, ctx: MissionContext, cause: str) -> bool:
        """True when the cause of a hold no longer holds."""
        if cause == "link":
            return self._link(ctx) is None
        if cause == "tracking":
            return self._tracking(ctx) is None
        return self.check(ctx) is None

    def _disarmed(self, ctx: MissionContext) -> Verdict | None:
        state = ctx.tel.state
        if state is not None and not state.armed:
            return Verdict(Outcome.LAND_NOW, "disarmed", "vehicle disarmed in the air (crash?)")
        return None

    def _battery_critical(self, ctx: MissionContext) -> Verdict | None:
        b = ctx.tel.battery
        if b is not None and b.level is BatteryLevel.CRITICAL:
            return Verdict(
                Outcome.LAND_NOW, "battery_critical", f"battery critical ({b.voltage_v:.2f} V)"
            )
        return None

    def _breach(self, ctx: MissionContext) -> float:
        if ctx.estimate is None:
            return 0.0
        p = ctx.estimate.pose
        return ctx.geofence.breach_m(p.x, p.y, p.z)

    def _geofence_land(self, ctx: MissionContext) -> Verdict | None:
        breach = self._breach(ctx)
        if breach > self.config.geofence_land_m:
            return Verdict(Outcome.LAND_NOW, "geofence", f"{breach:.2f} m outside the geofence")
        return None

    def _geofence_return(self, ctx: MissionContext) -> Verdict | None:
        # Judged on a pose the fixes still support: between a fix's loss and the tracking
        # check's staleness (1.5 s at a 10x SITL) the estimate is dead reckoning, and at
        # 0.6 m/s it coasted 0.3 m past an arena's fence while the vehicle, its link down,
        # braked to a hover (issue 21, Crazyflie 5 s link loss). That is tracking's to judge.
        last = ctx.filter.last_fix_s
        if last is None or ctx.now_s - last > GEOFENCE_FIX_AGE_S:
            return None
        breach = self._breach(ctx)
        if breach > self.config.geofence_breach_m:
            return Verdict(
                Outcome.RETURN_REQUIRED, "geofence", f"{breach:.2f} m outside the geofence"
            )
        return None

    def _link(self, ctx: MissionContext) -> Verdict | None:
        link = ctx.tel.link
        if link is not None and not link.is_up:
            detail = f": {link.detail}" if link.detail else ""
            return Verdict(Outcome.HOLD_REQUIRED, "link", f"link {link.state.value}{detail}")
        return None

    def _tracking(self, ctx: MissionContext) -> Verdict | None:
        if ctx.filter.is_stale(ctx.now_s):
            last = ctx.filter.last_fix_s
            age = "never" if last is None else f"{ctx.now_s - last:.2f} s ago"
            return Verdict(Outcome.HOLD_REQUIRED, "tracking", f"tracking lost (last fix {age})")
        return None

    def _battery_reserve(self, ctx: MissionContext) -> Verdict | None:
        b = ctx.tel.battery
        if b is None:
            return None
        if b.level is BatteryLevel.LOW:
            # The voltage under load, as the vehicle judges it, outranks a counted charge.
            return Verdict(Outcome.RETURN_REQUIRED, "battery_reserve", "battery low")
        if b.remaining_frac is None or self.battery.rate_per_s() is None:
            return None
        needed = self.reserve_needed(ctx)
        if needed is not None and b.remaining_frac <= needed:
            return Verdict(
                Outcome.RETURN_REQUIRED,
                "battery_reserve",
                f"battery {b.remaining_frac:.0%} is the reserve the way home needs ({needed:.0%})",
            )
        return None

    def reserve_needed(self, ctx: MissionContext) -> float | None:
        """State of charge needed to fly home and land, with margin and floor (None: unknown)."""
        rate = self.battery.rate_per_s()
        if rate is None:
            return None
        home = ctx.home
        straight = 0.0
        if home is not None and ctx.estimate is not None:
            straight = math.dist(home.xy, ctx.estimate.pose.xy)
        distance = max(ctx.home_path_m, straight)
        seconds = distance / self._speed + ctx.cruise_z / _LAND_SPEED_M_S + _LAND_OVERHEAD_S
        return self.config.battery_reserve_frac + rate * seconds * self.config.battery_margin
