"""Exploration behaviours: SPIN_SCAN, SELECT and PLAN."""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from flightstack.control import Target
from flightstack.core.errors import NoPathFound
from flightstack.core.frames import wrap_angle
from flightstack.core.types import Frontier
from flightstack.mapping import CellState
from flightstack.mission.behaviors.base import BaseBehavior
from flightstack.mission.blacklist import BlacklistReason
from flightstack.mission.context import MissionContext
from flightstack.mission.decision import (
    FlightPath,
    Survey,
    clipped_cell,
    expected_flight_s,
    plan_home,
    plan_path,
)
from flightstack.mission.events import DecisionRecord
from flightstack.mission.selection import Choice
from flightstack.mission.states import Outcome
from flightstack.mission.termination import COMPLETE, HELD_BACK, TerminationMonitor

_HOME_PATH_EVERY = 5
SPIN_LEAD_S = 0.5
"""How far ahead of the measured heading the spin's target runs, s (at the spin rate)."""
SPIN_MIN_LEAD_RAD = 0.3
"""The turn target may lead the measured heading by at least this: an autopilot whose yaw
loop is proportional (ArduPilot's GUIDED yaw target) turns at its gain times the lead, so a
lead of a slow rate's half second (0.075 rad at 0.15 rad/s) creeps at a few hundredths of a
rad/s and never finishes."""
SPIN_GIVE_UP_FRAC = 0.8
"""A spin still turning after this fraction of its timeout ends with what it has mapped (a
warning, not a landing: the readings so far are fused and the mission goes on)."""


class SpinScanBehavior(BaseBehavior):
    """Turn in place by ``spin.angle_rad`` at ``spin.turn_rate`` while mapping runs.

    The rate is ``spin.yaw_rate_rad_s`` capped by the measured reading interval
    (``ctx.reading_interval_s``) so successive readings of a beam lie at most
    ``spin.max_ray_gap_m`` apart at the mapping range.

    The heading target advances at the spin rate (the rate also as feed-forward) but never
    more than ``yaw_rate * SPIN_LEAD_S`` ahead of the *measured* turn, so readings spread
    evenly over the turn and a late tick never asks for a yaw jump (a large yaw demand can
    saturate a multirotor's motors). The
    turn is measured as the accumulated heading change; it ends within
    ``stop_threshold_rad`` of the commanded angle. Every reading taken meanwhile is fused by
    ``Perception`` with the pose at its own timestamp.
    """

    def __init__(self) -> None:
        self._last_yaw = 0.0
        self._started_s = 0.0
        self._target = 0.0
        self._turned = 0.0
        self._skip = False

    def timeout_s(self, ctx: MissionContext) -> float:
        """``spin.timeout_s``."""
        return ctx.config.spin.timeout_s

    def on_enter(self, ctx: MissionContext) -> None:
        """Hold here (or at a pinned hold); remember the heading; is the turn worth it?"""
        if not ctx.hold_pinned:
            ctx.capture_hold()
        self._last_yaw = ctx.pose.yaw
        self._started_s = ctx.now_s
        self._target = 0.0
        self._turned = 0.0
        spin = ctx.config.spin
        self._skip = spin.skip_if_known_frac < 1.0 and (
            known_around(ctx, ctx.config.sensor_range_m) >= spin.skip_if_known_frac
        )

    @property
    def turned_rad(self) -> float:
        """Heading change accumulated since the spin began, rad."""
        return self._turned

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """SUCCEEDED once the accumulated turn is within the threshold of the angle."""
        spin = ctx.config.spin
        if self._skip:
            ctx.hover()
            return Outcome.SUCCEEDED
        yaw = ctx.pose.yaw
        self._turned += wrap_angle(yaw - self._last_yaw)
        self._last_yaw = yaw
        remaining = spin.angle_rad - self._turned
        x, y, z, _ = ctx.hold_position or ctx.capture_hold()
        elapsed = ctx.now_s - self._started_s
        if elapsed > SPIN_GIVE_UP_FRAC * spin.timeout_s:
            ctx.message(
                logging.WARNING,
                f"spin incomplete after {elapsed:.0f} s "
                f"({self._turned:.2f} of {spin.angle_rad:.2f} rad): going on",
            )
            remaining = 0.0
        if remaining <= spin.stop_threshold_rad:
            ctx.capture_hold(yaw=wrap_angle(yaw + max(0.0, remaining)))
            ctx.hover()
            return Outcome.SUCCEEDED
        # The turn target advances at the spin rate, but never more than a bounded lead
        # ahead of the measured turn (nor beyond the angle).
        rate = spin.turn_rate(ctx.config.sensor_range_m, ctx.reading_interval_s)
        lead = max(rate * SPIN_LEAD_S, SPIN_MIN_LEAD_RAD)
        advanced = self._target + rate * dt_s
        self._target = min(spin.angle_rad, advanced, self._turned + lead)
        target_yaw = wrap_angle(yaw + self._target - self._turned)
        ctx.track(Target(x, y, z, target_yaw, yaw_rate=rate))
        return None


