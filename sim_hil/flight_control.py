"""Outer loops of the emulated firmware: position -> velocity -> acceleration -> attitude.

The cascade every multirotor firmware runs (Crazyflie ``position_controller_pid.c``,
ArduPilot ``AC_PosControl``, PX4 ``PositionControl``): a P position loop with speed limits
and a shaped (acceleration-limited) velocity demand, a PI velocity loop producing an
acceleration, and the conversion of that acceleration plus gravity into a collective thrust
and a roll/pitch attitude (tilt-limited) for the attitude loops in ``sim_hil._kernel``.

``MinJerkSegment`` is the smooth point-to-point trajectory of the Crazyflie high-level
commander (takeoff, go_to, land) and of the MAVLink takeoff and go-to emulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.core.errors import ConfigError
from sim_hil.dynamics import AttitudeCommand
from sim_hil.estimator import Estimate
from sim_hil.vehicle_params import GRAVITY_M_S2, VehicleParams


@dataclass(frozen=True)
class ControllerGains:
    """Outer-loop gains.

    Attributes:
        pos_kp_xy: Horizontal position gain, (m/s)/m.
        pos_kp_z: Vertical position gain, (m/s)/m.
        vel_kp_xy: Horizontal velocity gain, (m/s^2)/(m/s).
        vel_ki_xy: Horizontal velocity integral gain, (m/s^2)/m.
        vel_kp_z: Vertical velocity gain, (m/s^2)/(m/s).
        vel_ki_z: Vertical velocity integral gain, (m/s^2)/m.
        integral_limit_m_s2: Clamp of each integral's contribution, m/s^2.
    """

    pos_kp_xy: float = 1.6
    pos_kp_z: float = 1.8
    vel_kp_xy: float = 3.5
    vel_ki_xy: float = 1.0
    vel_kp_z: float = 5.0
    vel_ki_z: float = 3.0
    integral_limit_m_s2: float = 2.0

    def __post_init__(self) -> None:
        """All gains finite and >= 0 (the proportional ones > 0)."""
        for key, value in self.__dict__.items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"controller gain {key} must be finite and >= 0")
        if min(self.pos_kp_xy, self.pos_kp_z, self.vel_kp_xy, self.vel_kp_z) <= 0.0:
            raise ConfigError("controller proportional gains must be > 0")

    @classmethod
    def for_vehicle(cls, params: VehicleParams) -> ControllerGains:
        """Gains matched to the inner-loop bandwidth of ``params``."""
        if params.name == "crazyflie":
            return cls()
        return cls(pos_kp_xy=1.2, pos_kp_z=1.5, vel_kp_xy=2.5, vel_ki_xy=0.6, vel_kp_z=4.0)


@dataclass(frozen=True, slots=True)
class Limits:
    """Kinematic limits the outer loop respects.

    Attributes:
        speed_xy_m_s: Horizontal speed, m/s.
        speed_up_m_s: Climb speed, m/s.
        speed_down_m_s: Descent speed, m/s.
        accel_xy_m_s2: Horizontal acceleration of the velocity demand, m/s^2.
        tilt_rad: Maximum tilt, rad.
    """

    speed_xy_m_s: float = 1.0
    speed_up_m_s: float = 1.0
    speed_down_m_s: float = 0.75
    accel_xy_m_s2: float = 2.0
    tilt_rad: float = math.radians(30.0)


class PositionController:
    """Position/velocity PI cascade producing ``AttitudeCommand``s."""

    def __init__(self, vehicle: VehicleParams, gains: ControllerGains | None = None) -> None:
        self.vehicle = vehicle
        self.gains = gains if gains is not None else ControllerGains.for_vehicle(vehicle)
        self._i = [0.0, 0.0, 0.0]
        self._v_dem = [0.0, 0.0, 0.0]

    def reset(self, est: Estimate | None = None) -> None:
        """Clear the integrators and restart the velocity shaping from ``est``'s velocity."""
        self._i = [0.0, 0.0, 0.0]
        self._v_dem = [0.0, 0.0, 0.0] if est is None else [est.vx, est.vy, est.vz]

    def position(
        self,
        est: Estimate,
        target: tuple[float, float, float],
        yaw_rad: float,
        limits: Limits,
        dt_s: float,
        v_ff: tuple[float, float, float] = (0.0, 0.0, 0.0),
        a_ff: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw_rate_ff: float = 0.0,
    ) -> AttitudeCommand:
        """Track a position (with optional velocity/acceleration feed-forward)."""
        g = self.gains
        vx = g.pos_kp_xy * (target[0] - est.x) + v_ff[0]
        vy = g.pos_kp_xy * (target[1] - est.y) + v_ff[1]
        vz = g.pos_kp_z * (target[2] - est.z) + v_ff[2]
        return self.velocity(est, (vx, vy, vz), yaw_rad, limits, dt_s, a_ff, yaw_rate_ff)

    def velocity(
        self,
        est: Estimate,
        v_des: tuple[float, float, float],
        yaw_rad: float,
        limits: Limits,
        dt_s: float,
        a_ff: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw_rate_ff: float = 0.0,
    ) -> AttitudeCommand:
        """Track a velocity (ENU world) holding ``yaw_rad``."""
        vx, vy = _limit_norm(v_des[0], v_des[1], limits.speed_xy_m_s)
        vz = min(max(v_des[2], -limits.speed_down_m_s), limits.speed_up_m_s)
        vx, vy = self._shape(vx, vy, limits.accel_xy_m_s2 * dt_s)
        self._v_dem[2] = vz
        g = self.gains
        ex, ey, ez = vx - est.vx, vy - est.vy, vz - est.vz
        lim = g.integral_limit_m_s2
        i = self._i
        i[0] = _clamp(i[0] + g.vel_ki_xy * ex * dt_s, lim)
        i[1] = _clamp(i[1] + g.vel_ki_xy * ey * dt_s, lim)
        i[2] = _clamp(i[2] + g.vel_ki_z * ez * dt_s, lim)
        ax = g.vel_kp_xy * ex + i[0] + a_ff[0]
        ay = g.vel_kp_xy * ey + i[1] + a_ff[1]
        az = g.vel_kp_z * ez + i[2] + a_ff[2]
        return self.attitude_for(ax, ay, az, yaw_rad, limits.tilt_rad, yaw_rate_ff)

    def level(
        self, est: Estimate, z_hold_m: float, yaw_rate_rad_s: float, dt_s: float, limits: Limits
    ) -> AttitudeCommand:
        """Level attitude, hold height ``z_hold_m``, turn at ``yaw_rate_rad_s`` (no xy hold)."""
        g = self.gains
        vz = min(max(g.pos_kp_z * (z_hold_m - est.z), -limits.speed_down_m_s), limits.speed_up_m_s)
        ez = vz - est.vz
        self._i[2] = _clamp(self._i[2] + g.vel_ki_z * ez * dt_s, g.integral_limit_m_s2)
        az = g.vel_kp_z * ez + self._i[2]
        thrust = self._thrust(az, 1.0)
        return AttitudeCommand(0.0, 0.0, est.yaw, yaw_rate_rad_s, thrust, True, True)

    def attitude_for(
        self, ax: float, ay: float, az: float, yaw_rad: float, tilt_rad: float, yaw_rate: float
    ) -> AttitudeCommand:
        """Thrust and roll/pitch that produce world acceleration (ax, ay, az) at ``yaw_rad``."""
        lift = max(az + GRAVITY_M_S2, 0.2 * GRAVITY_M_S2)  # never ask for a free fall
        max_h = lift * math.tan(tilt_rad)
        ax, ay = _limit_norm(ax, ay, max_h)
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        a_fwd = c * ax + s * ay
        a_left = -s * ax + c * ay
        norm = math.sqrt(a_fwd * a_fwd + a_left * a_left + lift * lift)
        # Body z axis along the demanded specific force; Z-Y-X Euler: b = (cr sp, -sr, cr cp).
        roll = math.asin(max(-1.0, min(1.0, -a_left / norm)))
        pitch = math.atan2(a_fwd, lift)
        thrust = min(self.vehicle.mass_kg * norm, self.vehicle.max_total_thrust_n * 1.2)
        return AttitudeCommand(roll, pitch, yaw_rad, yaw_rate, thrust, False, True)

    def _thrust(self, az: float, tilt_cos: float) -> float:
        lift = max(az + GRAVITY_M_S2, 0.2 * GRAVITY_M_S2)
        return min(self.vehicle.mass_kg * lift / tilt_cos, self.vehicle.max_total_thrust_n * 1.2)

    def _shape(self, vx: float, vy: float, dv_max: float) -> tuple[float, float]:
        """Rate-limit the horizontal velocity demand (acceleration shaping)."""
        d = self._v_dem
        dx, dy = _limit_norm(vx - d[0], vy - d[1], dv_max)
        d[0] += dx
        d[1] += dy
        return d[0], d[1]


