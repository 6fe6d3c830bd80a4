"""The emulated onboard autopilot: arming, modes, take-off/landing, setpoints and watchdogs.

This is the one object the protocol servers talk to (``/work/sim_interface.md``): they call
its command methods from the simulator's single loop thread and read ``snapshot()``. The
simulator drives it with ``tick(now_s)`` every loop and ``control(state, v_odom, dt_s)`` at
the control rate; ``control`` returns the ``AttitudeCommand`` the physics kernel tracks.

Behaviour per ``AutopilotKind`` (mimicking the real firmware, see ``shared/protocol_notes.md``):

* ``ARDUCOPTER``: boots in STABILIZE (configurable), as the real firmware does. Arming runs
  the pre-arm checks and refuses with ``"PreArm: <reason>"``; take-off (NAV_TAKEOFF) needs
  GUIDED and armed; a position target is held forever, a velocity target times out after
  ``GUID_TIMEOUT`` (3 s) and the vehicle holds; LAND descends at ``LAND_SPEED`` and disarms
  on touchdown ("Disarming motors"); auto-disarm after ``DISARM_DELAY`` on the ground;
  battery and position-loss failsafes land; optional GCS heartbeat failsafe
  (``FS_GCS_ENABLE``) once ``gcs_heartbeat`` has been called.
* ``PX4``: boots in POSCTL. OFFBOARD needs a live setpoint stream to enter (and to arm in);
  when the stream stops for ``COM_OF_LOSS_T`` (0.5 s) the vehicle switches to HOLD and, after
  ``COM_FAIL_ACT_T`` (5 s), to LAND; disarms ``COM_DISARM_LAND`` after landing.
* ``CRAZYFLIE``: no modes. Streamed setpoints (commander) take priority over the high-level
  commander; the supervisor watchdog levels out after 500 ms without setpoints and cuts the
  motors after 2 s; ``notify_setpoint_stop`` hands control back to the high-level commander;
  the brushed CF 2.1 auto-arms on the first flight command when the checks pass.

Frames: ENU world, metres, radians, seconds. This module holds the command API; the control
step, the inputs (external pose, crash) and the target tracking live in ``autopilot_loop.py``;
the state, snapshot and STATUSTEXT ring in ``autopilot_core.py``; the types in
``autopilot_types.py``; the flight phases and per-firmware rules in ``autopilot_phases.py``
and ``autopilot_rules.py``.
"""

from __future__ import annotations

import math

from sim_hil.autopilot_loop import AutopilotLoop
from sim_hil.autopilot_rules import ARMABLE as _ARMABLE
from sim_hil.autopilot_rules import CF_SHUTDOWN_S as _CF_SHUTDOWN_S
from sim_hil.autopilot_rules import HL_BLOCKED as _HL_BLOCKED
from sim_hil.autopilot_rules import MODES as _MODES
from sim_hil.autopilot_rules import NEEDS_POSITION as _NEEDS_POSITION
from sim_hil.autopilot_rules import PREFIX as _PREFIX
from sim_hil.autopilot_rules import Priority as _Priority
from sim_hil.autopilot_types import (
    SEV_ERROR,
    SEV_INFO,
    AutopilotConfig,
    AutopilotKind,
    LandedState,
    Mode,
    Target,
    TargetKind,
    VehicleSnapshot,
)
from sim_hil.battery import Battery
from sim_hil.flight_control import MinJerkSegment
from sim_hil.params import CommandResult, ParamStore
from sim_hil.vehicle_params import VehicleParams

__all__ = [
    "Autopilot",
    "AutopilotConfig",
    "AutopilotKind",
    "CommandResult",
    "LandedState",
    "Mode",
    "ParamStore",
    "VehicleSnapshot",
]


