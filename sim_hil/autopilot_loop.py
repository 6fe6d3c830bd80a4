"""The control-rate side of the emulated autopilot: inputs, the control step, the target.

``AutopilotLoop`` sits between ``AutopilotCore`` (state, snapshot, STATUSTEXT, landed
detector) and ``Autopilot`` (the command API in ``autopilot.py``). It holds the state the
command API, the flight phases (``autopilot_phases``) and the supervisors
(``autopilot_rules``) share; what the simulator and mocap feed the vehicle (external pose,
home, GCS heartbeat, crash); ``control``, the step the simulator calls at the control rate;
and how the active ``Target`` becomes the ``AttitudeCommand`` the physics kernel tracks
(within the kinematic limits of the emulated firmware's parameters).

Frames: ENU world, metres, radians, seconds.
"""

from __future__ import annotations

import math

from flightstack.core.frames import wrap_angle
from sim_hil import autopilot_phases as _phases
from sim_hil.autopilot_core import AutopilotCore
from sim_hil.autopilot_rules import SUPERVISORS as _SUPERVISORS
from sim_hil.autopilot_rules import Priority as _Priority
from sim_hil.autopilot_types import (
    SEV_CRITICAL,
    SEV_INFO,
    AutopilotConfig,
    AutopilotKind,
    LandedState,
    Mode,
    Target,
    TargetKind,
)
from sim_hil.battery import Battery
from sim_hil.dynamics import MOTORS_OFF, AttitudeCommand, CollisionEvent, RigidBodyState
from sim_hil.estimator import Estimate
from sim_hil.flight_control import Limits, MinJerkSegment
from sim_hil.vehicle_params import VehicleParams