def known_around(ctx: MissionContext, radius_m: float) -> float:
    """Fraction of the map cells within ``radius_m`` of the vehicle that are known."""
    spec = ctx.spec
    pose = ctx.pose
    r = max(1, int(radius_m / spec.resolution_m))
    row, col = clipped_cell(spec, pose.x, pose.y)
    r0, r1 = max(0, row - r), min(spec.rows, row + r + 1)
    c0, c1 = max(0, col - r), min(spec.cols, col + r + 1)
    rr, cc = np.ogrid[r0:r1, c0:c1]
    disc = (rr - row) ** 2 + (cc - col) ** 2 <= r * r
    window = ctx.grid.states()[r0:r1, c0:c1]
    total = int(disc.sum())
    return float(np.count_nonzero((window != CellState.UNKNOWN) & disc)) / total if total else 1.0


class Settle:
    """Hover until the vehicle is slow and at its hold point (or ``settle_timeout_s``).

    A decision taken at speed plans from a place the vehicle is about to leave: it goes on
    for its stopping distance along the old path, then the follower cuts back towards the
    new one. Next to a pole that overshoot has eaten the whole planner clearance (a SITL
    collision at 0.9 m/s, seed 4 with Nearest). Speed alone is not enough either: a heavy
    vehicle braking from 1 m/s overshoots the point where it was told to stop by half a
    metre and is slowest at the far end, from where its position loop pulls it back. A path
    planned there starts where the vehicle will not be; flown from the hold point, the
    look-ahead's chord kept that offset and grazed a pole whose near face was still unknown
    (the generic airframe's collision, CRTP seed 1). So once the vehicle is slow, the hold
    moves to where it is (flying back would only add path), and the wait ends when it is
    slow and within ``settle_radius_m`` of the hold. A pinned hold (a back-off from an
    obstacle, ``MissionContext.pin_hold``) is not moved: the vehicle goes back there first.
    """

    def __init__(self) -> None:
        self._since_s = 0.0
        self._counted = False

    def start(self, ctx: MissionContext) -> None:
        """Start the wait now."""
        self._since_s = ctx.now_s
        self._counted = False

    def done(self, ctx: MissionContext) -> bool:
        """True once settled or waited long enough (hovering meanwhile)."""
        cfg = ctx.config
        est = ctx.estimate
        speed = math.hypot(est.twist.vx, est.twist.vy) if est is not None else 0.0
        hold = ctx.hold_position
        slow = speed < cfg.settle_speed_m_s
        off_m = math.dist(hold[:2], ctx.pose.xy) if hold is not None else 0.0
        if hold is not None and slow and off_m > cfg.settle_radius_m and not ctx.hold_pinned:
            ctx.capture_hold(yaw=hold[3])  # stay where the braking ended
            off_m = 0.0
        waited = ctx.now_s - self._since_s
        if (slow and off_m <= cfg.settle_radius_m) or waited >= cfg.settle_timeout_s:
            if not self._counted:
                self._counted = True
                ctx.settle_s_total += waited
                ctx.settle_timeouts += waited >= cfg.settle_timeout_s
            return True
        ctx.hover()
        return False


