"""A DroneCAN rangefinder node: the emulator's range beams on a CAN bus (python-can + dronecan).

Publishes ``uavcan.equipment.range_sensor.Measurement`` (DTID 1050) once per beam and reading,
with ``sensor_id`` 0 front, 1 left, 2 back, 3 right, 4 up, 5 down (the flow deck's zrange),
the beam's ``beam_orientation_in_body_frame`` (FRD body, pi/12 steps), LIDAR type, and
VALID_RANGE or TOO_FAR; plus ``uavcan.protocol.NodeStatus`` at 1 Hz with the vehicle-clock
uptime. A flight controller's DroneCAN rangefinder driver reads this directly (ArduPilot
``RNGFNDn_TYPE = 24``, ``RNGFNDn_ADDR`` = the sensor_id). ``GetNodeInfo`` is answered by
dronecan's node.

Channel specs (``interface:channel``): ``virtual:NAME`` (python-can's in-process bus),
``serial:/dev/pts/N`` or ``slcan:/dev/pts/N`` (across processes over a pty pair made with
``socat pty,raw,echo=0,link=A pty,raw,echo=0,link=B``, since a kernel without SocketCAN
cannot carry vcan), ``socketcan:can0``.

``PythonCanDriver`` adapts a python-can bus to dronecan's driver interface itself instead of
using dronecan's ``PythonCAN`` driver, which has two snags with python-can 4.6: it calls
``flush_tx_buffer`` after every send (``VirtualBus`` raises NotImplementedError) and hands
python-can its receive timeout in milliseconds where python-can expects seconds.

Robustness: frames dronecan cannot decode are counted as ``bad_frames``; any other exception
while serving one transfer (or publishing one message) is caught there, counted as
``handler_error`` (``telemetry_error``) and logged; a poll spins the node a bounded number of
times, so a handler that keeps failing cannot stall the loop.
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass
from typing import Any

import can
import dronecan
import numpy as np
from dronecan.driver.common import AbstractDriver, CANFrame

from flightstack.core.errors import ConfigError
from sim_hil.autopilot import Autopilot, VehicleSnapshot
from sim_hil.servers.common import FaultModel, HandlerErrors, count

INTERFACES = ("virtual", "serial", "slcan", "socketcan")
PI_12 = math.pi / 12.0
# (sensor_id, MultiRangerReading attribute, (roll, pitch, yaw) in pi/12 units, FRD body)
BEAMS: tuple[tuple[int, str, tuple[int, int, int]], ...] = (
    (0, "front_m", (0, 0, 0)),
    (1, "left_m", (0, 0, -6)),
    (2, "back_m", (0, 0, 12)),
    (3, "right_m", (0, 0, 6)),
    (4, "up_m", (0, 6, 0)),
)
DOWN_SENSOR_ID = 5
DOWN_ORIENTATION = (0, -6, 0)
_BUS_ERRORS = (can.CanError, OSError, ValueError)
MAX_FRAMES_PER_POLL = 1024
MAX_SPIN_ERRORS_PER_POLL = 64
_DECODE_ERRORS = (dronecan.UAVCANException, ValueError, IndexError, KeyError, struct.error)
logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CanNodeConfig:
    """The rangefinder node's identity and timing.

    Attributes:
        node_id: DroneCAN node id, 1..127.
        max_rate_hz: Upper bound on Measurement sets per second (one set per new reading).
        node_status_period_s: NodeStatus period, s (vehicle clock).
        field_of_view_rad: Beam field of view, rad (VL53L1x: 27 degrees).
        min_range_m: Readings below are TOO_CLOSE, m.
        max_range_m: Range reported with TOO_FAR, m.
        bitrate: CAN bitrate, bit/s (serial/slcan/socketcan).
    """

    node_id: int = 42
    max_rate_hz: float = 50.0
    node_status_period_s: float = 1.0
    field_of_view_rad: float = math.radians(27.0)
    min_range_m: float = 0.02
    max_range_m: float = 4.0
    bitrate: int = 1_000_000

    def __post_init__(self) -> None:
        """Validate the values."""
        if not 1 <= self.node_id <= 127:
            raise ConfigError("DroneCAN node_id must be in 1..127")
        if not 0.0 < self.max_rate_hz <= 1000.0 or not 0.0 < self.node_status_period_s <= 10.0:
            raise ConfigError("max_rate_hz must be in (0, 1000], node_status_period_s in (0, 10]")
        if not 0.0 <= self.min_range_m < self.max_range_m:
            raise ConfigError("need 0 <= min_range_m < max_range_m")


def parse_channel_spec(spec: str) -> tuple[str, str]:
    """Split ``interface:channel``.

    Raises:
        ConfigError: Unknown interface or empty channel.
    """
    interface, _, channel = spec.partition(":")
    if interface not in INTERFACES or not channel:
        raise ConfigError(f"CAN channel {spec!r}: need one of {INTERFACES} followed by :CHANNEL")
    return interface, channel


def open_bus(spec: str, bitrate: int = 1_000_000) -> can.BusABC:
    """Open the python-can bus a channel spec names (serial/slcan without their open delays)."""
    interface, channel = parse_channel_spec(spec)
    if interface == "virtual":
        return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    if interface == "serial":
        return can.Bus(interface="serial", channel=channel, baudrate=115200, timeout=0.01)
    if interface == "slcan":
        return can.Bus(interface="slcan", channel=channel, bitrate=bitrate, sleep_after_open=0.0)
    return can.Bus(interface="socketcan", channel=channel)


class PythonCanDriver(AbstractDriver):  # type: ignore[misc]
    """dronecan driver over an open python-can bus; timeouts in seconds, no tx flush.

    Args:
        bus: The python-can bus; closed by ``close``.
        stats: Counters for bus errors and dropped frames.
    """

    def __init__(self, bus: can.BusABC, stats: dict[str, int]) -> None:
        super().__init__()
        self._bus = bus
        self._stats = stats
        self.budget = MAX_FRAMES_PER_POLL

    def send_frame(self, frame: CANFrame) -> None:
        """Send one frame now (bounded by a 10 ms timeout)."""
        msg = can.Message(
            arbitration_id=frame.id, is_extended_id=frame.extended, data=bytes(frame.data)
        )
        try:
            self._bus.send(msg, timeout=0.01)
        except _BUS_ERRORS:
            count(self._stats, "bus_errors")
            return
        self._tx_hook(frame)

    def receive(self, timeout: float | None = None) -> CANFrame | None:
        """The next DroneCAN-shaped frame, or None when none is waiting or the budget is spent.

        Args:
            timeout: Seconds to wait for the first frame (None = do not wait).
        """
        wait = 0.0 if timeout is None else max(timeout, 0.0)
        while self.budget > 0:
            self.budget -= 1
            try:
                msg = self._bus.recv(timeout=wait)
            except _BUS_ERRORS:
                count(self._stats, "bus_errors")
                return None
            if msg is None:
                return None
            count(self._stats, "rx_frames")
            # dronecan stops draining at the first None, so foreign frames are skipped here.
            if msg.is_error_frame or msg.is_remote_frame or not msg.is_extended_id:
                count(self._stats, "ignored_frames")
                wait = 0.0
                continue
            frame = CANFrame(msg.arbitration_id, bytearray(msg.data), True)
            self._rx_hook(frame)
            return frame
        return None

    def close(self) -> None:
        """Shut the bus down."""
        self._bus.shutdown()


class CanRangeNode:
    """DroneCAN producer of the emulated vehicle's range beams.

    Args:
        autopilot: The emulated autopilot (its snapshot carries the ranges).
        channel_spec: ``virtual:NAME``, ``serial:/dev/pts/N``, ``slcan:/dev/pts/N`` or
            ``socketcan:IFACE``.
        rng: Source of randomness for link-fault decisions.
        faults: Optional link-fault model (drops whole measurement sets).
        config: Node id, rates and ranges.
    """

    def __init__(
        self,
        autopilot: Autopilot,
        channel_spec: str,
        rng: np.random.Generator,
        faults: FaultModel | None = None,
        *,
        config: CanNodeConfig | None = None,
    ) -> None:
        self._ap = autopilot
        self._cfg = config or CanNodeConfig()
        self._rng = rng
        self._faults = faults
        self._spec = channel_spec
        self.stats: dict[str, int] = {}
        self._driver = PythonCanDriver(open_bus(channel_spec, self._cfg.bitrate), self.stats)
        info = dronecan.uavcan.protocol.GetNodeInfo.Response()
        info.name = "org.forest.sim_rangefinder"
        # dronecan's own wall-clock NodeStatus timer is pushed out of the way: we publish
        # NodeStatus on the vehicle clock below.
        self._node = dronecan.node.Node(
            self._driver,
            node_id=self._cfg.node_id,
            node_status_interval=1e9,
            node_info=info,
            mode=dronecan.uavcan.protocol.NodeStatus().MODE_OPERATIONAL,
        )
        self._last_reading_s: float | None = None
        self._next_measure_s = 0.0
        self._next_status_s = 0.0
        self._errors = HandlerErrors(f"can {self.endpoint}", self.stats, logger)
        self._closed = False

    @property
    def endpoint(self) -> str:
        """What this node serves, e.g. ``dronecan:virtual:ch0#42``."""
        return f"dronecan:{self._spec}#{self._cfg.node_id}"

    def poll(self, now_s: float) -> None:
        """Serve requests on the bus, publish new readings and NodeStatus (vehicle clock)."""
        if self._closed:
            return
        self._serve_bus()
        status_due = now_s >= self._next_status_s
        if not status_due and now_s < self._next_measure_s:
            return
        snap = self._ap.snapshot()
        if status_due:
            self._next_status_s = now_s + self._cfg.node_status_period_s
            self._broadcast(self._node_status(snap))
        if now_s < self._next_measure_s:
            return
        # Look for a new reading at most max_rate_hz times a second.
        self._next_measure_s = now_s + 1.0 / self._cfg.max_rate_hz
        if snap.ranges_time_s != self._last_reading_s:
            self._last_reading_s = snap.ranges_time_s
            if self._faults is not None and self._faults.drop(self._rng):
                count(self.stats, "fault_drop_tx")
                return
            self._publish_measurements(snap)

    def _publish_measurements(self, snap: VehicleSnapshot) -> None:
        try:
            msgs = self.measurements(snap)
        except Exception as e:  # noqa: BLE001 - the per-message boundary: count, log, go on
            self._errors.report("telemetry_error", "Measurement", e)
            return
        for msg in msgs:
            self._broadcast(msg)

    def _serve_bus(self) -> None:
        """Handle what arrived (GetNodeInfo requests...), at most ``MAX_FRAMES_PER_POLL`` frames.

        dronecan raises on a transfer of an unknown type and stops; count it and go on, at most
        ``MAX_SPIN_ERRORS_PER_POLL`` times a poll.
        """
        self._driver.budget = MAX_FRAMES_PER_POLL
        for _ in range(MAX_SPIN_ERRORS_PER_POLL):
            if self._driver.budget <= 0:
                return
            try:
                self._node.spin(0)
            except _DECODE_ERRORS:
                count(self.stats, "bad_frames")
                continue
            except Exception as e:  # noqa: BLE001 - the per-message boundary: count, log, go on
                self._errors.report("handler_error", "dronecan transfer", e)
                continue
            return

    def _broadcast(self, msg: Any) -> None:
        try:
            self._node.broadcast(msg)
        except (dronecan.UAVCANException, *_BUS_ERRORS):
            count(self.stats, "bus_errors")
            return
        except Exception as e:  # noqa: BLE001 - the per-message boundary: count, log, go on
            self._errors.report("telemetry_error", type(msg).__name__, e)
            return
        count(self.stats, "tx_transfers")

    def _node_status(self, snap: VehicleSnapshot) -> Any:
        status = dronecan.uavcan.protocol.NodeStatus()
        status.uptime_sec = int(max(snap.time_s, 0.0))
        status.health = status.HEALTH_OK if snap.ranges is not None else status.HEALTH_WARNING
        status.mode = status.MODE_OPERATIONAL
        return status

    def _measurement(
        self,
        snap: VehicleSnapshot,
        sensor_id: int,
        rpy: tuple[int, int, int],
        value_m: float | None,
    ) -> Any:
        msg = dronecan.uavcan.equipment.range_sensor.Measurement()
        msg.timestamp.usec = int(max(snap.ranges_time_s, 0.0) * 1e6)
        msg.sensor_id = sensor_id
        msg.beam_orientation_in_body_frame.orientation_defined = True
        msg.beam_orientation_in_body_frame.fixed_axis_roll_pitch_yaw = list(rpy)
        msg.field_of_view = self._cfg.field_of_view_rad
        msg.sensor_type = msg.SENSOR_TYPE_LIDAR
        if value_m is None or not math.isfinite(value_m) or value_m >= self._cfg.max_range_m:
            msg.reading_type, msg.range = msg.READING_TYPE_TOO_FAR, self._cfg.max_range_m
        elif value_m < self._cfg.min_range_m:
            msg.reading_type, msg.range = msg.READING_TYPE_TOO_CLOSE, self._cfg.min_range_m
        else:
            msg.reading_type, msg.range = msg.READING_TYPE_VALID_RANGE, value_m
        return msg

    def measurements(self, snap: VehicleSnapshot) -> list[Any]:
        """One Measurement per beam (and the downward one when there is a zrange)."""
        out = []
        if snap.ranges is not None:
            for sensor_id, attr, rpy in BEAMS:
                out.append(self._measurement(snap, sensor_id, rpy, getattr(snap.ranges, attr)))
        if snap.zrange_m is not None:
            out.append(self._measurement(snap, DOWN_SENSOR_ID, DOWN_ORIENTATION, snap.zrange_m))
        return out

    def close(self) -> None:
        """Close the node and its bus; later polls do nothing."""
        if not self._closed:
            self._closed = True
            self._node.close()
