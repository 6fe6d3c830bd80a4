"""What the MAVLink bridge knows about the vehicle, updated from received messages.

``MavlinkState.handle`` runs on the link thread for every message from the target vehicle and
publishes typed snapshots into the shared ``TelemetryStore`` (timestamps on the ``LinkClock``,
from the vehicle's own ``time_boot_ms`` where the message has one). Callers read the derived
facts (mode, readiness, recent STATUSTEXTs) through its lock-protected accessors.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_bridge.mavlink import codec
from firmware_bridge.mavlink.codec import Flavour, M
from flightstack.core.types import RangeScan
from flightstack.transport.store import EventQueue, TelemetryStore
from flightstack.transport.timing import LinkClock
from flightstack.transport.vehicle import (
    BatteryLevel,
    BatteryState,
    FlightPhase,
    LinkEvent,
    LinkEventKind,
    VehicleState,
)

_UNKNOWN_U16 = 0xFFFF


@dataclass(frozen=True, slots=True)
class _Beam:
    angle_rad: float
    reading_m: float
    min_m: float
    max_m: float
    t_s: float


@dataclass(frozen=True, slots=True)
class StatusText:
    """One STATUSTEXT (chunks joined): severity 0..7, text, host receive time (monotonic s)."""

    severity: int
    text: str
    host_s: float


_CYCLE_GAP_S = 0.01
"""Beams of one DISTANCE_SENSOR cycle are sent within this of each other, s (vehicle time).