class SelectBehavior(BaseBehavior):
    """Wait for the vehicle to settle, survey the map, check the budgets, choose a goal."""

    def __init__(self, termination: TerminationMonitor) -> None:
        self.termination = termination
        self._last_note = ""
        self._settle = Settle()

    def on_enter(self, ctx: MissionContext) -> None:
        """Start the settling wait."""
        self._settle.start(ctx)

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """SUCCEEDED with ``ctx.goal`` set, or EXPLORED with ``ctx.termination_reason``."""
        if not self._settle.done(ctx):
            return None
        ctx.hover()
        if ctx.termination_reason:
            return Outcome.EXPLORED
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        s = _drop_unobservable(ctx, _survey(ctx))
        reason = self.termination.check(ctx, ctx.grid.known_fraction())
        if not reason and not s.frontiers and s.blacklisted:
            released = ctx.blacklist.release_retryable(ctx.now_s)
            if released:
                ctx.message(logging.INFO, f"retrying {released} blacklisted frontier(s)")
                s = _survey(ctx)
        if not reason and not s.frontiers:
            reason = _end_without_frontiers(ctx, s)
        if reason:
            ctx.termination_reason = reason
            ctx.exploration_distance_m = ctx.distance_m
            known = ctx.grid.known_fraction()
            ctx.message(logging.INFO, f"exploration ends: {reason} ({s.detected} frontiers "
                        f"found, {len(s.blacklisted)} held back, {known:.1%} known, at "
                        f"({s.pose.x:.2f}, {s.pose.y:.2f}) m)")  # fmt: skip
            return Outcome.EXPLORED
        choice = ctx.selector.choose(s, ctx.committed_xy)
        if choice.note and choice.note != self._last_note:
            ctx.message(logging.WARNING, choice.note)
        self._last_note = choice.note
        ctx.goal = choice.frontier
        ctx.committed_xy = choice.frontier.goal_xy
        ctx.pending = (s, choice)
        ctx.pending_wall_ms = (time.perf_counter() - wall0) * 1e3
        ctx.pending_cpu_ms = (time.thread_time() - cpu0) * 1e3
        ctx.replans = 0
        return Outcome.SUCCEEDED


def _end_without_frontiers(ctx: MissionContext, s: Survey) -> str:
    """``complete``, or ``frontiers unreachable`` when a frontier is held back for a failure.

    A frontier held back as unobservable was reached and scanned: the sensor cannot map what
    it borders, and the map is as complete as it gets. One held back because no path led
    there, or its paths stayed blocked, or its flight timed out, may border much of the map.
    """
    for f in s.blacklisted:
        entry = ctx.blacklist.blocking(f.goal_xy, ctx.now_s)
        if entry is not None and entry.reason is not BlacklistReason.UNOBSERVABLE:
            return HELD_BACK
    return COMPLETE


def _drop_unobservable(ctx: MissionContext, s: Survey) -> Survey:
    """Blacklist the frontier of the goal just reached and scanned if it is still there."""
    reached, ctx.reached_xy = ctx.reached_xy, None
    if reached is None:
        return s
    radius = ctx.config.unobservable_radius_m
    stuck = [f for f in s.frontiers if math.dist(f.goal_xy, reached) <= radius]
    if not stuck:
        return s
    for f in stuck:
        ctx.blacklist.add(f.goal_xy, BlacklistReason.UNOBSERVABLE, ctx.now_s)
    ctx.message(logging.INFO, f"frontier at {reached} stays after a scan there: blacklisted")
    kept = [f for f in s.frontiers if f not in stuck]
    return dataclasses.replace(s, frontiers=kept, blacklisted=[*s.blacklisted, *stuck])


def _survey(ctx: MissionContext) -> Survey:
    return ctx.survey()


