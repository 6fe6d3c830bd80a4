"""PID loops and the position/yaw controller that turns a target into a velocity setpoint.

``Pid`` is a textbook parallel PID (Astrom & Murray, "Feedback Systems", 2nd ed., ch. 11)
with the three guards a flight loop needs:

* anti-windup: the integral *contribution* is clamped to ``integral_limit`` and the
  integrator stops accumulating while the output is saturated in the error's direction
  (conditional integration);
* derivative on the error, low-pass filtered with ``derivative_alpha`` (0 = no filter),
  and skipped on the first update so a step does not kick;
* an output clamp ``output_limit``.

``PositionController`` has two outputs (``PositionControllerConfig.output``):

* ``velocity``: one PID per axis (x, y share gains) and one on yaw, plus the path follower's
  feed-forward velocity, the horizontal speed clamped as a vector (so a limit never bends the
  direction of flight); the vehicle tracks (vx, vy, yaw_rate) and holds the height ``z``.
  The reference gains (reference_spec.md 9.3: position kp 1.0, ki 0.01, kd 0, anti-windup
  0.5; yaw kp 1.0, kd 0.001) are the defaults.
* ``position`` (default): the target itself as a ``POSITION`` setpoint (with a fraction
  ``velocity_ff_gain`` of the feed-forward), for the vehicle's own position loop. It is the
  stall-safe choice: if the flight computer stops sending (a long decision, an overloaded
  host), a velocity setpoint keeps the vehicle moving, a position setpoint on the planned
  path makes it stop there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from flightstack.core.errors import ConfigError
from flightstack.core.frames import wrap_angle
from flightstack.core.types import Pose, Setpoint, SetpointKind


@dataclass(frozen=True, slots=True)
class PidGains:
    """Gains and limits of one PID loop.

    Attributes:
        kp: Proportional gain (output units per error unit).
        ki: Integral gain (per error unit per second).
        kd: Derivative gain (per error unit per 1/second).
        integral_limit: Largest magnitude of the integral contribution ``ki * integral``.
        output_limit: Largest magnitude of the output; ``math.inf`` for none.
        derivative_alpha: Low-pass weight of the previous derivative in [0, 1).
    """

    kp: float = 1.0
    ki: float = 0.0
    kd: float = 0.0
    integral_limit: float = 0.5
    output_limit: float = math.inf
    derivative_alpha: float = 0.0

    def __post_init__(self) -> None:
        """Gains must be finite and >= 0, limits > 0, alpha in [0, 1)."""
        for name in ("kp", "ki", "kd"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"PidGains.{name} must be finite and >= 0, got {value}")
        if not self.integral_limit >= 0.0 or math.isnan(self.integral_limit):
            raise ConfigError(f"PidGains.integral_limit must be >= 0, got {self.integral_limit}")
        if not self.output_limit > 0.0:
            raise ConfigError(f"PidGains.output_limit must be > 0, got {self.output_limit}")
        if not 0.0 <= self.derivative_alpha < 1.0:
            raise ConfigError(
                f"PidGains.derivative_alpha must be in [0, 1): {self.derivative_alpha}"
            )


class Pid:
    """One PID loop with anti-windup and an output clamp (see the module docstring)."""

    def __init__(self, gains: PidGains) -> None:
        self.gains = gains
        self._integral = 0.0
        self._previous_error: float | None = None
        self._derivative = 0.0

    @property
    def integral_term(self) -> float:
        """The present integral contribution ``ki * integral``."""
        return self.gains.ki * self._integral

    def reset(self) -> None:
        """Forget the integral and the derivative history."""
        self._integral = 0.0
        self._previous_error = None
        self._derivative = 0.0

    def update(self, error: float, dt_s: float) -> float:
        """One step of the loop.

        Args:
            error: Target minus measurement, in the loop's units.
            dt_s: Time since the previous update, s; <= 0 returns the proportional part only.

        Returns:
            The clamped output.
        """
        g = self.gains
        if dt_s <= 0.0 or not math.isfinite(dt_s):
            return _clamp(g.kp * error, g.output_limit)
        if self._previous_error is not None and g.kd > 0.0:
            raw = (error - self._previous_error) / dt_s
            self._derivative = (
                g.derivative_alpha * self._derivative + (1 - g.derivative_alpha) * raw
            )
        self._previous_error = error
        unsaturated = g.kp * error + self.integral_term + g.kd * self._derivative
        saturated = abs(unsaturated) >= g.output_limit and unsaturated * error > 0.0
        if g.ki > 0.0 and not saturated:
            self._integral += error * dt_s
            bound = g.integral_limit / g.ki
            self._integral = max(-bound, min(bound, self._integral))
        return _clamp(g.kp * error + self.integral_term + g.kd * self._derivative, g.output_limit)


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


@dataclass(frozen=True, slots=True)
class PositionControllerConfig:
    """Gains and limits of the position / yaw controller.

    Attributes:
        xy: Horizontal position loop (m -> m/s), shared by x and y.
        z: Height loop (m -> m/s).
        yaw: Heading loop (rad -> rad/s).
        max_speed_xy_m_s: Horizontal speed limit (vector norm), m/s.
        max_speed_z_m_s: Vertical speed limit, m/s.
        max_yaw_rate_rad_s: Yaw-rate limit, rad/s.
        output: ``position`` or ``velocity`` setpoints (module docstring).
        velocity_ff_gain: Fraction of the feed-forward velocity sent with position setpoints
            (0: a stalled stream leaves the vehicle at the last target, not past it).
    """

    xy: PidGains = field(default_factory=lambda: PidGains(1.0, 0.01, 0.0, 0.5, 1.0))
    z: PidGains = field(default_factory=lambda: PidGains(1.0, 0.01, 0.0, 0.5, 0.5))
    yaw: PidGains = field(default_factory=lambda: PidGains(1.0, 0.0, 0.001, 0.5, 1.0))
    max_speed_xy_m_s: float = 1.0
    max_speed_z_m_s: float = 0.5
    max_yaw_rate_rad_s: float = 1.0
    output: str = "position"
    velocity_ff_gain: float = 0.0

    def __post_init__(self) -> None:
        """Limits must be finite and > 0; the output a known kind."""
        if self.output not in ("position", "velocity"):
            raise ConfigError(
                f"PositionControllerConfig.output must be position or velocity: {self.output!r}"
            )
        if not 0.0 <= self.velocity_ff_gain <= 1.0:
            raise ConfigError("PositionControllerConfig.velocity_ff_gain must lie in [0, 1]")
        for name in ("max_speed_xy_m_s", "max_speed_z_m_s", "max_yaw_rate_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"PositionControllerConfig.{name} must be > 0, got {value}")


@dataclass(frozen=True, slots=True)
class Target:
    """Where the controller should bring the vehicle, ENU world frame.

    Attributes:
        x: East, m.
        y: North, m.
        z: Height, m.
        yaw: Heading, rad.
        vx: Feed-forward east velocity, m/s.
        vy: Feed-forward north velocity, m/s.
        yaw_rate: Feed-forward yaw rate, rad/s.
    """

    x: float
    y: float
    z: float
    yaw: float
    vx: float = 0.0
    vy: float = 0.0
    yaw_rate: float = 0.0


class PositionController:
    """PID position + yaw controller producing ``VELOCITY`` setpoints."""

    def __init__(self, config: PositionControllerConfig | None = None) -> None:
        self.config = config if config is not None else PositionControllerConfig()
        cfg = self.config
        self._x = Pid(cfg.xy)
        self._y = Pid(cfg.xy)
        self._z = Pid(cfg.z)
        self._yaw = Pid(cfg.yaw)

    def reset(self) -> None:
        """Reset every loop (call when control is (re)started)."""
        for loop in (self._x, self._y, self._z, self._yaw):
            loop.reset()

    def update(self, pose: Pose, target: Target, dt_s: float, now_s: float = 0.0) -> Setpoint:
        """One control step.

        Args:
            pose: Present estimate, ENU.
            target: Target pose and feed-forward, ENU.
            dt_s: Time since the previous step, s.
            now_s: Timestamp for the setpoint, s.

        Returns:
            A ``VELOCITY`` setpoint holding height ``target.z``. Its (x, y) is the present
            position (where a vehicle integrating the velocity starts from), its yaw the
            target heading, vz the height loop's output, for vehicles that take them.
        """
        cfg = self.config
        if cfg.output == "position":
            return self._position(target, now_s)
        vx = target.vx + self._x.update(target.x - pose.x, dt_s)
        vy = target.vy + self._y.update(target.y - pose.y, dt_s)
        speed = math.hypot(vx, vy)
        if speed > cfg.max_speed_xy_m_s:
            vx, vy = vx * cfg.max_speed_xy_m_s / speed, vy * cfg.max_speed_xy_m_s / speed
        vz = _clamp(self._z.update(target.z - pose.z, dt_s), cfg.max_speed_z_m_s)
        yaw_error = wrap_angle(target.yaw - pose.yaw)
        yaw_rate = _clamp(
            target.yaw_rate + self._yaw.update(yaw_error, dt_s), cfg.max_yaw_rate_rad_s
        )
        return Setpoint(
            x=pose.x,
            y=pose.y,
            z=target.z,
            yaw=wrap_angle(target.yaw),
            vx=vx,
            vy=vy,
            vz=vz,
            yaw_rate=yaw_rate,
            kind=SetpointKind.VELOCITY,
            timestamp_s=now_s,
        )

    def _position(self, target: Target, now_s: float) -> Setpoint:
        gain = self.config.velocity_ff_gain
        return Setpoint(
            x=target.x,
            y=target.y,
            z=target.z,
            yaw=wrap_angle(target.yaw),
            vx=gain * target.vx,
            vy=gain * target.vy,
            kind=SetpointKind.POSITION,
            timestamp_s=now_s,
        )
