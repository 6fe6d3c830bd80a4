"""Behaviours that bring the vehicle down or keep it still: LAND, EMERGENCY_LAND, HOLD."""

from __future__ import annotations

import logging

from flightstack.core.errors import FlightstackError
from flightstack.core.types import Setpoint, SetpointKind
from flightstack.mission.behaviors.base import BaseBehavior
from flightstack.mission.context import MissionContext
from flightstack.mission.failsafes import FailsafeMonitor
from flightstack.mission.states import Outcome
from flightstack.transport.vehicle import FlightPhase

_RETRY_LAND_S = 2.0
_GROUND_Z_M = 0.08


def on_ground(ctx: MissionContext) -> bool:
    """True when the vehicle reports it is on the ground (or disarmed)."""
    state = ctx.tel.state
    if state is not None:
        return state.phase is FlightPhase.ON_GROUND or not state.armed
    pose = ctx.tel.vehicle_pose
    return pose is not None and pose.z < _GROUND_Z_M


class LandBehavior(BaseBehavior):
    """Land where the vehicle is, with the vehicle's own landing."""

    def timeout_s(self, ctx: MissionContext) -> float:
        """``failsafe.land_timeout_s``."""
        return ctx.config.failsafe.land_timeout_s

    def on_enter(self, ctx: MissionContext) -> None:
        """Command the landing (raises when the vehicle refuses or cannot be reached)."""
        if on_ground(ctx):
            ctx.message(logging.INFO, "already on the ground")
            return
        ctx.message(logging.INFO, "landing")
        ctx.vehicle.action.land(timeout_s=ctx.config.command_timeout_s)

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """SUCCEEDED on the ground."""
        return Outcome.SUCCEEDED if on_ground(ctx) else None


class EmergencyLandBehavior(BaseBehavior):
    """Last resort: land by any means, disarm near the ground, give up only on a lost link.

    It re-commands the landing every couple of seconds; when the vehicle refuses it, it
    descends with velocity setpoints; below ``disarm_height_m`` it force-disarms. When the
    vehicle cannot be reached at all, ``emergency_timeout_s`` ends it: by then the vehicle's
    own setpoint watchdog, no longer fed, has brought it down.
    """

    def __init__(self) -> None:
        self._next_land_s = 0.0
        self._descend = False

    def timeout_s(self, ctx: MissionContext) -> float:
        """``failsafe.emergency_timeout_s``."""
        return ctx.config.failsafe.emergency_timeout_s

    def on_enter(self, ctx: MissionContext) -> None:
        """Start trying."""
        ctx.message(logging.ERROR, "EMERGENCY LANDING")
        self._next_land_s = ctx.now_s
        self._descend = False

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """SUCCEEDED on the ground; keeps trying otherwise."""
        if on_ground(ctx):
            return Outcome.SUCCEEDED
        try:
            self._act(ctx)
        except FlightstackError as e:
            ctx.message(logging.WARNING, f"emergency landing: {e}")
        return None

    def _act(self, ctx: MissionContext) -> None:
        fs = ctx.config.failsafe
        pose = ctx.tel.vehicle_pose
        if pose is not None and pose.z < fs.disarm_height_m:
            ctx.vehicle.action.disarm(timeout_s=ctx.config.command_timeout_s, force=True)
            return
        if self._descend and pose is not None:
            target_z = max(0.0, pose.z - fs.emergency_descent_m_s)
            sp = Setpoint(
                pose.x,
                pose.y,
                target_z,
                pose.yaw,
                vz=-fs.emergency_descent_m_s,
                kind=SetpointKind.VELOCITY,
                timestamp_s=ctx.now_s,
            )
            ctx.send(sp)
            return
        if ctx.now_s >= self._next_land_s:
            self._next_land_s = ctx.now_s + _RETRY_LAND_S
            try:
                ctx.vehicle.action.land(timeout_s=ctx.config.command_timeout_s)
            except FlightstackError as e:
                self._descend = True
                raise FlightstackError(f"land refused ({e}); descending with setpoints") from e


class HoldBehavior(BaseBehavior):
    """Stop and hold with the vehicle's own controller until the cause clears, or time runs out."""

    def __init__(self, monitor: FailsafeMonitor) -> None:
        self._monitor = monitor
        self._clear_since: float | None = None

    def timeout_s(self, ctx: MissionContext) -> float:
        """``failsafe.hold_timeout_s``."""
        return ctx.config.failsafe.hold_timeout_s

    def on_enter(self, ctx: MissionContext) -> None:
        """Ask the vehicle to hold (a lost link makes that fail: it is logged, not raised)."""
        self._clear_since = None
        ctx.message(logging.WARNING, f"HOLD: {ctx.hold_cause}")
        try:
            ctx.stop_offboard()
            ctx.vehicle.action.hold(timeout_s=ctx.config.command_timeout_s)
        except FlightstackError as e:
            ctx.message(logging.WARNING, f"hold command failed: {e}")

    def update(self, ctx: MissionContext, dt_s: float) -> Outcome | None:
        """RESUMED once the cause has been clear for ``resume_after_s``."""
        if not self._monitor.cause_cleared(ctx, ctx.hold_cause):
            self._clear_since = None
            return None
        if self._clear_since is None:
            self._clear_since = ctx.now_s
        if ctx.now_s - self._clear_since >= ctx.config.failsafe.resume_after_s:
            ctx.message(logging.INFO, f"resuming after {ctx.hold_cause} came back")
            ctx.hold_position = None
            return Outcome.RESUMED
        return None
