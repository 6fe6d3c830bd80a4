"""Per-firmware rules of the emulated autopilot: mode tables and the supervisors.

A supervisor runs at every control step of ``Autopilot.control`` (after the estimator and the
landed detector, before the target becomes an attitude command) and applies the firmware's
watchdogs and failsafes:

* Crazyflie (``supervisor.c`` / ``commander.c``): streamed setpoints older than 500 ms level
  the vehicle (roll = pitch = 0, height held) and drop their priority so the high-level
  commander may take over; older than 2 s they stop the motors.
* ArduCopter: a GUIDED velocity target older than ``GUID_TIMEOUT`` becomes a position hold
  (position targets never time out); the GCS heartbeat failsafe; position loss lands.
* PX4: OFFBOARD without a setpoint for ``COM_OF_LOSS_T`` switches to HOLD, then after
  ``COM_FAIL_ACT_T`` runs ``COM_OBL_RC_ACT`` (land by default); position loss lands.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING, Final

from sim_hil.autopilot_types import (
    SEV_CRITICAL,
    SEV_WARNING,
    AutopilotKind,
    LandedState,
    Mode,
    Target,
    TargetKind,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from sim_hil.autopilot_loop import AutopilotLoop

CF_LEVEL_S: Final[float] = 0.5  # COMMANDER_WDT_TIMEOUT_STABILIZE
CF_SHUTDOWN_S: Final[float] = 2.0  # COMMANDER_WDT_TIMEOUT_SHUTDOWN
HL_BLOCKED: Final[str] = (
    "High-level command ignored: streamed setpoints have priority (send notify_setpoint_stop)"
)

MODES: Final[dict[AutopilotKind, frozenset[Mode]]] = {
    AutopilotKind.ARDUCOPTER: frozenset(
        {Mode.STABILIZE, Mode.GUIDED, Mode.LAND, Mode.LOITER, Mode.RTL}
    ),
    AutopilotKind.PX4: frozenset(
        {Mode.STABILIZE, Mode.POSCTL, Mode.HOLD, Mode.OFFBOARD, Mode.LAND, Mode.RTL}
    ),
    AutopilotKind.CRAZYFLIE: frozenset({Mode.GUIDED}),
}
ARMABLE: Final[dict[AutopilotKind, frozenset[Mode]]] = {
    AutopilotKind.ARDUCOPTER: frozenset({Mode.STABILIZE, Mode.GUIDED, Mode.LOITER}),
    AutopilotKind.PX4: frozenset({Mode.STABILIZE, Mode.POSCTL, Mode.HOLD, Mode.OFFBOARD}),
    AutopilotKind.CRAZYFLIE: frozenset({Mode.GUIDED}),
}
NEEDS_POSITION: Final[frozenset[Mode]] = frozenset(
    {Mode.GUIDED, Mode.LOITER, Mode.RTL, Mode.POSCTL, Mode.HOLD, Mode.OFFBOARD}
)
PREFIX: Final[dict[AutopilotKind, str]] = {
    AutopilotKind.ARDUCOPTER: "PreArm: ",
    AutopilotKind.PX4: "Preflight Fail: ",
    AutopilotKind.CRAZYFLIE: "Arming refused: ",
}


class Priority(enum.Enum):
    """Crazyflie commander priority: who owns the setpoint."""

    NONE = 0
    HIGH_LEVEL = 1
    STREAM = 2


def _flying(ap: AutopilotLoop) -> bool:
    return ap._armed and ap._landed is not LandedState.ON_GROUND


def supervise_crazyflie(ap: AutopilotLoop) -> None:
    """Commander watchdog and high-level-commander completion (after the onboard app)."""
    ap.link_watchdog.step(ap)
    now = ap._now_s
    if ap._priority is Priority.HIGH_LEVEL:
        seg = ap._target.segment
        # A land whose trajectory ended a while ago without ground contact: stop anyway.
        if ap._hl_landing and seg is not None and now > seg.t0_s + seg.duration_s + 1.0:
            ap._target = Target(TargetKind.OFF)
            ap._priority = Priority.NONE
            ap._hl_landing = False
        return
    if ap._stream_target is None:
        return
    age = now - ap._watchdog_ref_s
    if age > CF_SHUTDOWN_S:
        if ap._target.kind is not TargetKind.OFF:
            ap._target = Target(TargetKind.OFF)
            ap._say(SEV_WARNING, "Watchdog: no setpoint for 2 s, motors stopped")
        ap._stream_target = None
        ap._priority = Priority.NONE
    elif age > CF_LEVEL_S:
        ap._priority = Priority.NONE
        t = ap._target
        if t.kind not in (TargetKind.LEVEL, TargetKind.OFF):
            z = t.z if t.kind is TargetKind.POSITION else (t.hold_z or ap._est.z)
            ap._target = Target(TargetKind.LEVEL, z=z, yaw=t.yaw, yaw_rate=0.0)
            ap._say(SEV_WARNING, "Watchdog: no setpoint for 500 ms, levelling out")


def supervise_arducopter(ap: AutopilotLoop) -> None:
    """GUIDED velocity timeout, GCS failsafe, position-loss failsafe, RTL progress."""
    now = ap._now_s
    _position_failsafe(ap, "EKF failsafe: position lost, landing")
    t = ap._target
    timeout = ap.params.get_float("GUID_TIMEOUT")
    stale = now - ap._velocity_last_s > timeout
    if ap._mode is Mode.GUIDED and t.kind is TargetKind.VELOCITY and stale:
        ap._target = ap._hold_here()
        ap.event_log.append((now, 7, "GUIDED velocity target timed out: holding"))
    action = int(ap.params.get("FS_GCS_ENABLE"))
    hb = ap._gcs_heartbeat_s
    lost = hb is not None and now - hb > ap.params.get_float("FS_GCS_TIMEOUT")
    if action and lost and _flying(ap) and ap._mode not in (Mode.LAND, Mode.RTL):
        ap._say(SEV_CRITICAL, "GCS Failsafe")
        ap._enter_mode(Mode.RTL if action == 1 else Mode.LAND)
    _rtl_progress(ap)


def supervise_px4(ap: AutopilotLoop) -> None:
    """Offboard-loss failsafe (HOLD, then the configured action), position loss, RTL."""
    now = ap._now_s
    _position_failsafe(ap, "Failsafe: no local position, landing")
    if ap._mode is Mode.OFFBOARD and not ap._stream_ok():
        ap._mode = Mode.HOLD
        ap._target = ap._hold_here() if _flying(ap) else ap._ground_target()
        ap._failsafe_since_s = now
        ap._say(SEV_WARNING, "Failsafe: offboard signal lost, holding")
    since = ap._failsafe_since_s
    delay = ap.params.get_float("COM_FAIL_ACT_T")
    if since is not None and ap._mode is Mode.HOLD and now - since >= delay:
        ap._failsafe_since_s = None
        action = int(ap.params.get("COM_OBL_RC_ACT"))
        if _flying(ap) and action != 4:
            ap._say(SEV_CRITICAL, "Failsafe activated: " + ("RTL" if action == 2 else "land"))
            ap._enter_mode(Mode.RTL if action == 2 else Mode.LAND)
    _rtl_progress(ap)


def _position_failsafe(ap: AutopilotLoop, text: str) -> None:
    if ap._mode in NEEDS_POSITION and _flying(ap) and not ap._est.position_valid:
        ap._say(SEV_CRITICAL, text)
        ap._enter_mode(Mode.LAND)


def _rtl_progress(ap: AutopilotLoop) -> None:
    if ap._mode is not Mode.RTL or not ap._rtl_returning:
        return
    seg = ap._target.segment
    if seg is None or seg.sample(ap._now_s).done:
        ap._rtl_returning = False
        ap._start_descent(ap._home[0], ap._home[1])


SUPERVISORS: Final[dict[AutopilotKind, Callable[[AutopilotLoop], None]]] = {
    AutopilotKind.CRAZYFLIE: supervise_crazyflie,
    AutopilotKind.ARDUCOPTER: supervise_arducopter,
    AutopilotKind.PX4: supervise_px4,
}
