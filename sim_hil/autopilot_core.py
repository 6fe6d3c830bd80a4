"""Machinery under ``sim_hil.autopilot``: types, state, estimator, targets, landing detection.

``autopilot.py`` holds the public command API and the per-firmware rules; this module holds
what they share: the enums and the ``VehicleSnapshot`` of the pinned interface, the
configuration, the active control target and how it becomes an ``AttitudeCommand``, the
landed-state detector, the battery level monitor and the STATUSTEXT ring.

STATUSTEXT ring: every text the autopilot says gets the next sequence number and stays in a
ring of the last ``STATUSTEXT_RING_SIZE``. Each consumer (one per MAVLink endpoint) keeps its
own cursor and calls ``statustext_since(cursor)``, so several endpoints each get every text;
``statustext_drain`` is the same with one built-in cursor (tests, single consumers).
"""

from __future__ import annotations

import enum
import itertools
import math
from collections import deque
from dataclasses import dataclass, field

from flightstack.core.errors import ConfigError
from flightstack.core.frames import wrap_angle
from flightstack.core.types import Pose, RangeScan, Twist
from sim_hil.battery import LEVEL_CRITICAL, Battery, BatteryMonitor
from sim_hil.dynamics import MOTORS_OFF, AttitudeCommand, RigidBodyState, VehicleParams
from sim_hil.estimator import Estimate, Estimator, EstimatorConfig
from sim_hil.flight_control import Limits, MinJerkSegment, PositionController
from sim_hil.params import ParamSpec, ParamStore, arducopter_params, crazyflie_params, px4_params
from sim_hil.sensors import MultiRangerReading

SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 3, 4, 5, 6
STATUSTEXT_RING_SIZE = 200
_EVENT_LOG_MAX = 5000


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
    """

    control_rate_hz: float = 100.0
    initial_mode: Mode | None = None
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    max_level_tilt_rad: float = math.radians(25.0)
    landed_debounce_s: float = 0.3
    idle_thrust_fraction: float = 0.05
    has_multiranger: bool = True
    has_zranger: bool = True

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


def default_params(kind: AutopilotKind, vehicle: VehicleParams) -> ParamStore:
    """The parameter table of ``kind``, battery thresholds scaled to the vehicle's pack."""
    tables: dict[AutopilotKind, list[ParamSpec]] = {
        AutopilotKind.ARDUCOPTER: arducopter_params(),
        AutopilotKind.PX4: px4_params(),
        AutopilotKind.CRAZYFLIE: crazyflie_params(),
    }
    store = ParamStore(tables[kind])
    b = vehicle.battery
    if kind is AutopilotKind.ARDUCOPTER:
        store.force("BATT_LOW_VOLT", b.cells * (b.low_cell_v + 0.1))
        store.force("BATT_CRT_VOLT", b.cells * (b.critical_cell_v + 0.1))
        store.force("BATT_ARM_VOLT", b.cells * (b.low_cell_v + 0.2))
        store.force("BATT_CAPACITY", 1000.0 * b.capacity_ah)
    return store


