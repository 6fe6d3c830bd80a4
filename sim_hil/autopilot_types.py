"""The types of the emulated autopilot's interface and state: enums, snapshot, config, target.

``AutopilotKind``, ``Mode``, ``LandedState`` and ``VehicleSnapshot`` are the pinned interface
the protocol servers use (``docs/sim_interface.md``; re-exported by ``sim_hil.autopilot``);
``AutopilotConfig`` holds the autopilot's options; ``Target`` is the active control target of
the outer loop. ``SEV_*`` are the MAVLink severities of STATUSTEXT. Frames: ENU world, metres,
radians, seconds.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose, RangeScan, Twist
from sim_hil.estimator import EstimatorConfig
from sim_hil.flight_control import MinJerkSegment
from sim_hil.sensors import MultiRangerReading

SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 3, 4, 5, 6


class AutopilotKind(enum.Enum):
    """Which firmware the emulator plays."""

    ARDUCOPTER = "arducopter"
    PX4 = "px4"
    CRAZYFLIE = "crazyflie"


class Mode(enum.Enum):
    """Vehicle-level flight modes; servers map them to custom modes (HOLD = PX4 AUTO.LOITER)."""

    STABILIZE = "STABILIZE"
    GUIDED = "GUIDED"
    LAND = "LAND"
    LOITER = "LOITER"
    RTL = "RTL"
    OFFBOARD = "OFFBOARD"
    POSCTL = "POSCTL"
    HOLD = "HOLD"


class LandedState(enum.Enum):
    """MAV_LANDED_STATE-like flight phase."""

    ON_GROUND = "ON_GROUND"
    TAKING_OFF = "TAKING_OFF"
    IN_AIR = "IN_AIR"
    LANDING = "LANDING"


@dataclass(frozen=True)
class VehicleSnapshot:
    """Everything a server needs for telemetry (ENU world frame, SI units).

    Attributes:
        time_s: Vehicle clock (simulated time since boot), s.
        pose: The estimator's pose (what the vehicle believes), stamped with ``time_s``.
        twist: The estimator's ENU velocity; ``yaw_rate`` is the body yaw rate.
        angular_rate_rad_s: Body rates (p, q, r), rad/s.
        armed: Motors armed.
        mode: Flight mode.
        landed_state: Flight phase.
        crashed: True after a crash (the flight is over).
        battery_voltage_v: Terminal voltage, V.
        battery_current_a: Discharge current, A.
        battery_remaining_pct: Remaining charge, 0..100.
        battery_level: ``"ok"``, ``"low"`` or ``"critical"``.
        ranges: Latest Multi-ranger reading, None without the deck or before the first.
        ranges_time_s: Vehicle time of ``ranges``, s.
        zrange_m: Height above ground from the downward ranger, m (None = out of range/none).
        position_valid: The estimator has a position (external pose received recently).
        can_arm: The pre-arm checks pass.
        prearm_failures: Reasons the checks fail, empty when ``can_arm``.
        home_enu: Home position, ENU, m.
        lidar_scan: Latest 360° lidar scan (body frame) when the optional lidar is on.
    """

    time_s: float
    pose: Pose
    twist: Twist
    angular_rate_rad_s: tuple[float, float, float]
    armed: bool
    mode: Mode
    landed_state: LandedState
    crashed: bool
    battery_voltage_v: float
    battery_current_a: float
    battery_remaining_pct: float
    battery_level: str
    ranges: MultiRangerReading | None
    ranges_time_s: float
    zrange_m: float | None
    position_valid: bool
    can_arm: bool
    prearm_failures: tuple[str, ...]
    home_enu: tuple[float, float, float]
    lidar_scan: RangeScan | None = None


@dataclass(frozen=True)
class AutopilotConfig:
    """Autopilot options.

    Attributes:
        control_rate_hz: Rate of the position/velocity loops and the supervisor, Hz.
        initial_mode: Boot mode; None = the firmware's (STABILIZE, POSCTL, GUIDED for CF).
        estimator: Estimator gains and position timeout.
        max_level_tilt_rad: Pre-arm "not level" threshold, rad.
        landed_debounce_s: Ground contact must last this long to count as landed, s.
        idle_thrust_fraction: Thrust of spinning-but-idle motors (armed on the ground), of max.
        has_multiranger: The Multi-ranger deck is fitted.
        has_zranger: A downward ranger (flow deck) is fitted.
        onboard_apps: App-layer programs flashed on a Crazyflie (``linkwd``: the project's
            link watchdog, ``sim_hil.onboard_app``); empty = stock firmware.
    """

    control_rate_hz: float = 100.0
    initial_mode: Mode | None = None
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    max_level_tilt_rad: float = math.radians(25.0)
    landed_debounce_s: float = 0.3
    idle_thrust_fraction: float = 0.05
    has_multiranger: bool = True
    has_zranger: bool = True
    onboard_apps: tuple[str, ...] = ("linkwd",)

    def __post_init__(self) -> None:
        """Validate."""
        if not 20.0 <= self.control_rate_hz <= 1000.0:
            raise ConfigError(f"control_rate_hz must be in [20, 1000], got {self.control_rate_hz}")
        if not 0.0 < self.max_level_tilt_rad < math.pi / 2.0:
            raise ConfigError("max_level_tilt_rad must be in (0, pi/2)")
        if not 0.0 <= self.landed_debounce_s <= 5.0:
            raise ConfigError("landed_debounce_s must be in [0, 5]")
        if not 0.0 <= self.idle_thrust_fraction < 0.25:
            raise ConfigError("idle_thrust_fraction must be in [0, 0.25)")
        unknown = sorted(set(self.onboard_apps) - {"linkwd"})
        if unknown:
            raise ConfigError(f"onboard_apps: unknown app(s) {unknown} (known: linkwd)")


class TargetKind(enum.Enum):
    """What the outer loop is tracking."""

    OFF = "off"  # motors stopped
    IDLE = "idle"  # armed on the ground, motors at idle
    POSITION = "position"
    VELOCITY = "velocity"
    TRAJECTORY = "trajectory"
    LEVEL = "level"  # roll/pitch zero, height hold (Crazyflie watchdog, STABILIZE)
    DESCEND = "descend"  # land: hold x, y (if known), descend at a fixed speed


@dataclass(slots=True)
class Target:
    """The active control target (mutable: the yaw integrates a commanded yaw rate)."""

    kind: TargetKind
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0
    yaw_rate: float | None = None
    hold_z: float | None = None
    segment: MinJerkSegment | None = None
    speed_m_s: float = 0.5
    brake: bool = False  # a zero-velocity target that becomes a position hold once stopped
