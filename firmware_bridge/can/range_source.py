"""``CanRangeSource``: a ``RangeSource`` reading DroneCAN rangefinders (python-can + dronecan).

URIs (after ``can:``): ``virtual:NAME`` (python-can's in-process virtual bus), ``serial:/dev/pts/N``
or ``slcan:/dev/pts/N`` (python-can's serial / SLCAN interfaces, e.g. over a socat pty pair to the
emulator in another process), ``socketcan:can0``.

Each ``uavcan.equipment.range_sensor.Measurement`` (DTID 1050) updates one beam by ``sensor_id``;
the published scan holds every horizontal beam heard within ``stale_s``, ordered by angle.
The source is a passive (anonymous) DroneCAN node: it only listens.

dronecan's own python-can driver does not work with python-can 4.6: it calls
``bus.flush_tx_buffer()`` after every send (``VirtualBus`` raises NotImplementedError) and
passes its receive timeout in milliseconds where python-can takes seconds (``spin(0.01)``
blocks 10 s). ``_BusDriver`` below is the adapter's own driver: timeouts in seconds, no flush.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import can
import dronecan
from dronecan.driver.common import AbstractDriver, CANFrame

from firmware_bridge.can import codec
from flightstack.core.types import RangeScan
from flightstack.transport.errors import ConnectFailed, UnsupportedLink

logger = logging.getLogger(__name__)

INTERFACES = ("virtual", "serial", "slcan", "socketcan")
_BUS_ERRORS = (can.CanError, OSError, ValueError)


def open_bus(target: str, bitrate: int = 1_000_000) -> Any:
    """Open the python-can bus named by ``interface:channel``.

    Raises:
        UnsupportedLink: Unknown interface or empty channel.
        ConnectFailed: python-can could not open it.
    """
    interface, _, channel = target.partition(":")
    if interface not in INTERFACES or not channel:
        raise UnsupportedLink(f"can:{target}: expected one of {INTERFACES} then :CHANNEL")
    try:
        if interface == "virtual":
            return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        if interface == "serial":
            return can.Bus(interface="serial", channel=channel, baudrate=115200, timeout=0.01)
        if interface == "slcan":
            return can.Bus(interface="slcan", channel=channel, bitrate=bitrate, sleep_after_open=0)
        return can.Bus(interface="socketcan", channel=channel)
    except (*_BUS_ERRORS, ImportError) as e:
        raise ConnectFailed(f"can:{target}: cannot open the bus: {e}") from e


class _BusDriver(AbstractDriver):  # type: ignore[misc]
    """dronecan driver over a python-can bus (seconds, no tx flush)."""

    def __init__(self, bus: Any) -> None:
        super().__init__()
        self._bus = bus
        self.errors = 0

    def send_frame(self, frame: CANFrame) -> None:
        msg = can.Message(
            arbitration_id=frame.id, is_extended_id=frame.extended, data=bytes(frame.data)
        )
        try:
            self._bus.send(msg, timeout=0.01)
        except _BUS_ERRORS:
            self.errors += 1
            return
        self._tx_hook(frame)

    def receive(self, timeout: float | None = None) -> CANFrame | None:
        wait = 0.0 if timeout is None else max(0.0, timeout)
        while True:
            try:
                msg = self._bus.recv(timeout=wait)
            except _BUS_ERRORS:
                self.errors += 1
                return None
            if msg is None:
                return None
            if msg.is_error_frame or msg.is_remote_frame or not msg.is_extended_id:
                wait = 0.0  # not DroneCAN: skip, without waiting again
                continue
            frame = CANFrame(msg.arbitration_id, bytearray(msg.data), True)
            self._rx_hook(frame)
            return frame

    def close(self) -> None:
        self._bus.shutdown()


class CanRangeSource:
    """Range beams from DroneCAN Measurement messages (see the module docstring).

    Args:
        target: ``interface:channel`` (after ``can:``).
        max_range_m: Range limit of the scan, m.
        stale_s: Beams older than this (host time) leave the scan, s.
        fallback_angles: FLU beam angle by ``sensor_id`` for sensors without an orientation.
        stamp_clock: Clock the scans are stamped with (e.g. a vehicle's ``clock.now_s``).
        start: Start the receive thread at once.
    """

    def __init__(
        self,
        target: str,
        *,
        max_range_m: float = 4.0,
        stale_s: float = 0.5,
        fallback_angles: Mapping[int, float] | None = None,
        stamp_clock: Callable[[], float] = time.monotonic,
        start: bool = True,
    ) -> None:
        self._driver = _BusDriver(open_bus(target))
        self._node = dronecan.node.Node(self._driver, node_id=None)
        self._node.add_handler(
            dronecan.uavcan.equipment.range_sensor.Measurement, self._on_measurement
        )
        self._max_range_m = max_range_m
        self._stale_s = stale_s
        self._fallback = dict(fallback_angles or {})
        self._stamp = stamp_clock
        self._lock = threading.Lock()
        self._beams: dict[int, codec.Beam] = {}
        self._stop = threading.Event()
        self.received = 0
        self.bad_transfers = 0
        self._thread = threading.Thread(target=self._run, name="can-ranges", daemon=True)
        if start:
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.spin_once(0.02)

    def spin_once(self, timeout_s: float) -> None:
        """Handle the frames that arrive within ``timeout_s`` (the thread calls this)."""
        try:
            self._node.spin(timeout_s)
        except (dronecan.UAVCANException, ValueError, IndexError, KeyError) as e:
            self.bad_transfers += 1
            logger.debug("can: bad transfer dropped: %s", e)

    def _on_measurement(self, event: Any) -> None:
        m = event.message
        orientation = m.beam_orientation_in_body_frame
        beam = codec.decode(
            int(m.sensor_id),
            [int(v) for v in orientation.fixed_axis_roll_pitch_yaw],
            bool(orientation.orientation_defined),
            int(m.reading_type),
            float(m.range),
            time.monotonic(),
            self._fallback,
        )
        with self._lock:
            self._beams[beam.sensor_id] = beam
            self.received += 1

    def latest(self) -> RangeScan | None:
        """The horizontal beams heard within ``stale_s``, as one body-frame scan."""
        now = time.monotonic()
        with self._lock:
            fresh = [
                b
                for b in self._beams.values()
                if b.angle_rad is not None and now - b.received_s <= self._stale_s
            ]
        if not fresh:
            return None
        beams = sorted((b.angle_rad, b.reading_m) for b in fresh if b.angle_rad is not None)
        return RangeScan.from_readings(
            [a for a, _ in beams], [r for _, r in beams], self._max_range_m,
            timestamp_s=self._stamp(),
        )  # fmt: skip

    def close(self) -> None:
        """Stop the thread and close the bus."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self._node.close()
