"""Flight phases of the emulated autopilot: mode entry, landing, take-off, failsafe actions.

Functions of the ``Autopilot`` state (kept apart from the command API in ``autopilot.py``):
what entering a mode does to the control target, the landing descent and return-to-home,
what happens at touchdown (ArduCopter disarms in LAND; PX4 idles, then disarms after
``COM_DISARM_LAND``; the Crazyflie stops its motors after a high-level land), the ground
auto-disarm timers (``DISARM_DELAY``, ``COM_DISARM_PRFLT``), take-off completion, and the
battery failsafe actions (``BATT_FS_*_ACT``, ``COM_LOW_BAT_ACT``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from sim_hil.autopilot_rules import Priority
from sim_hil.autopilot_types import (
    SEV_CRITICAL,
    SEV_INFO,
    SEV_WARNING,
    AutopilotKind,
    LandedState,
    Mode,
    Target,
    TargetKind,
)
from sim_hil.battery import LEVEL_CRITICAL
from sim_hil.flight_control import MinJerkSegment

if TYPE_CHECKING:
    from sim_hil.autopilot_loop import AutopilotLoop


ARDUCOPTER_DISARM_TEXT = "Disarming motors"
"""What ArduCopter says when it disarms, whatever the reason (landed in LAND, auto disarm):
ArduCopter 4.7 SITL said exactly this after a LAND touchdown."""


def battery_checks(ap: AutopilotLoop, dt_s: float) -> None:
    """Update the battery level; announce a change and run the firmware's failsafe action."""
    old, new = ap._update_battery_level(dt_s)
    if new == old:
        return
    b = ap.battery
    text = f"Battery {new}: {b.voltage_v:.2f} V, used {b.consumed_mah:.0f} mAh"
    ap._say(SEV_CRITICAL if new == LEVEL_CRITICAL else SEV_WARNING, text)
    if not ap._armed or ap._landed is LandedState.ON_GROUND:
        return
    action = 0
    if ap.kind is AutopilotKind.ARDUCOPTER:
        key = "BATT_FS_CRT_ACT" if new == LEVEL_CRITICAL else "BATT_FS_LOW_ACT"
        action = {1: 1, 2: 2}.get(int(ap.params.get(key)), 0)
    elif ap.kind is AutopilotKind.PX4 and new == LEVEL_CRITICAL:
        action = {2: 1, 3: 2}.get(int(ap.params.get("COM_LOW_BAT_ACT")), 0)
    if action == 1 and ap._mode is not Mode.LAND:
        ap._say(SEV_CRITICAL, "Battery failsafe: landing")
        enter_mode(ap, Mode.LAND)
    elif action == 2 and ap._mode not in (Mode.RTL, Mode.LAND):
        ap._say(SEV_CRITICAL, "Battery failsafe: returning home")
        enter_mode(ap, Mode.RTL)


def on_touchdown(ap: AutopilotLoop) -> None:
    """The land detector saw a touchdown: stop, idle or disarm as the firmware does."""
    ap._landed_at_s = ap._now_s
    ap._say(SEV_INFO, "Landed")
    if ap.kind is AutopilotKind.CRAZYFLIE:
        if ap._hl_landing or ap._priority is Priority.HIGH_LEVEL:
            ap._target = Target(TargetKind.OFF)
            ap._priority = Priority.NONE
            ap._hl_landing = False
        return
    if ap._mode in (Mode.LAND, Mode.RTL):
        ap._rtl_returning = False
        if ap.kind is AutopilotKind.ARDUCOPTER:
            ap._disarm(ARDUCOPTER_DISARM_TEXT)
        else:
            ap._target = Target(TargetKind.IDLE)