class AutopilotCore:
    """State and machinery shared by the emulated firmwares (see ``Autopilot``)."""

    def __init__(
        self,
        kind: AutopilotKind = AutopilotKind.ARDUCOPTER,
        vehicle: VehicleParams | None = None,
        battery: Battery | None = None,
        config: AutopilotConfig | None = None,
        home_enu: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.kind = kind
        if vehicle is None:
            crazyflie = kind is AutopilotKind.CRAZYFLIE
            vehicle = VehicleParams.crazyflie() if crazyflie else VehicleParams.generic_quad()
        self.vehicle = vehicle
        self.battery = battery if battery is not None else Battery(vehicle.battery)
        self.config = config if config is not None else AutopilotConfig()
        self.params = default_params(kind, vehicle)
        self.estimator = Estimator(self.config.estimator)
        self.controller = PositionController(vehicle)
        self._now_s = 0.0
        self._home = home_enu
        self._armed = False
        self._crashed = False
        self._mode = self.config.initial_mode or _BOOT_MODE[kind]
        self._landed = LandedState.ON_GROUND
        self._target = Target(TargetKind.OFF)
        self._state: RigidBodyState | None = None
        self._est = Estimate(home_enu[0], home_enu[1], home_enu[2], 0.0, 0.0, 0.0, 0.0, False)
        self._ground_s = 0.0
        self._air_s = 0.0
        self._battery_monitor = BatteryMonitor(_BATTERY_PERSIST_S[kind])
        self._statustext: deque[tuple[int, str]] = deque(maxlen=STATUSTEXT_RING_SIZE)
        self._statustext_next = 0  # sequence number of the next text said
        self._drain_cursor = 0
        self.event_log: deque[tuple[float, int, str]] = deque(maxlen=_EVENT_LOG_MAX)
        self._ranges: MultiRangerReading | None = None
        self._ranges_time_s = 0.0
        self._zrange: float | None = None
        self._lidar: RangeScan | None = None
        self._snapshot: VehicleSnapshot | None = None
        self._version = 0
        self._snap_key: tuple[float, int] = (-1.0, -1)

    @property
    def now_s(self) -> float:
        """The vehicle clock, s."""
        return self._now_s

    @property
    def mode(self) -> Mode:
        """The flight mode."""
        return self._mode

    @property
    def armed(self) -> bool:
        """Motors armed."""
        return self._armed

    @property
    def landed_state(self) -> LandedState:
        """Flight phase."""
        return self._landed

    @property
    def crashed(self) -> bool:
        """True after a crash."""
        return self._crashed

    def tick(self, now_s: float) -> None:
        """Advance the vehicle clock (called by the simulator every loop; cheap)."""
        if now_s > self._now_s:
            self._now_s = now_s

    def set_ranges(self, reading: MultiRangerReading | None, time_s: float) -> None:
        """Latest Multi-ranger reading from the simulator (vehicle time ``time_s``)."""
        self._ranges = reading
        self._ranges_time_s = time_s
        self._version += 1

    def set_zrange(self, zrange_m: float | None) -> None:
        """Latest downward range, m (None = out of range)."""
        self._zrange = zrange_m
        self._version += 1

    def set_lidar(self, scan: RangeScan | None) -> None:
        """Latest lidar scan (optional sensor)."""
        self._lidar = scan
        self._version += 1

    @property
    def statustext_cursor(self) -> int:
        """The cursor of "now": ``statustext_since`` with it returns only later texts."""
        return self._statustext_next

    def statustext_since(self, cursor: int) -> tuple[int, list[tuple[int, str]]]:
        """The (severity 0..7, text) messages said since ``cursor``, oldest first.

        Args:
            cursor: What the previous call returned; 0 (or anything older than the ring)
                means every text still in the ring. A consumer that fell more than
                ``STATUSTEXT_RING_SIZE`` texts behind misses the oldest ones.

        Returns:
            (the cursor to pass next time, the texts).
        """
        end = self._statustext_next
        first = end - len(self._statustext)
        start = max(cursor, first)
        if start >= end:
            return end, []
        return end, list(itertools.islice(self._statustext, start - first, None))

    def statustext_drain(self) -> list[tuple[int, str]]:
        """The messages said since the previous drain (one built-in ``statustext_since`` cursor)."""
        self._drain_cursor, out = self.statustext_since(self._drain_cursor)
        return out

    def _say(self, severity: int, text: str) -> None:
        self._statustext.append((severity, text))
        self._statustext_next += 1
        self.event_log.append((self._now_s, severity, text))
        self._version += 1

    def prearm_failures(self) -> tuple[str, ...]:
        """Why arming would be refused now (bare reasons, empty when it may arm)."""
        fails: list[str] = []
        if self._crashed:
            fails.append("vehicle crashed, reboot required")
        if self.kind is AutopilotKind.ARDUCOPTER and self.params.get("ARMING_CHECK") == 0:
            return tuple(fails)
        if not self.estimator.position_valid(self._now_s):
            fails.append("mocap/position not available")
        if self._battery_monitor.level == LEVEL_CRITICAL or self._battery_too_low_to_arm():
            fails.append("battery critical")
        st = self._state
        if st is not None:
            tilt = math.acos(max(-1.0, min(1.0, math.cos(st.roll) * math.cos(st.pitch))))
            if tilt > self.config.max_level_tilt_rad:
                fails.append("not level")
        return tuple(fails)

    def _battery_too_low_to_arm(self) -> bool:
        if self.kind is AutopilotKind.ARDUCOPTER:
            return self.battery.voltage_v < self.params.get_float("BATT_ARM_VOLT")
        if self.kind is AutopilotKind.PX4:
            return self.battery.soc < self.params.get_float("BAT_CRIT_THR")
        return self.battery.voltage_v < self.params.get_float("pm.criticalLowVoltage") * (
            self.vehicle.battery.cells
        )

    def snapshot(self) -> VehicleSnapshot:
        """Everything a server needs for telemetry (cached until something changes)."""
        key = (self._now_s, self._version + self.params.version)
        if self._snapshot is not None and key == self._snap_key:
            return self._snapshot
        est, st, b = self._est, self._state, self.battery
        rates = (st.p, st.q, st.r) if st is not None else (0.0, 0.0, 0.0)
        roll, pitch = (st.roll, st.pitch) if st is not None else (0.0, 0.0)
        fails = self.prearm_failures()
        snap = VehicleSnapshot(
            time_s=self._now_s,
            pose=Pose(est.x, est.y, est.z, wrap_angle(est.yaw), roll, pitch, self._now_s),
            twist=Twist(est.vx, est.vy, est.vz, rates[2], self._now_s),
            angular_rate_rad_s=rates,
            armed=self._armed,
            mode=self._mode,
            landed_state=self._landed,
            crashed=self._crashed,
            battery_voltage_v=b.voltage_v,
            battery_current_a=b.current_a,
            battery_remaining_pct=b.remaining_pct,
            battery_level=self._battery_monitor.level,
            ranges=self._ranges if self.config.has_multiranger else None,
            ranges_time_s=self._ranges_time_s,
            zrange_m=self._zrange if self.config.has_zranger else None,
            position_valid=self.estimator.position_valid(self._now_s),
            can_arm=not fails,
            prearm_failures=fails,
            home_enu=self._home,
            lidar_scan=self._lidar,
        )
        self._snapshot, self._snap_key = snap, key
        return snap

    def _update_battery_level(self, dt_s: float) -> tuple[str, str]:
        """Feed the monitor; return (old level, new level)."""
        old = self._battery_monitor.level
        b, p, k = self.battery, self.params, self.kind
        if k is AutopilotKind.ARDUCOPTER:
            low, crit = p.get_float("BATT_LOW_VOLT"), p.get_float("BATT_CRT_VOLT")
            new = self._battery_monitor.update(b.voltage_v, low, crit, dt_s)
        elif k is AutopilotKind.PX4:
            low, crit = p.get_float("BAT_LOW_THR"), p.get_float("BAT_CRIT_THR")
            new = self._battery_monitor.update(b.soc, low, crit, dt_s)
        else:
            cells = self.vehicle.battery.cells
            low = p.get_float("pm.lowVoltage") * cells
            crit = p.get_float("pm.criticalLowVoltage") * cells
            new = self._battery_monitor.update(b.voltage_v, low, crit, dt_s)
        return old, new

    def _update_landed(self, state: RigidBodyState, dt_s: float) -> bool:
        """Debounced ground contact; return True on a touchdown (airborne -> ground)."""
        if state.on_ground:
            self._ground_s += dt_s
            self._air_s = 0.0
        else:
            self._air_s += dt_s
            self._ground_s = 0.0
        debounce = self.config.landed_debounce_s
        if self._landed is not LandedState.ON_GROUND:
            if self._ground_s >= debounce and self._landed is not LandedState.TAKING_OFF:
                self._landed = LandedState.ON_GROUND
                return True
            if self._ground_s >= debounce + 2.0:  # a take-off that never left the ground
                self._landed = LandedState.ON_GROUND
            return False
        if self._armed and self._air_s >= 0.1 and self._est.z > 0.05:
            self._landed = LandedState.IN_AIR
        return False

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


_BOOT_MODE: dict[AutopilotKind, Mode] = {
    # Real ArduCopter boots in STABILIZE (mode 0; seen on ArduCopter 4.7 SITL), not GUIDED.
    AutopilotKind.ARDUCOPTER: Mode.STABILIZE,
    AutopilotKind.PX4: Mode.POSCTL,
    AutopilotKind.CRAZYFLIE: Mode.GUIDED,
}
_BATTERY_PERSIST_S: dict[AutopilotKind, float] = {
    AutopilotKind.ARDUCOPTER: 10.0,  # BATT_LOW_TIMER
    AutopilotKind.PX4: 2.0,
    AutopilotKind.CRAZYFLIE: 5.0,  # pm.c: PM_BAT_CRITICAL_LOW_TIMEOUT
}