ArduPilot and the emulator stamp a cycle's beams with the same ``time_boot_ms``; rangefinders
stream at 25 Hz or less, so cycles are at least 40 ms apart."""


class MavlinkState:
    """Vehicle facts derived from its messages (written by the link thread only)."""

    def __init__(
        self, store: TelemetryStore, events: EventQueue, clock: LinkClock, beam_timeout_s: float
    ) -> None:
        self._store = store
        self._events = events
        self._clock = clock
        self._beam_timeout_s = beam_timeout_s
        self._lock = threading.Lock()
        self.target: tuple[int, int] | None = None
        self.flavour: Flavour | None = None
        self.autopilot_code = 0
        self.mode = ""
        self.armed = False
        self.heartbeat_host_s: float | None = None
        self.heartbeat_count = 0
        self._phase = FlightPhase.UNKNOWN
        self._has_landed_state = False
        self._attitude = (0.0, 0.0, 0.0)
        self._yawspeed = 0.0
        self.position_host_s: float | None = None
        self._beams: dict[int, _Beam] = {}
        self._cycle: set[int] = set()  # beam ids updated since the last published scan
        self._cycle_t_s = 0.0  # vehicle time of the cycle's first beam
        self._beams_learned = False  # a first cycle has ended: the beam set is known
        self.sensors: tuple[int, int] | None = None  # (present, health) of SYS_STATUS
        self.has_gps = False
        self.origin_confirmed = False
        self.ekf_flags: int | None = None
        self.home_amsl_m: float | None = None
        self._texts: collections.deque[StatusText] = collections.deque(maxlen=50)
        self._chunks: dict[int, list[str]] = {}

    @property
    def has_landed_state(self) -> bool:
        """Whether the vehicle reports its landed state (EXTENDED_SYS_STATE)."""
        return self._has_landed_state

    def handle(self, msg: Any) -> None:
        """Update from one message (the link thread filters foreign systems first)."""
        kind = msg.get_type()
        handler = _HANDLERS.get(kind)
        if handler is not None:
            with self._lock:
                handler(self, msg)

    def is_from_vehicle(self, msg: Any) -> bool:
        """True when ``msg`` comes from the target vehicle (or is its first HEARTBEAT)."""
        if self.target is None:
            return msg.get_type() == "HEARTBEAT" and codec.is_vehicle_heartbeat(
                int(msg.type), int(msg.autopilot)
            )
        return int(msg.get_srcSystem()) == self.target[0]

    def texts_since(self, host_s: float) -> list[StatusText]:
        """STATUSTEXTs received at or after host time ``host_s``."""
        with self._lock:
            return [t for t in self._texts if t.host_s >= host_s]

    def snapshot_mode(self) -> tuple[str, bool, float | None]:
        """(mode name, armed, host time of the last heartbeat)."""
        with self._lock:
            return self.mode, self.armed, self.heartbeat_host_s

    def waiting_for(self, position_timeout_s: float) -> list[str]:
        """What the vehicle still lacks to fly, in words (empty: ready)."""
        now = time.monotonic()
        with self._lock:
            missing: list[str] = []
            if self.heartbeat_host_s is None:
                return ["HEARTBEAT from the vehicle"]
            pos = self.position_host_s
            if pos is None or now - pos > position_timeout_s:
                missing.append("local position estimate (LOCAL_POSITION_NED)")
            if self.ekf_flags is not None and not codec.ekf_has_position(self.ekf_flags):
                missing.append("EKF horizontal position (EKF_STATUS_REPORT)")
            if self.sensors is not None:
                present, health = self.sensors
                if (
                    present & M.MAV_SYS_STATUS_PREARM_CHECK
                    and not health & M.MAV_SYS_STATUS_PREARM_CHECK
                ):
                    missing.append("pre-arm checks" + self._last_prearm_text())
            return missing

    def _last_prearm_text(self) -> str:
        for text in reversed(self._texts):
            if "prearm" in text.text.lower().replace("-", ""):
                return f" ({text.text})"
        return ""

    def _publish_state(self) -> None:
        phase = self._phase
        if not self._has_landed_state:
            phase = FlightPhase.IN_AIR if self.armed else FlightPhase.ON_GROUND
        can_arm = None
        if self.sensors is not None and self.sensors[0] & M.MAV_SYS_STATUS_PREARM_CHECK:
            can_arm = bool(self.sensors[1] & M.MAV_SYS_STATUS_PREARM_CHECK)
        self._store.set_state(
            VehicleState(self.armed, phase, self.mode, self._clock.now_s(), can_arm)
        )

    def _heartbeat(self, msg: Any) -> None:
        if not codec.is_vehicle_heartbeat(int(msg.type), int(msg.autopilot)):
            return
        if self.target is None:
            self.target = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        self.autopilot_code = int(msg.autopilot)
        self.flavour = codec.flavour_of(self.autopilot_code) or Flavour.PX4
        self.mode = codec.mode_name(self.flavour, int(msg.custom_mode))
        self.armed = bool(int(msg.base_mode) & M.MAV_MODE_FLAG_SAFETY_ARMED)
        self.heartbeat_host_s = time.monotonic()
        self.heartbeat_count += 1
        self._publish_state()

    def _attitude_msg(self, msg: Any) -> None:
        self._clock.stamp(msg.time_boot_ms / 1000.0)
        self._attitude = (float(msg.roll), float(msg.pitch), float(msg.yaw))
        self._yawspeed = float(msg.yawspeed)

    def _local_position(self, msg: Any) -> None:
        t = self._clock.stamp(msg.time_boot_ms / 1000.0)
        ned = (float(msg.x), float(msg.y), float(msg.z))
        self._store.set_pose(codec.pose_from_ned(ned, self._attitude, t))
        vel = (float(msg.vx), float(msg.vy), float(msg.vz))
        self._store.set_velocity(codec.twist_from_ned(vel, self._yawspeed, t))
        self.position_host_s = time.monotonic()

    def _distance_sensor(self, msg: Any) -> None:
        t = self._clock.stamp(msg.time_boot_ms / 1000.0)
        angle = codec.beam_angle_rad(int(msg.orientation))
        if angle is None:
            return
        reading = codec.beam_reading_m(
            int(msg.current_distance), int(msg.min_distance), int(msg.max_distance)
        )
        min_m, max_m = msg.min_distance / 100.0, msg.max_distance / 100.0
        beam_id = int(msg.id)
        # One DISTANCE_SENSOR is one beam; a scan is published once per cycle of them, not
        # after each: the mapper fuses every published scan, and one made after the first
        # beam of a cycle would carry the other beams from the cycle before. A cycle ends
        # when each live beam has reported, or (a beam lost) when the next one starts.
        if self._cycle and (beam_id in self._cycle or t - self._cycle_t_s > _CYCLE_GAP_S):
            self._beams_learned = True
            self._publish_scan(self._cycle_t_s)
        if not self._cycle:
            self._cycle_t_s = t
        self._beams[beam_id] = _Beam(angle, reading, min_m, max_m, t)
        self._cycle.add(beam_id)
        if self._cycle_complete(t):
            self._publish_scan(t)

    def _cycle_complete(self, t: float) -> bool:
        """Whether every beam heard within the beam timeout has reported in this cycle.

        Never before the first cycle has ended by a repeat or a gap: until then the beam
        set is still being learned (the first beam alone would look like a whole cycle).
        """
        if not self._beams_learned:
            return False
        live = {i for i, b in self._beams.items() if t - b.t_s <= self._beam_timeout_s}
        return live <= self._cycle

    def _publish_scan(self, t: float) -> None:
        self._cycle.clear()
        fresh = [b for b in self._beams.values() if t - b.t_s <= self._beam_timeout_s]
        if not fresh:
            return
        fresh.sort(key=lambda b: b.angle_rad)
        max_m = max(b.max_m for b in fresh)
        readings = [b.reading_m if b.reading_m <= b.max_m else np.inf for b in fresh]
        scan = RangeScan.from_readings(
            [b.angle_rad for b in fresh], readings, max_m, min(b.min_m for b in fresh), t
        )
        self._store.set_ranges(scan)

    def _sys_status(self, msg: Any) -> None:
        present = int(msg.onboard_control_sensors_present)
        health = int(msg.onboard_control_sensors_health)
        self.sensors = (present, health)
        volts = int(msg.voltage_battery)
        if volts != _UNKNOWN_U16:
            remaining = int(msg.battery_remaining)
            frac = remaining / 100.0 if 0 <= remaining <= 100 else None
            level = BatteryLevel.UNKNOWN
            if present & M.MAV_SYS_STATUS_SENSOR_BATTERY:
                healthy = health & M.MAV_SYS_STATUS_SENSOR_BATTERY
                level = BatteryLevel.OK if healthy else BatteryLevel.LOW
            if frac is not None and frac < 0.1:
                level = BatteryLevel.CRITICAL
            self._store.set_battery(BatteryState(volts / 1000.0, frac, level, self._clock.now_s()))
        self._publish_state()

    def _extended_sys_state(self, msg: Any) -> None:
        self._phase = codec.landed_phase(int(msg.landed_state))
        self._has_landed_state = self._phase is not FlightPhase.UNKNOWN
        self._publish_state()

    def _statustext(self, msg: Any) -> None:
        text = str(msg.text).rstrip("\x00")
        chunk_id = int(getattr(msg, "id", 0))
        if chunk_id:
            parts = self._chunks.setdefault(chunk_id, [])
            parts.append(text)
            if len(text) >= 50:
                return
            text = "".join(self._chunks.pop(chunk_id))
        severity = int(msg.severity)
        self._texts.append(StatusText(severity, text, time.monotonic()))
        self._events.push(
            LinkEvent(LinkEventKind.VEHICLE_MESSAGE, self._clock.now_s(), text, severity)
        )

    def _gps_raw(self, msg: Any) -> None:
        self.has_gps = int(msg.fix_type) >= 3

    def _origin(self, msg: Any) -> None:
        self.origin_confirmed = True

    def _ekf(self, msg: Any) -> None:
        self.ekf_flags = int(msg.flags)

    def _global_position(self, msg: Any) -> None:
        self._clock.stamp(msg.time_boot_ms / 1000.0)
        self.home_amsl_m = (int(msg.alt) - int(msg.relative_alt)) / 1000.0

    def _home(self, msg: Any) -> None:
        self.home_amsl_m = int(msg.altitude) / 1000.0


_HANDLERS = {
    "HEARTBEAT": MavlinkState._heartbeat,
    "ATTITUDE": MavlinkState._attitude_msg,
    "LOCAL_POSITION_NED": MavlinkState._local_position,
    "DISTANCE_SENSOR": MavlinkState._distance_sensor,
    "SYS_STATUS": MavlinkState._sys_status,
    "EXTENDED_SYS_STATE": MavlinkState._extended_sys_state,
    "STATUSTEXT": MavlinkState._statustext,
    "GPS_RAW_INT": MavlinkState._gps_raw,
    "GPS_GLOBAL_ORIGIN": MavlinkState._origin,
    "EKF_STATUS_REPORT": MavlinkState._ekf,
    "GLOBAL_POSITION_INT": MavlinkState._global_position,
    "HOME_POSITION": MavlinkState._home,
}
