"""State under ``sim_hil.autopilot``: clock, pre-arm checks, snapshot, landing, battery level.

``AutopilotCore`` is the base of ``AutopilotLoop`` (``autopilot_loop.py``: the control step
and target tracking) and ``Autopilot`` (``autopilot.py``: the command API). It holds the
state every firmware shares: the vehicle clock, the firmware's parameter table
(``default_params``), the estimator and position controller, the latest sensor readings,
the pre-arm checks, the cached ``VehicleSnapshot``, the landed-state detector, the battery
level monitor and the STATUSTEXT ring. The types (``AutopilotKind``, ``Mode``,
``LandedState``, ``VehicleSnapshot``, ``AutopilotConfig``, ``Target``, ``SEV_*``) live in
``autopilot_types.py`` and are re-exported here.

STATUSTEXT ring: every text the autopilot says gets the next sequence number and stays in a
ring of the last ``STATUSTEXT_RING_SIZE``. Each consumer (one per MAVLink endpoint) keeps its
own cursor and calls ``statustext_since(cursor)``, so several endpoints each get every text;
``statustext_drain`` is the same with one built-in cursor (tests, single consumers).
"""

from __future__ import annotations

import itertools
import math
from collections import deque

from flightstack.core.frames import wrap_angle
from flightstack.core.types import Pose, RangeScan, Twist
from sim_hil.autopilot_types import (
    SEV_CRITICAL,
    SEV_ERROR,
    SEV_INFO,
    SEV_NOTICE,
    SEV_WARNING,
    AutopilotConfig,
    AutopilotKind,
    LandedState,
    Mode,
    Target,
    TargetKind,
    VehicleSnapshot,
)
from sim_hil.battery import LEVEL_CRITICAL, Battery, BatteryMonitor
from sim_hil.dynamics import RigidBodyState
from sim_hil.estimator import Estimate, Estimator
from sim_hil.flight_control import PositionController
from sim_hil.onboard_app import LINK_WATCHDOG, LinkWatchdog, link_watchdog_params
from sim_hil.params import ParamSpec, ParamStore, arducopter_params, crazyflie_params, px4_params
from sim_hil.sensors import MultiRangerReading
from sim_hil.vehicle_params import VehicleParams

STATUSTEXT_RING_SIZE = 200
_EVENT_LOG_MAX = 5000


def default_params(
    kind: AutopilotKind, vehicle: VehicleParams, apps: tuple[str, ...] = ()
) -> ParamStore:
    """The parameter table of ``kind``, battery thresholds scaled to the vehicle's pack.

    ``apps``: onboard apps flashed on a Crazyflie; each adds its parameter group.
    """
    tables: dict[AutopilotKind, list[ParamSpec]] = {
        AutopilotKind.ARDUCOPTER: arducopter_params(),
        AutopilotKind.PX4: px4_params(),
        AutopilotKind.CRAZYFLIE: crazyflie_params(),
    }
    specs = tables[kind]
    if kind is AutopilotKind.CRAZYFLIE and LINK_WATCHDOG in apps:
        specs = [*specs, *link_watchdog_params()]
    store = ParamStore(specs)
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
        self.params = default_params(kind, vehicle, self.config.onboard_apps)
        self.link_watchdog = LinkWatchdog()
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

__all__ = [
    "SEV_CRITICAL",
    "SEV_ERROR",
    "SEV_INFO",
    "SEV_NOTICE",
    "SEV_WARNING",
    "STATUSTEXT_RING_SIZE",
    "AutopilotConfig",
    "AutopilotCore",
    "AutopilotKind",
    "LandedState",
    "Mode",
    "Target",
    "TargetKind",
    "VehicleSnapshot",
    "default_params",
]