class PlanBehavior(BaseBehavior):
    """Plan to ``ctx.goal`` (a fresh choice, or a replan after a blocked flight).

    A replan waits for the vehicle to settle first (``Settle``): it follows a proximity
    stop or a blocked path, when the vehicle is still braking.
    """

    def __init__(self) -> None:
        self._settle = Settle()

    def on_enter(self, ctx: MissionContext) -> None:
        """Start the settling wait."""
        self._settle.start(ctx)

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """SUCCEEDED with a path to fly, UNREACHABLE (blacklisted) when there is none."""
        if ctx.pending is None and not self._settle.done(ctx):
            return None
        ctx.hover()
        started = (time.perf_counter(), time.thread_time())
        pending, ctx.pending = ctx.pending, None
        goal = ctx.goal
        if goal is None:
            return Outcome.UNREACHABLE
        s = pending[0] if pending is not None else _survey(ctx)
        if pending is None:
            goal = _committed_frontier(ctx, s)
            if goal is None:
                ctx.message(logging.INFO, "goal no longer a frontier; choosing again")
                ctx.goal = ctx.committed_xy = None
                return Outcome.UNREACHABLE
            ctx.goal = goal
        try:
            path = plan_path(s, goal.goal_xy, ctx.config.planner, ctx.config.standoff_max_m)
        except NoPathFound as e:
            entry = ctx.blacklist.add(goal.goal_xy, BlacklistReason.UNREACHABLE, ctx.now_s)
            ctx.message(logging.INFO, f"goal unreachable ({e}); blacklisted x{entry.attempts}")
            if pending is not None:
                self._record(ctx, s, pending[1], None, str(e), started)
            ctx.goal = ctx.committed_xy = None
            return Outcome.UNREACHABLE
        ctx.start_path(path)
        if pending is not None:
            ctx.goal_deadline_s = ctx.now_s + _goal_budget_s(ctx, path.length_m)
            self._update_home_path(ctx, s)
            self._record(ctx, s, pending[1], path, "", started)
        return Outcome.SUCCEEDED

    def _record(
        self,
        ctx: MissionContext,
        s: Survey,
        choice: Choice,
        path: FlightPath | None,
        failure: str,
        started: tuple[float, float],
    ) -> None:
        wall_ms = ctx.pending_wall_ms + (time.perf_counter() - started[0]) * 1e3
        cpu_ms = ctx.pending_cpu_ms + (time.thread_time() - started[1]) * 1e3
        n = ctx.scans_since_decision
        map_ms = ctx.scan_ms_total / n if n else 0.0
        ctx.scan_ms_total = 0.0
        ctx.scans_since_decision = 0
        known = ctx.grid.known_fraction()
        record = DecisionRecord(
            ctx.decisions, s, choice, path, map_ms, known, failure, wall_ms, cpu_ms
        )
        ctx.decisions += 1
        ctx.observer.on_decision(record)

    def _update_home_path(self, ctx: MissionContext, s: Survey) -> None:
        if ctx.home is None or ctx.decisions % _HOME_PATH_EVERY:
            return
        try:
            ctx.home_path_m = plan_home(s, ctx.home.xy, ctx.config.planner).length_m
        except NoPathFound:
            ctx.home_path_m = math.dist(ctx.home.xy, s.pose.xy)


def _committed_frontier(ctx: MissionContext, s: Survey) -> Frontier | None:
    """The survey's frontier nearest the committed goal, if it is still close to it."""
    xy = ctx.committed_xy
    if xy is None or not s.frontiers:
        return None
    best = min(s.frontiers, key=lambda f: math.dist(f.goal_xy, xy))
    return (
        best if math.dist(best.goal_xy, xy) <= ctx.config.selection.oscillation_radius_m else None
    )


def _goal_budget_s(ctx: MissionContext, length_m: float) -> float:
    sel = ctx.config.selection
    nominal = expected_flight_s(length_m, ctx.config.follower.speed_m_s)
    return sel.goal_timeout_factor * nominal + sel.goal_timeout_slack_s
