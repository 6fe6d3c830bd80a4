"""Behaviours on and near the ground: PREFLIGHT, ARM, TAKEOFF, DONE."""

from __future__ import annotations

import logging

from flightstack.core.errors import FlightstackError
from flightstack.mission.behaviors.base import BaseBehavior
from flightstack.mission.context import MissionContext
from flightstack.mission.states import Outcome
from flightstack.transport.vehicle import BatteryLevel, FlightPhase


def preflight_problems(ctx: MissionContext) -> list[str]:
    """What still stops the flight, in plain words (empty when ready)."""
    problems: list[str] = []
    link = ctx.tel.link
    if link is None or not link.is_up:
        problems.append("link is not up" + (f" ({link.detail})" if link and link.detail else ""))
        return problems
    readiness = ctx.vehicle.link.readiness()
    if not readiness.ready:
        problems.append("vehicle waits for " + ", ".join(readiness.waiting_for))
    if ctx.filter.is_stale(ctx.now_s):
        problems.append("no tracking (no fresh position fix)")
    battery = ctx.tel.battery
    if battery is not None and battery.level in (BatteryLevel.LOW, BatteryLevel.CRITICAL):
        problems.append(f"battery {battery.level.value} ({battery.voltage_v:.2f} V)")
    state = ctx.tel.state
    if state is not None and state.is_flying:
        problems.append("vehicle is already flying")
    return problems


class PreflightBehavior(BaseBehavior):
    """Wait until link, readiness, tracking and battery are all good."""

    def timeout_s(self, ctx: MissionContext) -> float:
        """``preflight_timeout_s``."""
        return ctx.config.preflight_timeout_s

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """SUCCEEDED once nothing blocks the flight."""
        problems = preflight_problems(ctx)
        ctx.failure = "; ".join(problems)
        return None if problems else Outcome.SUCCEEDED


class ArmBehavior(BaseBehavior):
    """Record home and arm."""

    def timeout_s(self, ctx: MissionContext) -> float:
        """``arm_timeout_s``."""
        return ctx.config.arm_timeout_s

    def on_enter(self, ctx: MissionContext) -> None:
        """Home is where the vehicle stands; then arm (raises ``CommandRejected``)."""
        ctx.home = ctx.pose
        ctx.message(logging.INFO, f"home at ({ctx.home.x:.2f}, {ctx.home.y:.2f}) m")
        ctx.vehicle.action.arm(timeout_s=ctx.config.command_timeout_s)

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """SUCCEEDED once the vehicle reports armed."""
        state = ctx.tel.state
        return Outcome.SUCCEEDED if state is None or state.armed else None


class TakeoffBehavior(BaseBehavior):
    """Climb to the cruise height with the vehicle's take-off, then take over offboard."""

    def timeout_s(self, ctx: MissionContext) -> float:
        """``takeoff_timeout_s``."""
        return ctx.config.takeoff_timeout_s

    def on_enter(self, ctx: MissionContext) -> None:
        """Command the take-off."""
        ctx.takeoff_s = ctx.now_s
        ctx.vehicle.action.takeoff(ctx.cruise_z, timeout_s=ctx.config.command_timeout_s)

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """SUCCEEDED at the cruise height, holding it under offboard control."""
        pose = ctx.pose
        if pose.z < ctx.cruise_z - ctx.config.height_tolerance_m:
            return None
        home = ctx.home if ctx.home is not None else pose
        ctx.hold_position = (home.x, home.y, ctx.cruise_z, pose.yaw)
        ctx.hover()
        return Outcome.SUCCEEDED


class DoneBehavior(BaseBehavior):
    """The end: stop streaming, disarm if on the ground; stays here."""

    def on_enter(self, ctx: MissionContext) -> None:
        """Leave the vehicle safe (errors are logged, not raised: the mission is over)."""
        try:
            ctx.stop_offboard()
            state = ctx.vehicle.telemetry.state()
            if state is not None and state.armed and state.phase is FlightPhase.ON_GROUND:
                ctx.vehicle.action.disarm(timeout_s=ctx.config.command_timeout_s)
        except FlightstackError as e:
            ctx.message(logging.WARNING, f"after the mission: {e}")