def auto_disarm(ap: AutopilotLoop) -> None:
    """Disarm a vehicle left armed on the ground (ArduCopter and PX4 timers)."""
    if ap._landed is not LandedState.ON_GROUND or ap.kind is AutopilotKind.CRAZYFLIE:
        return
    now = ap._now_s
    if ap.kind is AutopilotKind.ARDUCOPTER:
        delay = ap.params.get_float("DISARM_DELAY")
        since = max(ap._armed_at_s, ap._landed_at_s or 0.0)
        if delay > 0.0 and now - since >= delay:
            ap._disarm(ARDUCOPTER_DISARM_TEXT)
        return
    if ap._landed_at_s is not None:
        delay = ap.params.get_float("COM_DISARM_LAND")
        if delay >= 0.0 and now - ap._landed_at_s >= delay:
            ap._disarm("Disarmed by landing")
    else:
        delay = ap.params.get_float("COM_DISARM_PRFLT")
        if delay > 0.0 and now - ap._armed_at_s >= delay:
            ap._disarm("Disarmed: no takeoff")


def update_takeoff(ap: AutopilotLoop) -> None:
    """Finish a take-off once the height is reached (or another target took over)."""
    h = ap._takeoff_height
    if h is None or ap._landed is not LandedState.TAKING_OFF:
        if ap._landed is LandedState.TAKING_OFF and h is None and ap._air_s > 0.1:
            ap._landed = LandedState.IN_AIR
        ap._takeoff_height = None if ap._landed is not LandedState.TAKING_OFF else h
        return
    t = ap._target
    overridden = t.kind is not TargetKind.TRAJECTORY
    done = t.segment is not None and t.segment.sample(ap._now_s).done
    if (overridden and ap._air_s > 0.1) or (done and ap._est.z >= 0.9 * h):
        ap._landed = LandedState.IN_AIR
        ap._takeoff_height = None
        ap._say(SEV_INFO, "Takeoff complete")


def enter_mode(ap: AutopilotLoop, mode: Mode) -> None:
    """Switch to ``mode`` and set the target it implies."""
    ap._mode = mode
    ap._failsafe_since_s = None
    ap._rtl_returning = False
    flying = ap._armed and ap._landed is not LandedState.ON_GROUND
    ap._say(SEV_INFO, f"Mode {mode.value}")
    if not ap._armed:
        return
    if not flying:
        if mode is Mode.LAND and ap.kind is AutopilotKind.ARDUCOPTER:
            ap._disarm(ARDUCOPTER_DISARM_TEXT)
        elif mode is Mode.OFFBOARD and ap._stream_target is not None:
            ap._target = ap._stream_target
        else:
            ap._target = ap._ground_target()
        return
    if mode is Mode.LAND:
        start_descent(ap, ap._est.x, ap._est.y)
    elif mode is Mode.RTL:
        start_rtl(ap)
    elif mode is Mode.STABILIZE:
        ap._target = Target(TargetKind.LEVEL, z=ap._est.z, yaw=ap._target_yaw())
    elif mode is Mode.OFFBOARD and ap._stream_target is not None:
        ap._target = ap._stream_target
    else:
        ap._target = ap._hold_here()


def start_descent(ap: AutopilotLoop, x: float, y: float) -> None:
    """Land at (x, y) (ENU, m) at the firmware's landing speed."""
    if ap.kind is AutopilotKind.ARDUCOPTER:
        speed = ap.params.get_float("LAND_SPEED") / 100.0
    elif ap.kind is AutopilotKind.PX4:
        speed = ap.params.get_float("MPC_LAND_SPEED")
    else:
        speed = 0.5 * ap._limits().speed_down_m_s
    ap._target = Target(TargetKind.DESCEND, x, y, 0.0, ap._target_yaw(), speed_m_s=speed)
    ap._landed = LandedState.LANDING


def start_rtl(ap: AutopilotLoop) -> None:
    """Return home at the larger of the present and the RTL altitude, then land."""
    e, home = ap._est, ap._home
    if not e.position_valid or math.hypot(e.x - home[0], e.y - home[1]) < 0.2:
        start_descent(ap, home[0], home[1])
        return
    alt = ap.params.get_float("RTL_ALT") / 100.0 if "RTL_ALT" in ap.params else 1.0
    goal = (home[0], home[1], max(e.z, home[2] + alt))
    speed = ap._limits().speed_xy_m_s
    ap._fly_segment(
        goal,
        ap._target_yaw(),
        MinJerkSegment.duration_for(math.dist(goal, (e.x, e.y, e.z)), speed),
    )
    ap._rtl_returning = True
