"""``MissionExecutive``: the tick-driven, single-threaded mission state machine.

``tick(now_s)`` (vehicle time) does, in this order:

1. perception: telemetry -> pose filter -> occupancy grid (``Perception``);
2. the failsafe monitor, in the air (``FailsafeMonitor``; failsafes whose edge would be a
   self-loop, e.g. a hold while holding, are ignored);
3. the current behaviour's ``update``; a ``FlightstackError`` becomes ``FAILED``, a passed
   deadline ``TIMED_OUT``, a requested abort ``ABORTED``;
4. the more severe of the behaviour's and the failsafe's outcome is looked up in
   ``TRANSITIONS``; on a change (or an explicit self-loop) the old behaviour's ``on_exit``
   and the new one's ``on_enter`` run. An ``on_enter`` that raises makes the next tick
   report ``FAILED`` for that state, so a refused command follows the failure edge.

This is the one place that catches ``FlightstackError`` (DESIGN.md): it is logged, kept in
``ctx.failure`` and turned into the failure edge, which ends on the ground.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping

from flightstack.core.errors import FlightstackError
from flightstack.mission.behaviors.base import Behavior
from flightstack.mission.behaviors.explore import PlanBehavior, SelectBehavior, SpinScanBehavior
from flightstack.mission.behaviors.fly import FlyBehavior, ReturnHomeBehavior
from flightstack.mission.behaviors.ground import (
    ArmBehavior,
    DoneBehavior,
    PreflightBehavior,
    TakeoffBehavior,
)
from flightstack.mission.behaviors.land import EmergencyLandBehavior, HoldBehavior, LandBehavior
from flightstack.mission.context import MissionContext
from flightstack.mission.events import Progress
from flightstack.mission.failsafes import FailsafeMonitor, Verdict
from flightstack.mission.perception import Perception
from flightstack.mission.states import (
    AIRBORNE_STATES,
    MissionState,
    Outcome,
    more_severe,
    next_state,
)
from flightstack.mission.termination import TerminationMonitor

_S = MissionState


def default_behaviors(
    monitor: FailsafeMonitor, termination: TerminationMonitor
) -> dict[MissionState, Behavior]:
    """One behaviour per state."""
    return {
        _S.PREFLIGHT: PreflightBehavior(),
        _S.ARM: ArmBehavior(),
        _S.TAKEOFF: TakeoffBehavior(),
        _S.SPIN_SCAN: SpinScanBehavior(),
        _S.SELECT: SelectBehavior(termination),
        _S.PLAN: PlanBehavior(),
        _S.FLY: FlyBehavior(),
        _S.RETURN_HOME: ReturnHomeBehavior(),
        _S.LAND: LandBehavior(),
        _S.DONE: DoneBehavior(),
        _S.HOLD: HoldBehavior(monitor),
        _S.EMERGENCY_LAND: EmergencyLandBehavior(),
    }


class MissionExecutive:
    """The mission state machine (see the module docstring).

    Args:
        ctx: The shared mission state (vehicle, map, filter, selector, observer).
        behaviors: One behaviour per state; the default set when None.
        monitor: The failsafe monitor; built from ``ctx.config`` when None.
    """

    def __init__(
        self,
        ctx: MissionContext,
        behaviors: Mapping[MissionState, Behavior] | None = None,
        monitor: FailsafeMonitor | None = None,
    ) -> None:
        self.ctx = ctx
        cfg = ctx.config
        self.monitor = monitor or FailsafeMonitor(cfg.failsafe, cfg.follower.speed_m_s)
        self.termination = TerminationMonitor(cfg.budget)
        self.behaviors = dict(behaviors or default_behaviors(self.monitor, self.termination))
        missing = set(MissionState) - set(self.behaviors)
        if missing:
            raise FlightstackError(f"no behaviour for {sorted(s.name for s in missing)}")
        self.perception = Perception()
        self._state = MissionState.PREFLIGHT
        self._entered_s: float | None = None
        self._last_tick_s: float | None = None
        self._pending: Outcome | None = None
        self._abort = ""
        self.transitions: list[tuple[float, MissionState, Outcome, MissionState, str]] = []

    @property
    def state(self) -> MissionState:
        """The current state."""
        return self._state

    @property
    def is_done(self) -> bool:
        """True once the mission is over."""
        return self._state is MissionState.DONE

    def abort(self, reason: str) -> None:
        """Request an abort (operator, Ctrl-C, a fault outside the executive)."""
        self._abort = reason or "aborted"

    def tick(self, now_s: float) -> MissionState:
        """Run one step at vehicle time ``now_s``; returns the state after it."""
        ctx = self.ctx
        dt = 0.0 if self._last_tick_s is None else max(0.0, now_s - self._last_tick_s)
        self._last_tick_s = now_s
        ctx.now_s, ctx.dt_s = now_s, dt
        if self._entered_s is None:
            self._enter(self._state, now_s)
        airborne = self._state in AIRBORNE_STATES
        try:
            self.perception.update(ctx, airborne)
        except FlightstackError as e:
            ctx.message(logging.WARNING, f"perception: {e}")
        if airborne:
            ctx.observer.on_map(now_s, ctx.grid)
        verdict = self.monitor.check(ctx) if airborne else None
        outcome = more_severe(self._run_behavior(now_s, dt), self._failsafe(verdict))
        if outcome is not None:
            self._transition(outcome, verdict, now_s)
        return self._state

    def _failsafe(self, verdict: Verdict | None) -> Outcome | None:
        if verdict is None or next_state(self._state, verdict.outcome) is self._state:
            return None
        return verdict.outcome

    def _run_behavior(self, now_s: float, dt: float) -> Outcome | None:
        ctx = self.ctx
        if self._abort:
            reason, self._abort = self._abort, ""
            if next_state(self._state, Outcome.ABORTED) is not self._state:
                ctx.failure = reason
                ctx.message(logging.WARNING, f"abort: {reason}")
                return Outcome.ABORTED
            ctx.message(logging.WARNING, f"abort ignored in {self._state.name}: {reason}")
        if self._pending is not None:
            outcome, self._pending = self._pending, None
            return outcome
        behavior = self.behaviors[self._state]
        assert self._entered_s is not None  # set by _enter before any update
        if now_s - self._entered_s > behavior.timeout_s(ctx):
            # PREFLIGHT keeps what it still waits for in ctx.failure: say it.
            detail = f": {ctx.failure}" if self._state is MissionState.PREFLIGHT else ""
            ctx.failure = f"{self._state.value} timed out{detail}"
            return Outcome.TIMED_OUT
        try:
            return behavior.update(ctx, dt)
        except FlightstackError as e:
            return self._fault(e)

    def _fault(self, e: FlightstackError) -> Outcome:
        self.ctx.failure = f"{self._state.value}: {e}"
        self.ctx.message(logging.ERROR, self.ctx.failure)
        return Outcome.FAILED

    def _transition(self, outcome: Outcome, verdict: Verdict | None, now_s: float) -> None:
        ctx = self.ctx
        old = self._state
        new = next_state(old, outcome)
        reason = ctx.failure if outcome is Outcome.FAILED else ""
        if verdict is not None and outcome is verdict.outcome:
            reason = verdict.reason
            ctx.hold_cause = verdict.cause
            ctx.failure = verdict.reason
            if outcome is Outcome.RETURN_REQUIRED and not ctx.termination_reason:
                ctx.termination_reason = verdict.cause.replace("_", " ")
        try:
            self.behaviors[old].on_exit(ctx)
        except FlightstackError as e:
            ctx.message(logging.WARNING, f"{old.value} on_exit: {e}")
        self.transitions.append((now_s, old, outcome, new, reason))
        ctx.message(logging.INFO, f"{old.name} --{outcome.name}--> {new.name} {reason}".rstrip())
        ctx.observer.on_state(now_s, old, new, outcome, reason)
        self._state = new
        self._enter(new, now_s)

    def _enter(self, state: MissionState, now_s: float) -> None:
        self._entered_s = now_s
        try:
            self.behaviors[state].on_enter(self.ctx)
        except FlightstackError as e:
            self._pending = self._fault(e)

    def progress(self) -> Progress:
        """A snapshot for a progress display."""
        ctx = self.ctx
        b = ctx.tel.battery
        return Progress(
            time_s=ctx.now_s,
            state=self._state,
            known_fraction=ctx.grid.known_fraction(),
            path_length_m=ctx.distance_m,
            battery_frac=b.remaining_frac if b is not None else None,
            battery_v=b.voltage_v if b is not None and math.isfinite(b.voltage_v) else None,
            decisions=ctx.decisions,
            selector=ctx.selector.name,
            termination_reason=ctx.termination_reason,
        )
