"""The fake vehicle's physics and firmware: a first-order position response plus a watchdog.

``FakeModel`` is pure and deterministic: ``advance(t_s)`` integrates exactly (first-order
lag with an optional speed clamp) in substeps no longer than the telemetry period, so the
same command sequence gives the same trajectory however often it is queried.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from flightstack.core.errors import ConfigError
from flightstack.core.frames import wrap_angle
from flightstack.core.types import Pose, Setpoint, SetpointKind, Twist
from flightstack.transport.vehicle import FlightPhase

_ARRIVE_Z_M = 0.05
_GROUND_Z_M = 0.02


@dataclass(frozen=True)
class FakeConfig:
    """Behaviour of the fake vehicle.

    Attributes:
        tau_s: Time constant of the first-order position response, s.
        yaw_tau_s: Time constant of the yaw response, s.
        max_speed_m_s: Speed clamp of the response, m/s (None: unclamped).
        telemetry_period_s: Telemetry sample period, s.
        ranges_period_s: Range-scan period, s.
        offboard_timeout_s: Setpoint watchdog: without a setpoint this long, the fake holds, s.
        failsafe_land_after_s: Without setpoints this long, the fake lands, s.
        link_timeout_s: A link loss is detected (state LOST) this long after it happens, s.
        setpoint_min_rate_hz: The setpoint rate the fake asks for, Hz.
        auto_disarm_on_land: Disarm when touching down after a landing.
        requires_external_pose: Readiness needs external poses (a mocap-only vehicle).
        external_pose_timeout_s: How recent the last external pose must be, s.
        start_x: Start east position, m.
        start_y: Start north position, m.
        start_yaw: Start heading, rad.
        battery_v: Battery voltage at start, V.
        battery_drain_v_s: Voltage drop per second while armed, V/s.
        battery_low_v: Below this the battery level is LOW, V.
        battery_critical_v: Below this arming is refused, V.
    """

    tau_s: float = 0.35
    yaw_tau_s: float = 0.3
    max_speed_m_s: float | None = 1.5
    telemetry_period_s: float = 0.02
    ranges_period_s: float = 0.1
    offboard_timeout_s: float = 0.5
    failsafe_land_after_s: float = 2.0
    link_timeout_s: float = 0.5
    setpoint_min_rate_hz: float = 10.0
    auto_disarm_on_land: bool = True
    requires_external_pose: bool = False
    external_pose_timeout_s: float = 0.5
    start_x: float = 0.0
    start_y: float = 0.0
    start_yaw: float = 0.0
    battery_v: float = 4.1
    battery_drain_v_s: float = 0.0
    battery_low_v: float = 3.5
    battery_critical_v: float = 3.2

    def __post_init__(self) -> None:
        """Validate."""
        positive = {
            "tau_s": self.tau_s,
            "yaw_tau_s": self.yaw_tau_s,
            "telemetry_period_s": self.telemetry_period_s,
            "ranges_period_s": self.ranges_period_s,
            "offboard_timeout_s": self.offboard_timeout_s,
            "link_timeout_s": self.link_timeout_s,
            "setpoint_min_rate_hz": self.setpoint_min_rate_hz,
        }
        for name, value in positive.items():
            if not value > 0.0:
                raise ConfigError(f"FakeConfig.{name} must be > 0, got {value}")
        if self.max_speed_m_s is not None and self.max_speed_m_s <= 0.0:
            raise ConfigError("FakeConfig.max_speed_m_s must be > 0 or None")
        if self.failsafe_land_after_s < self.offboard_timeout_s:
            raise ConfigError("FakeConfig.failsafe_land_after_s must be >= offboard_timeout_s")


@dataclass
class FakeModel:
    """Mutable vehicle state and its integration (not thread-safe; the fake is single-threaded).

    Attributes:
        config: Behaviour.
        t_s: Time the state is valid at, s.
    """

    config: FakeConfig
    t_s: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    target: Setpoint = field(default_factory=lambda: Setpoint(0.0, 0.0, 0.0))
    armed: bool = False
    phase: FlightPhase = FlightPhase.ON_GROUND
    mode: str = "IDLE"
    battery_v: float = 4.1
    last_setpoint_s: float | None = None
    notices: list[str] = field(default_factory=list)

    @classmethod
    def create(cls, config: FakeConfig, t_s: float) -> FakeModel:
        """A vehicle on the ground at the configured start."""
        model = cls(config, t_s, x=config.start_x, y=config.start_y, yaw=config.start_yaw)
        model.battery_v = config.battery_v
        model.target = Setpoint(config.start_x, config.start_y, 0.0, yaw=config.start_yaw)
        return model

    def pose(self) -> Pose:
        """Current pose, ENU."""
        return Pose(self.x, self.y, self.z, self.yaw, timestamp_s=self.t_s)

    def twist(self) -> Twist:
        """Current velocity, ENU."""
        return Twist(self.vx, self.vy, self.vz, timestamp_s=self.t_s)

    def advance(self, t_s: float) -> None:
        """Integrate up to ``t_s`` (no-op when ``t_s`` is not later than the state)."""
        step = self.config.telemetry_period_s
        while self.t_s < t_s - 1e-12:
            self._step(min(step, t_s - self.t_s))

    def _step(self, dt: float) -> None:
        self._watchdog()
        target = self.target
        if target.kind is SetpointKind.VELOCITY and self.mode == "OFFBOARD":
            self.target = target = Setpoint(
                target.x + target.vx * dt, target.y + target.vy * dt, target.z,
                wrap_angle(target.yaw + target.yaw_rate * dt), target.vx, target.vy, 0.0,
                target.yaw_rate, SetpointKind.VELOCITY, target.timestamp_s,
            )  # fmt: skip
        if self.armed and self.phase is not FlightPhase.ON_GROUND:
            self._move_toward(target, dt)
        else:
            self.vx = self.vy = self.vz = 0.0
        if self.armed:
            self.battery_v -= self.config.battery_drain_v_s * dt
        self.t_s += dt
        self._update_phase()

    def _move_toward(self, target: Setpoint, dt: float) -> None:
        gain = 1.0 - math.exp(-dt / self.config.tau_s)
        ex, ey, ez = target.x - self.x, target.y - self.y, target.z - self.z
        moves = [ex * gain, ey * gain, ez * gain]
        length = math.sqrt(sum(m * m for m in moves))
        vmax = self.config.max_speed_m_s
        if vmax is not None and length > vmax * dt:
            moves = [m * vmax * dt / length for m in moves]
        self.x, self.y, self.z = self.x + moves[0], self.y + moves[1], max(0.0, self.z + moves[2])
        self.vx, self.vy, self.vz = moves[0] / dt, moves[1] / dt, moves[2] / dt
        yaw_gain = 1.0 - math.exp(-dt / self.config.yaw_tau_s)
        self.yaw = wrap_angle(self.yaw + wrap_angle(target.yaw - self.yaw) * yaw_gain)

    def _update_phase(self) -> None:
        if self.phase is FlightPhase.TAKING_OFF and abs(self.z - self.target.z) < _ARRIVE_Z_M:
            self.phase = FlightPhase.IN_AIR
            if self.mode == "TAKEOFF":
                self.mode = "HOLD"
        elif self.phase is FlightPhase.LANDING and self.z < _GROUND_Z_M:
            self.phase = FlightPhase.ON_GROUND
            self.z = 0.0
            self.mode = "IDLE"
            if self.config.auto_disarm_on_land:
                self.armed = False

    def _watchdog(self) -> None:
        if self.mode not in ("OFFBOARD", "FAILSAFE") or self.last_setpoint_s is None:
            return
        silent_s = self.t_s - self.last_setpoint_s
        if self.mode == "OFFBOARD" and silent_s > self.config.offboard_timeout_s:
            self.mode = "FAILSAFE"
            self.target = Setpoint(self.x, self.y, self.z, self.yaw)
            self.notices.append(f"setpoint stream silent for {silent_s:.2f} s: holding position")
        if self.mode == "FAILSAFE" and silent_s > self.config.failsafe_land_after_s:
            self.notices.append(f"setpoint stream silent for {silent_s:.2f} s: landing")
            self.start_landing()

    def start_landing(self) -> None:
        """Descend to the ground below the current position."""
        self.mode = "LAND"
        self.target = Setpoint(self.x, self.y, 0.0, self.yaw)
        if self.phase is not FlightPhase.ON_GROUND:
            self.phase = FlightPhase.LANDING

    def hold_here(self) -> None:
        """Hold the current position."""
        self.mode = "HOLD"
        self.target = Setpoint(self.x, self.y, self.z, self.yaw)