class Autopilot(AutopilotLoop):
    """The emulated flight controller (see the module docstring for behaviour per kind).

    Args:
        kind: Which firmware to emulate.
        vehicle: Airframe parameters (default: Crazyflie for ``CRAZYFLIE``, generic otherwise).
        battery: The battery the simulator discharges (default: a fresh pack of the vehicle).
        config: Autopilot options (rates, boot mode, decks).
        home_enu: Home position, ENU, m.
    """

    def __init__(
        self,
        kind: AutopilotKind = AutopilotKind.ARDUCOPTER,
        vehicle: VehicleParams | None = None,
        battery: Battery | None = None,
        config: AutopilotConfig | None = None,
        home_enu: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        super().__init__(kind, vehicle, battery, config, home_enu)
        self._refusal_said_s = -1.0e9
        self._refusal_said = ""
        if kind is AutopilotKind.CRAZYFLIE:
            self.params.on_change("kalman.resetEstimation", self._on_reset_estimation)
            self.params.on_change("stabilizer.stop", self._on_emergency_stop_param)

    # ----------------------------------------------------------------- arming and modes
    def arm(self) -> CommandResult:
        """Arm after the pre-arm checks (refusal reasons as the firmware words them)."""
        if self._armed:
            return CommandResult.ok()
        if self._mode not in _ARMABLE[self.kind]:
            return self._refuse(f"Arm: mode {self._mode.value} not armable")
        fails = self.prearm_failures()
        if self.kind is AutopilotKind.PX4 and self._mode is Mode.OFFBOARD and not self._stream_ok():
            fails = (*fails, "no offboard signal")
        if fails:
            return self._refuse(_PREFIX[self.kind] + fails[0])
        self._armed = True
        self._armed_at_s = self._now_s
        self._landed_at_s = None
        self._landed = LandedState.ON_GROUND
        self.controller.reset(self._est)
        self._target = self._ground_target()
        self._say(SEV_INFO, "Arming motors")
        return CommandResult.ok()

    def disarm(self, force: bool = False) -> CommandResult:
        """Disarm; MAVLink vehicles in the air only with ``force`` (the vehicle then falls).

        The Crazyflie's supervisor disarms whenever asked, flying or not.
        """
        if not self._armed:
            return CommandResult.ok()
        flying = self._landed is not LandedState.ON_GROUND
        if not force and flying and self.kind is not AutopilotKind.CRAZYFLIE:
            return self._refuse("Disarm refused: vehicle is flying (use force)")
        self._disarm("Disarming motors" + (" (forced)" if force else ""))
        return CommandResult.ok()

    def set_mode(self, mode: Mode) -> CommandResult:
        """Switch flight mode (refused when the firmware has no such mode or lacks position)."""
        if mode not in _MODES[self.kind]:
            return self._refuse(f"Mode {mode.value} not available on {self.kind.value}")
        if mode is self._mode:
            return CommandResult.ok()
        if mode in _NEEDS_POSITION and not self.estimator.position_valid(self._now_s):
            return self._refuse(f"Mode change to {mode.value} failed: requires position")
        if mode is Mode.OFFBOARD and not self._stream_ok():
            return self._refuse("Switching to OFFBOARD rejected: no offboard signal")
        self._enter_mode(mode)
        return CommandResult.ok()

    # ------------------------------------------------------------ take-off, land, go-to
    def takeoff(
        self, height_m: float, duration_s: float | None = None, yaw_rad: float | None = None
    ) -> CommandResult:
        """Climb to ``height_m`` above the ground (NAV_TAKEOFF / high-level takeoff)."""
        if not (math.isfinite(height_m) and 0.05 <= height_m <= 100.0):
            return self._refuse(f"Takeoff refused: bad height {height_m}")
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0.0):
            return self._refuse(f"Takeoff refused: bad duration {duration_s}")
        check = self._takeoff_allowed()
        if not check.accepted:
            return check
        e = self._est
        yaw = e.yaw if yaw_rad is None else yaw_rad
        speed = self._limits().speed_up_m_s
        if self.kind is AutopilotKind.PX4:
            speed = self.params.get_float("MPC_TKO_SPEED")
            self._mode = Mode.HOLD
        dur = duration_s or MinJerkSegment.duration_for(abs(height_m - e.z), speed, 1.0)
        self._fly_segment((e.x, e.y, height_m), yaw, dur)
        self._takeoff_height = height_m
        self._landed = LandedState.TAKING_OFF
        self._ground_s = 0.0
        self._say(SEV_INFO, f"Takeoff to {height_m:.2f} m")
        return CommandResult.ok()

    def land(self, duration_s: float | None = None) -> CommandResult:
        """Land where the vehicle is (LAND mode; high-level land to z = 0 on the Crazyflie)."""
        if self.kind is not AutopilotKind.CRAZYFLIE:
            return self.set_mode(Mode.LAND) if self._mode is not Mode.LAND else CommandResult.ok()
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0.0):
            return self._refuse(f"Land refused: bad duration {duration_s}")
        if self._priority is _Priority.STREAM:
            return self._refuse(_HL_BLOCKED)
        if not self._armed:
            return CommandResult.ok()
        e = self._est
        speed = 0.5 * self._limits().speed_down_m_s
        self._hl_land(duration_s or MinJerkSegment.duration_for(e.z, speed, 1.0))
        return CommandResult.ok()

    def go_to(
        self,
        x: float,
        y: float,
        z: float,
        yaw_rad: float | None,
        duration_s: float | None,
        relative: bool = False,
    ) -> CommandResult:
        """Fly a smooth straight segment to (x, y, z) (ENU; relative to the present position)."""
        if not all(math.isfinite(v) for v in (x, y, z)):
            return self._refuse("go_to refused: non-finite target")
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0.0):
            return self._refuse(f"go_to refused: bad duration {duration_s}")
        if self.kind is AutopilotKind.CRAZYFLIE and self._priority is _Priority.STREAM:
            return self._refuse(_HL_BLOCKED)
        if not self._armed or self._landed is LandedState.ON_GROUND:
            return self._refuse("go_to refused: not flying")
        if self.kind is AutopilotKind.ARDUCOPTER and self._mode is not Mode.GUIDED:
            return self._refuse("go_to refused: mode is not GUIDED")
        e = self._est
        goal = (e.x + x, e.y + y, e.z + z) if relative else (x, y, z)
        yaw = self._target_yaw() if yaw_rad is None else yaw_rad + (e.yaw if relative else 0.0)
        dist = math.dist(goal, (e.x, e.y, e.z))
        dur = duration_s or MinJerkSegment.duration_for(dist, self._limits().speed_xy_m_s)
        if self.kind is AutopilotKind.PX4:
            self._mode = Mode.HOLD
        self._fly_segment(goal, yaw, dur)
        self._takeoff_height = None  # a take-off in progress ends once airborne
        return CommandResult.ok()

    def hl_stop(self) -> CommandResult:
        """High-level stop: the Crazyflie stops its motors; MAVLink vehicles brake and hold."""
        if self.kind is AutopilotKind.CRAZYFLIE:
            if self._priority is not _Priority.STREAM:
                self._target = Target(TargetKind.OFF)
                self._priority = _Priority.NONE
                self._hl_landing = False
            return CommandResult.ok()
        if self._armed and self._landed is not LandedState.ON_GROUND:
            self._target = self._hold_here()
        return CommandResult.ok()

    # ------------------------------------------------------------------ streamed setpoints
    def set_position_target(
        self,
        x: float,
        y: float,
        z: float,
        yaw_rad: float | None = None,
        vx: float = 0.0,
        vy: float = 0.0,
        vz: float = 0.0,
        yaw_rate_rad_s: float | None = None,
    ) -> None:
        """Streamed position setpoint (ENU, m; velocity feed-forward, m/s; yaw or yaw rate)."""
        if not all(math.isfinite(v) for v in (x, y, z, vx, vy, vz)):
            return
        yaw = self._target_yaw() if yaw_rad is None or not math.isfinite(yaw_rad) else yaw_rad
        rate = yaw_rate_rad_s if yaw_rad is None else None
        self._on_stream(Target(TargetKind.POSITION, x, y, z, yaw, vx, vy, vz, rate))

    def set_velocity_target(
        self,
        vx: float,
        vy: float,
        vz: float,
        yaw_rate_rad_s: float = 0.0,
        hold_z_m: float | None = None,
    ) -> None:
        """Streamed velocity setpoint (ENU world, m/s), holding ``hold_z_m`` when given."""
        if not all(math.isfinite(v) for v in (vx, vy, vz, yaw_rate_rad_s)):
            return
        if hold_z_m is not None and not math.isfinite(hold_z_m):
            return
        e = self._est
        t = Target(
            TargetKind.VELOCITY,
            e.x,
            e.y,
            e.z,
            self._target_yaw(),
            vx,
            vy,
            vz,
            yaw_rate_rad_s,
            hold_z_m,
        )
        self._velocity_last_s = self._now_s
        self._on_stream(t)

    def stop_motors(self) -> None:
        """Stop setpoint / emergency stop: the motors stop now."""
        if self.kind is AutopilotKind.CRAZYFLIE:
            off = Target(TargetKind.OFF)
            self._priority = _Priority.STREAM
            self._watchdog_ref_s = self._now_s
            self._stream_target = off
            self._target = off
            self._hl_landing = False
        elif self._armed:
            self._disarm("Emergency stop: motors stopped")

    def notify_setpoint_stop(self, remain_valid_ms: int) -> None:
        """Crazyflie: streamed setpoints end; the last stays valid ``remain_valid_ms``."""
        if self.kind is not AutopilotKind.CRAZYFLIE or self._priority is not _Priority.STREAM:
            return
        self._priority = _Priority.NONE
        self._watchdog_ref_s = self._now_s - (_CF_SHUTDOWN_S - max(remain_valid_ms, 0) / 1000.0)

    # ------------------------------------------------------------------------ helpers
    def _refuse(self, reason: str) -> CommandResult:
        # Say each distinct refusal at most every 2 s: clients retry at stream rates. (The
        # MAVLink endpoint that sent a refused command adds the reason to its ACK's texts.)
        if self._now_s - self._refusal_said_s >= 2.0 or reason != self._refusal_said:
            self._refusal_said_s = self._now_s
            self._refusal_said = reason
            self._say(SEV_ERROR, reason)
        return CommandResult.refused(reason)

    def _takeoff_allowed(self) -> CommandResult:
        if self.kind is AutopilotKind.CRAZYFLIE:
            if self._priority is _Priority.STREAM:
                return self._refuse(_HL_BLOCKED)
            return self._auto_arm()
        if not self._armed:
            return self._refuse("Takeoff refused: vehicle not armed")
        if self._landed is not LandedState.ON_GROUND:
            return self._refuse("Takeoff refused: already flying")
        if self.kind is AutopilotKind.ARDUCOPTER and self._mode is not Mode.GUIDED:
            return self._refuse(f"Takeoff refused: mode {self._mode.value}, needs GUIDED")
        if not self.estimator.position_valid(self._now_s):
            return self._refuse("Takeoff refused: requires position")
        return CommandResult.ok()

    def _auto_arm(self) -> CommandResult:
        """The brushed Crazyflie 2.1 arms itself on the first flight command."""
        return self.arm() if not self._armed else CommandResult.ok()

    def _on_stream(self, target: Target) -> None:
        now = self._now_s
        self._stream_last_s = now
        self._stream_target = target
        if self.kind is AutopilotKind.CRAZYFLIE:
            if not self._auto_arm().accepted:
                return
            self._priority = _Priority.STREAM
            self._watchdog_ref_s = now
            self._hl_landing = False
            self._takeoff_height = None
            self._target = target
        elif self.kind is AutopilotKind.ARDUCOPTER:
            if self._mode is Mode.GUIDED and self._armed:
                self._target = target
        elif self._mode is Mode.OFFBOARD and self._armed:
            self._target = target

    def _on_reset_estimation(self, _name: str, value: float | int) -> None:
        if value:
            e = self._est
            self.estimator.reset(e.x, e.y, e.z)

    def _on_emergency_stop_param(self, _name: str, value: float | int) -> None:
        if value:
            self.stop_motors()
