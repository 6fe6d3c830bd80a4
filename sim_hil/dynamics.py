"""6-DoF rigid-body quadrotor with its low-level flight controller, compiled with numba.

Model (ENU world frame, FLU body frame, quaternion scalar-last body -> world):

* four motors in X configuration at ``arm_length_m`` from the centre, each a first-order lag
  (``motor_time_constant_s``) towards its commanded thrust, clamped to [0, f_max * scale]
  where ``scale`` is the battery's thrust factor; yaw torque ``k_yaw * thrust`` per motor;
* Newton-Euler rigid body: gravity, thrust along body +z, linear drag on the air-relative
  velocity in body axes (``drag_*``; wind enters here), rotational drag, gyroscopic term;
* semi-implicit Euler integration at ``physics_rate_hz`` (1 kHz by default);
* flat ground at z = 0 (the vehicle origin rests on it) with friction, and vertical
  cylinders (poles) of the world; touching a pole, or hitting the ground faster than
  ``crash_speed_m_s`` (or tilted past 60 degrees), is a crash: motors stop for good.

The attitude and rate loops and the mixer of the emulated firmware run inside the same
kernel at every physics step (as real firmware runs them at the IMU rate): they track an
``AttitudeCommand`` (roll, pitch, yaw or yaw rate, collective thrust) that the autopilot's
outer position/velocity loop updates at its own, slower rate. Doing this in one compiled call
per outer step keeps Python out of the 1 kHz loop (see ``python -m sim_hil.bench``).

The parameter sets (``VehicleParams.crazyflie()``, ``VehicleParams.generic_quad()``) live in
``sim_hil.vehicle_params`` and are re-exported here, as are ``GRAVITY_M_S2`` and the kernel's
event codes. This module holds the command and state records and ``Multirotor``, the Python
side of the kernel (it packs the parameters and unpacks the state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError
from flightstack.core.frames import euler_from_quat, quat_from_euler
from flightstack.core.types import FloatArray, Pose
from sim_hil._kernel import (
    CMD_SIZE,
    EVENT_GROUND,
    EVENT_NONE,
    EVENT_POLE,
    OUT_SIZE,
    PARAM_SIZE,
    STATE_SIZE,
    advance_kernel,
)
from sim_hil.vehicle_params import GRAVITY_M_S2, VehicleParams


@dataclass(frozen=True, slots=True)
class AttitudeCommand:
    """What the outer loop asks of the attitude/rate loops.

    Attributes:
        roll_rad: Desired roll, rad (Z-Y-X Euler, FLU).
        pitch_rad: Desired pitch, rad (positive nose down, accelerates forward).
        yaw_rad: Desired yaw, rad (ignored when ``yaw_rate_only``).
        yaw_rate_rad_s: Yaw-rate feed-forward (or the yaw-rate setpoint), rad/s.
        thrust_n: Collective thrust, N.
        yaw_rate_only: True to track ``yaw_rate_rad_s`` alone (no yaw angle hold).
        motors_on: False stops the motors (disarmed, emergency stop).
    """

    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    thrust_n: float = 0.0
    yaw_rate_only: bool = False
    motors_on: bool = False


MOTORS_OFF: Final[AttitudeCommand] = AttitudeCommand()


@dataclass(frozen=True, slots=True)
class RigidBodyState:
    """Ground-truth state of the vehicle (ENU world, FLU body).

    Attributes:
        time_s: Simulated time, s.
        x: East, m.
        y: North, m.
        z: Up, m.
        vx: East velocity, m/s.
        vy: North velocity, m/s.
        vz: Up velocity, m/s.
        roll: Roll, rad.
        pitch: Pitch, rad.
        yaw: Yaw, rad.
        p: Body roll rate, rad/s.
        q: Body pitch rate, rad/s.
        r: Body yaw rate, rad/s.
        motor_thrusts_n: Actual thrust of each motor, N.
        on_ground: True while resting on the ground.
        crashed: True after a crash.
    """

    time_s: float
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    roll: float
    pitch: float
    yaw: float
    p: float
    q: float
    r: float
    motor_thrusts_n: tuple[float, float, float, float]
    on_ground: bool
    crashed: bool

    @property
    def thrust_n(self) -> float:
        """Total thrust, N."""
        return sum(self.motor_thrusts_n)

    def pose(self) -> Pose:
        """The pose, stamped with ``time_s``."""
        return Pose(self.x, self.y, self.z, self.yaw, self.roll, self.pitch, self.time_s)


@dataclass(frozen=True, slots=True)
class CollisionEvent:
    """A crash reported by the physics.

    Attributes:
        time_s: When it happened, s.
        kind: ``"pole"`` or ``"ground"``.
        x: East position at contact, m.
        y: North position at contact, m.
        z: Height at contact, m.
        speed_m_s: Speed at contact, m/s.
        pole_index: Index of the pole in ``World.poles_xy`` (-1 for the ground).
    """

    time_s: float
    kind: str
    x: float
    y: float
    z: float
    speed_m_s: float
    pole_index: int = -1


class Multirotor:
    """The simulated airframe: state arrays plus the compiled step.

    Args:
        params: Physical parameters.
        poles_xy: Pole centres, shape (n, 2), m (None = no poles).
        pole_radius_m: Pole radius, m.
        pole_z_range_m: (bottom, top) of the poles, m.
        physics_rate_hz: Integration rate, Hz (>= 500).
        start: Initial pose; the vehicle starts at rest on the ground below it (z = 0)
            unless ``start_in_air`` is True.
        start_in_air: Start at ``start.z`` (hovering thrust) instead of on the ground.
    """

    def __init__(
        self,
        params: VehicleParams,
        poles_xy: FloatArray | None = None,
        pole_radius_m: float = 0.25,
        pole_z_range_m: tuple[float, float] = (-2.5, 2.5),
        physics_rate_hz: float = 1000.0,
        start: Pose | None = None,
        start_in_air: bool = False,
    ) -> None:
        if not physics_rate_hz >= 500.0:
            raise ConfigError(f"physics_rate_hz must be >= 500, got {physics_rate_hz}")
        self.params = params
        self.dt_s = 1.0 / physics_rate_hz
        poles = np.zeros((0, 2)) if poles_xy is None else np.asarray(poles_xy, dtype=np.float64)
        self._poles = np.ascontiguousarray(poles.reshape(-1, 2))
        self._p = _param_array(params, self.dt_s, pole_radius_m, pole_z_range_m)
        self._s = np.zeros(STATE_SIZE)
        self._ctl = np.zeros(3)
        self._cmd = np.zeros(CMD_SIZE)
        self._out = np.zeros(OUT_SIZE)
        self._last_command: AttitudeCommand | None = None
        self._last_wind: tuple[float, float, float] | None = None
        self._steps = 0
        self.reset(start if start is not None else Pose(0.0, 0.0), start_in_air)

    @property
    def time_s(self) -> float:
        """Simulated time, s."""
        return self._steps * self.dt_s

    @property
    def crashed(self) -> bool:
        """True after a crash (motors stopped for good)."""
        return bool(self._s[18] > 0.5)

    @property
    def on_ground(self) -> bool:
        """True while resting on the ground."""
        return bool(self._s[17] > 0.5)

    @property
    def position(self) -> tuple[float, float, float]:
        """(x, y, z), m."""
        s = self._s
        return (float(s[0]), float(s[1]), float(s[2]))

    @property
    def motor_thrust_sum_1_5(self) -> float:
        """sum(f_i^1.5) over the motors, N^1.5 (for the power model)."""
        f = np.maximum(self._s[13:17], 0.0)
        return float(np.sum(f * np.sqrt(f)))

    def reset(self, pose: Pose, in_air: bool = False) -> None:
        """Place the vehicle at rest at ``pose`` (on the ground unless ``in_air``)."""
        s = self._s
        s[:] = 0.0
        s[0], s[1] = pose.x, pose.y
        s[2] = pose.z if in_air else 0.0
        s[6:10] = quat_from_euler(0.0, 0.0, pose.yaw)
        s[17] = 0.0 if in_air and pose.z > 0.0 else 1.0
        if in_air:
            s[13:17] = self.params.weight_n / 4.0
        self._ctl[:] = 0.0

    def warm_up(self) -> None:
        """Load (or compile) the machine code now rather than on the first step."""
        advance_kernel(self._s, self._ctl, self._p, self._cmd, self._poles, 0, self._out)

    def advance(
        self,
        command: AttitudeCommand,
        until_s: float,
        wind_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0),
        thrust_scale: float = 1.0,
    ) -> CollisionEvent | None:
        """Integrate up to simulated time ``until_s`` holding ``command``.

        Args:
            command: Attitude/thrust command held over the interval.
            until_s: Target time, s; the physics steps while ``time_s + dt <= until_s``.
            wind_m_s: Wind velocity, ENU world frame, m/s.
            thrust_scale: Factor on the rated motor thrust (battery voltage), 0..1.2.

        Returns:
            The crash that happened during the interval, or None.
        """
        n = math.floor(until_s / self.dt_s + 1e-6) - self._steps
        if n <= 0:
            return None
        c = self._cmd
        if command is not self._last_command:  # the command changes at the control rate only
            self._last_command = command
            c[0], c[1], c[2] = command.roll_rad, command.pitch_rad, command.yaw_rad
            c[3], c[4] = command.yaw_rate_rad_s, command.thrust_n
            c[5] = 1.0 if command.yaw_rate_only else 0.0
            c[6] = 1.0 if command.motors_on else 0.0
        if wind_m_s is not self._last_wind:
            self._last_wind = wind_m_s
            c[7], c[8], c[9] = wind_m_s
        c[10] = thrust_scale
        start_steps = self._steps
        code = advance_kernel(self._s, self._ctl, self._p, c, self._poles, n, self._out)
        self._steps += n
        return collision_event(code, self._out, start_steps, self.dt_s)

    def state(self) -> RigidBodyState:
        """The present ground-truth state."""
        s = self._s
        roll, pitch, yaw = euler_from_quat(float(s[6]), float(s[7]), float(s[8]), float(s[9]))
        return RigidBodyState(
            time_s=self.time_s,
            x=float(s[0]),
            y=float(s[1]),
            z=float(s[2]),
            vx=float(s[3]),
            vy=float(s[4]),
            vz=float(s[5]),
            roll=roll,
            pitch=pitch,
            yaw=yaw,
            p=float(s[10]),
            q=float(s[11]),
            r=float(s[12]),
            motor_thrusts_n=(float(s[13]), float(s[14]), float(s[15]), float(s[16])),
            on_ground=self.on_ground,
            crashed=self.crashed,
        )


def collision_event(
    code: int, out: npt.NDArray[np.float64], start_steps: int, dt_s: float
) -> CollisionEvent | None:
    """The event a kernel advance reported (its return ``code`` and ``out`` record), if any.

    Args:
        code: ``EVENT_NONE``, ``EVENT_POLE`` or ``EVENT_GROUND``.
        out: The kernel's output record (pole index, speed, step, position).
        start_steps: Physics steps taken before the advance.
        dt_s: Physics step, s.
    """
    if code == EVENT_NONE:
        return None
    return CollisionEvent(
        time_s=(start_steps + out[3]) * dt_s,
        kind="pole" if code == EVENT_POLE else "ground",
        x=float(out[4]),
        y=float(out[5]),
        z=float(out[6]),
        speed_m_s=float(out[2]),
        pole_index=int(out[1]) if code == EVENT_POLE else -1,
    )


def _param_array(
    params: VehicleParams, dt_s: float, pole_radius_m: float, pole_z: tuple[float, float]
) -> FloatArray:
    """Pack the parameters in the order the kernel reads them (see ``_kernel``)."""
    p = np.zeros(PARAM_SIZE)
    ixx, iyy, izz = params.inertia_kg_m2
    p[:] = (
        params.mass_kg,
        GRAVITY_M_S2,
        ixx,
        iyy,
        izz,
        params.arm_length_m / math.sqrt(2.0),
        params.yaw_torque_per_thrust_m,
        params.max_thrust_per_motor_n,
        1.0 - math.exp(-dt_s / params.motor_time_constant_s),
        params.drag_xy_n_s_m,
        params.drag_z_n_s_m,
        params.rot_drag_n_m_s,
        params.radius_m,
        params.crash_speed_m_s,
        params.att_kp_rp,
        params.att_kp_yaw,
        params.rate_kp_rp,
        params.rate_kp_yaw,
        params.rate_ki,
        params.max_rate_rp_rad_s,
        params.max_rate_yaw_rad_s,
        pole_radius_m,
        pole_z[0],
        pole_z[1],
        dt_s,
    )
    return p


__all__ = [
    "EVENT_GROUND",
    "EVENT_NONE",
    "EVENT_POLE",
    "GRAVITY_M_S2",
    "MOTORS_OFF",
    "AttitudeCommand",
    "CollisionEvent",
    "Multirotor",
    "RigidBodyState",
    "VehicleParams",
]