@dataclass(frozen=True, slots=True)
class TrajectorySample:
    """One point of a trajectory (ENU world).

    Attributes:
        position: (x, y, z), m.
        velocity: (vx, vy, vz), m/s.
        acceleration: (ax, ay, az), m/s^2.
        yaw_rad: Heading, rad.
        yaw_rate_rad_s: Heading rate, rad/s.
        done: True once the end time has passed.
    """

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    acceleration: tuple[float, float, float]
    yaw_rad: float
    yaw_rate_rad_s: float
    done: bool


@dataclass(frozen=True)
class MinJerkSegment:
    """A straight minimum-jerk segment: s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5.

    Attributes:
        start: Start position (x, y, z), m.
        end: End position, m.
        start_yaw_rad: Heading at the start, rad.
        end_yaw_rad: Heading at the end, rad (reached the short way round).
        t0_s: Start time, s.
        duration_s: Duration, s (> 0).
    """

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    start_yaw_rad: float
    end_yaw_rad: float
    t0_s: float
    duration_s: float

    def __post_init__(self) -> None:
        """Refuse a non-positive or non-finite duration."""
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ConfigError(f"trajectory duration must be > 0, got {self.duration_s}")

    @staticmethod
    def duration_for(distance_m: float, speed_m_s: float, min_s: float = 0.5) -> float:
        """Duration whose average speed makes the peak speed ``speed_m_s`` (peak = 1.875 avg)."""
        return max(1.875 * distance_m / max(speed_m_s, 1e-3), min_s)

    def sample(self, t_s: float) -> TrajectorySample:
        """The trajectory at time ``t_s`` (held at the end after it finishes)."""
        T = self.duration_s
        tau = min(max((t_s - self.t0_s) / T, 0.0), 1.0)
        s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / T
        dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T)
        d = [e - b for b, e in zip(self.start, self.end, strict=True)]
        dyaw = (self.end_yaw_rad - self.start_yaw_rad + math.pi) % (2.0 * math.pi) - math.pi
        pos = (self.start[0] + d[0] * s, self.start[1] + d[1] * s, self.start[2] + d[2] * s)
        vel = (d[0] * ds, d[1] * ds, d[2] * ds)
        acc = (d[0] * dds, d[1] * dds, d[2] * dds)
        yaw = self.start_yaw_rad + dyaw * s
        done = t_s >= self.t0_s + T - 1e-9
        return TrajectorySample(pos, vel, acc, yaw, dyaw * ds, done)


def _limit_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    if n <= limit or n == 0.0:
        return x, y
    k = limit / n
    return x * k, y * k


def _clamp(v: float, lim: float) -> float:
    return min(max(v, -lim), lim)