class AutopilotLoop(AutopilotCore):
    """The control step and the state it shares with the command API (see ``Autopilot``).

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
        self._extnav_announced = False
        self._stream_last_s: float | None = None
        self._stream_target: Target | None = None
        self._velocity_last_s = 0.0
        self._priority = _Priority.NONE
        self._watchdog_ref_s = 0.0
        self._hl_landing = False
        self._takeoff_height: float | None = None
        self._failsafe_since_s: float | None = None
        self._rtl_returning = False
        self._armed_at_s = 0.0
        self._landed_at_s: float | None = None
        self._gcs_heartbeat_s: float | None = None

    @property
    def high_level_active(self) -> bool:
        """Crazyflie: the high-level commander flies the vehicle (supervisor info bit 8)."""
        return self._priority is _Priority.HIGH_LEVEL

    # ---------------------------------------------------------------- position and home
    def external_pose(
        self,
        x: float,
        y: float,
        z: float,
        yaw_rad: float | None = None,
        timestamp_s: float | None = None,
    ) -> None:
        """Mocap / extpos sample (ENU, m); ``timestamp_s`` is its vehicle-clock validity time."""
        if not all(math.isfinite(v) for v in (x, y, z)):
            return
        now = self._now_s
        t = now if timestamp_s is None or not now - 1.0 <= timestamp_s <= now else timestamp_s
        yaw = yaw_rad if yaw_rad is not None and math.isfinite(yaw_rad) else None
        if self.kind is AutopilotKind.ARDUCOPTER and not self._extnav_announced:
            # ArduCopter's EKF3 announces the source it aligned on (seen on 4.7 SITL).
            self._extnav_announced = True
            self._say(SEV_INFO, "EKF3 IMU0 is using external nav data")
        self.estimator.correct(x, y, z, t, yaw)
        self._est = self.estimator.estimate(now)
        self._version += 1

    def set_home(self, x: float, y: float, z: float) -> None:
        """Set the home position (ENU, m)."""
        if all(math.isfinite(v) for v in (x, y, z)):
            self._home = (x, y, z)
            self._version += 1

    def gcs_heartbeat(self) -> None:
        """A ground-station heartbeat arrived (enables ArduPilot's FS_GCS failsafe)."""
        self._gcs_heartbeat_s = self._now_s

    def notify_crash(self, event: CollisionEvent) -> None:
        """The physics reported a crash: the flight is over."""
        if self._crashed:
            return
        self._crashed = True
        self._armed = False
        self._target = Target(TargetKind.OFF)
        what = f"pole {event.pole_index}" if event.kind == "pole" else "the ground"
        self._say(SEV_CRITICAL, f"Crash detected: hit {what} at {event.speed_m_s:.1f} m/s")
        self._say(SEV_CRITICAL, "Crash: Disarming")

    # --------------------------------------------------------------- the control loop
    def control(
        self, state: RigidBodyState, v_odom: tuple[float, float, float], dt_s: float
    ) -> AttitudeCommand:
        """One control-rate step: estimate, supervise, and command the attitude loops.

        Args:
            state: Ground truth (attitude, rates, ground contact; the estimator's IMU side).
            v_odom: Onboard velocity estimate (drifting odometry), ENU, m/s.
            dt_s: Time since the previous call, s.

        Returns:
            The attitude command the physics holds until the next call.
        """
        self._state = state
        self.estimator.predict(self._now_s, v_odom, state.yaw)
        self._est = self.estimator.estimate(self._now_s)
        self._version += 1
        _phases.battery_checks(self, dt_s)
        touchdown = self._update_landed(state, dt_s)
        if self._motors_must_stop():
            return MOTORS_OFF
        if touchdown:
            _phases.on_touchdown(self)
        _SUPERVISORS[self.kind](self)
        _phases.auto_disarm(self)
        if self._motors_must_stop():
            return MOTORS_OFF
        _phases.update_takeoff(self)
        if self._landed is LandedState.ON_GROUND and self._hold_on_ground():
            return self._run_target_idle()
        return self._run_target(self._est, dt_s)

    def _motors_must_stop(self) -> bool:
        return self._crashed or not self._armed

    def _run_target_idle(self) -> AttitudeCommand:
        if self._target.kind is TargetKind.OFF:
            return MOTORS_OFF
        saved = self._target
        self._target = Target(TargetKind.IDLE)
        cmd = self._run_target(self._est, 0.0)
        self._target = saved
        self.controller.reset(self._est)
        return cmd

    def _hold_on_ground(self) -> bool:
        """True when the vehicle should stay at idle on the ground rather than fly."""
        t = self._target
        if t.kind in (TargetKind.OFF, TargetKind.IDLE, TargetKind.DESCEND):
            return True
        if self.kind is AutopilotKind.ARDUCOPTER:
            return True  # ArduCopter needs NAV_TAKEOFF to leave the ground in GUIDED
        wants_up = t.kind is TargetKind.TRAJECTORY or t.vz > 0.05 or t.z > self._est.z + 0.05
        if t.kind is TargetKind.VELOCITY:
            wants_up = t.vz > 0.05 or (t.hold_z is not None and t.hold_z > self._est.z + 0.05)
        return not wants_up

    # ------------------------------------------------------------------------ helpers
    def _disarm(self, text: str) -> None:
        self._armed = False
        self._target = Target(TargetKind.OFF)
        self._priority = _Priority.NONE
        self._hl_landing = False
        self._takeoff_height = None
        self._failsafe_since_s = None
        self._rtl_returning = False
        if self._landed is not LandedState.ON_GROUND and self._ground_s > 0.0:
            self._landed = LandedState.ON_GROUND
        self._say(SEV_INFO, text)

    def _stream_ok(self) -> bool:
        last = self._stream_last_s
        if self.kind is not AutopilotKind.PX4:
            return last is not None
        return last is not None and self._now_s - last <= self.params.get_float("COM_OF_LOSS_T")

    def _ground_target(self) -> Target:
        """Armed on the ground: idle motors (a Crazyflie's motors stay off until commanded)."""
        if self.kind is AutopilotKind.CRAZYFLIE:
            return Target(TargetKind.OFF)
        return Target(TargetKind.IDLE, yaw=self._est.yaw)

    def _fly_segment(self, goal: tuple[float, float, float], yaw: float, dur: float) -> None:
        e = self._est
        seg = MinJerkSegment((e.x, e.y, e.z), goal, self._target_yaw(), yaw, self._now_s, dur)
        self._target = Target(TargetKind.TRAJECTORY, *goal, yaw=yaw, segment=seg)
        if self.kind is AutopilotKind.CRAZYFLIE:
            self._priority = _Priority.HIGH_LEVEL
            self._hl_landing = False
            self._stream_target = None

    def _hl_land(self, duration_s: float) -> None:
        """Crazyflie high-level land: a smooth segment to z = 0 where the vehicle is."""
        e = self._est
        self._fly_segment((e.x, e.y, 0.0), self._target_yaw(), duration_s)
        self._hl_landing = True
        self._landed = LandedState.LANDING
        self._say(SEV_INFO, "Landing")

    def _enter_mode(self, mode: Mode) -> None:
        _phases.enter_mode(self, mode)

    def _start_descent(self, x: float, y: float) -> None:
        _phases.start_descent(self, x, y)

    def _start_rtl(self) -> None:
        _phases.start_rtl(self)

    # ------------------------------------------------------------- target -> command
    def _run_target(self, est: Estimate, dt_s: float) -> AttitudeCommand:
        """Turn the active target into an attitude command."""
        t = self._target
        if t.kind is TargetKind.OFF:
            return MOTORS_OFF
        if t.kind is TargetKind.IDLE:
            thrust = self.config.idle_thrust_fraction * self.vehicle.max_total_thrust_n
            return AttitudeCommand(0.0, 0.0, est.yaw, 0.0, thrust, True, True)
        if t.yaw_rate is not None:
            t.yaw = wrap_angle(t.yaw + t.yaw_rate * dt_s)
        ctl = self.controller
        lim = self._limits()
        if t.kind is TargetKind.POSITION:
            return ctl.position(est, (t.x, t.y, t.z), t.yaw, lim, dt_s, (t.vx, t.vy, t.vz))
        if t.kind is TargetKind.VELOCITY and t.brake and math.hypot(est.vx, est.vy) < 0.05:
            t.kind, t.x, t.y = TargetKind.POSITION, est.x, est.y
            t.z = est.z if t.hold_z is None else t.hold_z
        if t.kind is TargetKind.VELOCITY:
            vz = t.vz if t.hold_z is None else ctl.gains.pos_kp_z * (t.hold_z - est.z) + t.vz
            return ctl.velocity(est, (t.vx, t.vy, vz), t.yaw, lim, dt_s)
        if t.kind is TargetKind.TRAJECTORY and t.segment is not None:
            smp = t.segment.sample(self._now_s)
            free = Limits(
                lim.speed_xy_m_s * 2.0,
                lim.speed_up_m_s * 2.0,
                lim.speed_down_m_s * 2.0,
                100.0,
                lim.tilt_rad,
            )
            return ctl.position(
                est,
                smp.position,
                smp.yaw_rad,
                free,
                dt_s,
                smp.velocity,
                smp.acceleration,
                smp.yaw_rate_rad_s,
            )
        if t.kind is TargetKind.LEVEL:
            return ctl.level(est, t.z, t.yaw_rate or 0.0, dt_s, lim)
        return self._descend(est, t, lim, dt_s)

    def _descend(self, est: Estimate, t: Target, lim: Limits, dt_s: float) -> AttitudeCommand:
        """Landing descent: hold x, y when the position is known, else stay level."""
        ctl = self.controller
        if not est.position_valid:
            cmd = ctl.velocity(est, (est.vx, est.vy, -t.speed_m_s), t.yaw, lim, dt_s)
            return AttitudeCommand(0.0, 0.0, t.yaw, 0.0, cmd.thrust_n, False, True)
        kp = ctl.gains.pos_kp_xy
        v = (kp * (t.x - est.x), kp * (t.y - est.y), -t.speed_m_s)
        return ctl.velocity(est, v, t.yaw, lim, dt_s)

    def _limits(self) -> Limits:
        """Kinematic limits from the parameters of the emulated firmware."""
        p, k = self.params, self.kind
        tilt = self.vehicle.max_tilt_rad
        if k is AutopilotKind.ARDUCOPTER:
            return Limits(
                p.get_float("WPNAV_SPEED") / 100.0,
                p.get_float("WPNAV_SPEED_UP") / 100.0,
                p.get_float("WPNAV_SPEED_DN") / 100.0,
                p.get_float("WPNAV_ACCEL") / 100.0,
                min(tilt, math.radians(p.get_float("ANGLE_MAX") / 100.0)),
            )
        if k is AutopilotKind.PX4:
            return Limits(
                p.get_float("MPC_XY_VEL_MAX"),
                p.get_float("MPC_Z_VEL_MAX_UP"),
                p.get_float("MPC_Z_VEL_MAX_DN"),
                p.get_float("MPC_ACC_HOR"),
                min(tilt, math.radians(p.get_float("MPC_TILTMAX_AIR"))),
            )
        v_xy, v_z = p.get_float("posCtlPid.xyVelMax"), p.get_float("posCtlPid.zVelMax")
        return Limits(v_xy, v_z, v_z, 4.0, tilt)

    def _hold_here(self) -> Target:
        """Brake to a stop (shaped deceleration), then hold that position and height."""
        e = self._est
        yaw = self._target_yaw()
        return Target(TargetKind.VELOCITY, e.x, e.y, e.z, yaw, hold_z=e.z, brake=True)

    def _target_yaw(self) -> float:
        t = self._target
        if t.kind in (TargetKind.OFF, TargetKind.IDLE):
            return self._est.yaw
        return t.yaw
