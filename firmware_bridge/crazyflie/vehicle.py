"""``CrazyflieVehicle``: the ``Vehicle`` interface over a Crazyflie (cflib, CRTP).

URIs (``flightstack.app.wiring`` strips the ``crazyflie:`` scheme), handed verbatim to cflib:
``crazyflie:radio://0/80/2M/E7E7E7E7E7`` (Crazyradio), ``crazyflie:usb://0``,
``crazyflie:udp://HOST:PORT`` (SITL / the emulator).

``connect()`` opens the link with ``Crazyflie.open_link`` and an ``Event`` with a timeout
(``SyncCrazyflie.open_link`` would wait forever), waits until cflib has every parameter, reads the
deck params and starts log blocks packed within the 26-byte limit: pose at 50 Hz, ranges + battery +
supervisor state at 10 Hz. cflib calls back on its own thread; the bridge publishes latest values
and adds one supervision thread (20 Hz) that turns silence into a LOST event. Take-off and landing
use the high-level commander; flight uses streamed position setpoints (``offboard.send``). On stock
firmware the setpoint watchdog (level after 500 ms, stop after 2 s) is all that meets a lost link,
and the vehicle falls; with the project's onboard app (``onboard_app/``, params ``linkwd.*``)
flashed, ``connect`` enables it, and a lost stream hovers on the high-level commander and a link
down for ``linkwd.landMs`` lands. Arming goes through the supervisor after the deck and battery
checks. Mocap goes out as extpose (position + quaternion) or extpos.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import re
import threading
import time
from types import TracebackType
from typing import Any

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort

from firmware_bridge.crazyflie import codec
from firmware_bridge.crazyflie.actions import CrazyflieActions, CrazyflieMocap, CrazyflieOffboard
from firmware_bridge.crazyflie.config import CrazyflieConfig
from flightstack.core.errors import InvalidInput, LinkTimeout
from flightstack.transport.errors import (
    ConnectFailed,
    LinkLost,
    NotConnected,
    NotReady,
    UnsupportedLink,
)
from flightstack.transport.store import EventQueue, TelemetryStore
from flightstack.transport.timing import LinkClock
from flightstack.transport.vehicle import (
    LinkEvent,
    LinkEventKind,
    LinkState,
    LinkStatus,
    Readiness,
    VehicleInfo,
)

logger = logging.getLogger(__name__)

_URI = re.compile(r"^(radio|usb|tcp|serial|prrt)://\S+$|^udp://[^\s:/]+:\d{1,5}$")
_SUPERVISOR_INFO_REPLY = 0x8C
_ARM_REPLY = 0x81


class CrazyflieVehicle:
    """A Crazyflie over cflib (see the module docstring).

    Args:
        target: The cflib URI (after ``crazyflie:``).
        config: Bridge configuration.
        **overrides: ``CrazyflieConfig`` fields to override.
    """

    def __init__(
        self, target: str, *, config: CrazyflieConfig | None = None, **overrides: Any
    ) -> None:
        if not _URI.match(target):
            raise UnsupportedLink(
                f"crazyflie:{target}: expected radio://0/80/2M/E7E7E7E7E7, usb://0 or "
                "udp://HOST:PORT"
            )
        cfg = config or CrazyflieConfig()
        try:
            self.config = dataclasses.replace(cfg, **overrides) if overrides else cfg
        except TypeError as e:
            raise UnsupportedLink(f"crazyflie: unknown option in {sorted(overrides)}: {e}") from e
        self.uri = target
        self._clock = LinkClock()
        self.store = TelemetryStore()
        self.events = EventQueue()
        self.cf: Any = None
        self._lock = threading.Lock()
        self._setup_done = threading.Event()
        self._failure: str | None = None
        self.lost_detail: str | None = None
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        self._ticks = codec.TickUnwrapper()
        self._last_log_host: float | None = None
        self.supervisor_bits: int | None = None
        self.position_tracked = True
        """False while the Kalman variance says the estimate is dead reckoning."""
        self.arm_reply = threading.Event()
        self.arm_result = (False, False)
        self.decks: dict[str, int | None] = {}
        self.link_watchdog = False
        self._quality: float | None = None
        self._console: collections.deque[str] = collections.deque(maxlen=20)
        self._log_configs: list[Any] = []
        self._logged: set[str] = set()
        self.protocol_version = -1
        self.link = _CfLink(self)
        self.action = CrazyflieActions(self)
        self.offboard = CrazyflieOffboard(self)
        self.mocap = CrazyflieMocap(self)

    @property
    def telemetry(self) -> TelemetryStore:
        """Latest-value telemetry (ENU, timestamps on ``clock``)."""
        return self.store

    @property
    def clock(self) -> LinkClock:
        """Vehicle time from the log-data ticks."""
        return self._clock

    @property
    def connected(self) -> bool:
        """True after a successful ``connect()`` and before ``close()``."""
        return self.cf is not None and self._setup_done.is_set() and self._failure is None

    @property
    def info(self) -> VehicleInfo:
        """What is connected."""
        has_ranges = None
        if self._logged:
            has_ranges = "range.front" in self._logged and self.decks.get("bcMultiranger") != 0
        return VehicleInfo(
            "crazyflie",
            "crazyflie",
            f"crazyflie:{self.uri}",
            has_rangefinders=has_ranges,
            setpoint_min_rate_hz=20.0,
            description=(
                f"CRTP protocol {self.protocol_version}, decks {self.decks}, "
                f"link watchdog {'on' if self.link_watchdog else 'off (stock firmware)'}"
            ),
        )

    def connect(self, timeout_s: float = 10.0) -> None:
        """Open the link, wait for the TOCs and params, start the log blocks.

        Raises:
            ConnectFailed: cflib could not open the link (no dongle, bad URI, port closed).
            LinkTimeout: The Crazyflie did not finish connecting within ``timeout_s``.
        """
        start = time.monotonic()
        if not cflib.crtp.CLASSES:  # cflib keeps its driver list in a module global
            cflib.crtp.init_drivers()
        self.cf = cf = Crazyflie(rw_cache=self.config.cache_dir)
        bound_latency_stop(cf)
        cf.fully_connected.add_callback(lambda uri: self._setup_done.set())
        cf.connection_failed.add_callback(self._on_failed)
        cf.connection_lost.add_callback(self._on_lost)
        cf.add_port_callback(CRTPPort.SUPERVISOR, self._on_supervisor)
        cf.link_statistics.link_quality_updated.add_callback(self._on_quality)
        cf.console.receivedChar.add_callback(self._on_console)
        cf.open_link(self.uri)
        if not self._setup_done.wait(timeout_s) or self._failure is not None:
            reason = self._failure
            self.close()
            if reason is not None:
                raise ConnectFailed(f"crazyflie:{self.uri}: {reason.splitlines()[0]}")
            raise LinkTimeout(
                f"crazyflie:{self.uri}: no complete connection within {timeout_s:.1f} s "
                "(is the Crazyflie on and in range, or the emulator running?)"
            )
        self.protocol_version = int(cf.platform.get_protocol_version())
        self._read_decks()
        self._enable_link_watchdog()
        self._start_logs()
        if not self._wait_first_log(max(0.5, timeout_s - (time.monotonic() - start))):
            self.close()
            raise LinkTimeout(f"crazyflie:{self.uri}: connected, but no log data arrived")
        self._thread = threading.Thread(target=self._supervise, name="crazyflie", daemon=True)
        self._thread.start()
        self.events.push(LinkEvent(LinkEventKind.CONNECTED, self._clock.now_s(), self.uri))

    def _enable_link_watchdog(self) -> None:
        """Turn the onboard link-watchdog app on (``linkwd.enable``), or say it is missing."""
        self.link_watchdog = False
        if not self.config.link_watchdog:
            return
        if self.cf.param.toc.get_element_by_complete_name("linkwd.enable") is None:
            logger.warning(
                "crazyflie:%s: no linkwd.enable parameter: stock firmware, so a lost link or a "
                "killed flight stack stops the motors after 2 s (flash "
                "firmware_bridge/crazyflie/onboard_app to hover and land instead)",
                self.uri,
            )
            return
        self.cf.param.set_value("linkwd.enable", "1")
        self.link_watchdog = True
        logger.info("crazyflie:%s: onboard link watchdog enabled", self.uri)

    def _read_decks(self) -> None:
        toc = self.cf.param.toc
        for deck in self.config.required_decks:
            element = toc.get_element_by_complete_name(f"deck.{deck}")
            self.decks[deck] = (
                None if element is None else int(self.cf.param.get_value(f"deck.{deck}"))
            )

    def _start_logs(self) -> None:
        toc = self.cf.log.toc
        wanted = [*codec.POSE_VARS, *codec.TRACKING_VARS]
        if self.decks.get("bcMultiranger", 1) != 0:
            wanted += list(codec.RANGE_VARS)
        wanted += list(codec.STATUS_VARS)
        present = [(n, f) for n, f in wanted if toc.get_element_by_complete_name(n) is not None]
        self._logged = {n for n, _ in present}
        pose_names = {n for n, _ in (*codec.POSE_VARS, *codec.TRACKING_VARS)}
        fast = [v for v in present if v[0] in pose_names]
        slow = [v for v in present if v[0] not in pose_names]
        for period, group in (
            (self.config.pose_period_ms, fast),
            (self.config.status_period_ms, slow),
        ):
            for i, block in enumerate(codec.pack_blocks(group)):
                conf = LogConfig(name=f"fs{period}_{i}", period_in_ms=period)
                for name, fetch in block:
                    conf.add_variable(name, fetch)
                self.cf.log.add_config(conf)
                conf.data_received_cb.add_callback(self._on_log)
                conf.start()
                self._log_configs.append(conf)

    def _wait_first_log(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.store.pose() is not None:
                return True
            time.sleep(0.01)
        return False

    def _on_log(self, timestamp: int, data: dict[str, float], conf: Any) -> None:
        t = self._clock.stamp(self._ticks.seconds(int(timestamp)))
        self._last_log_host = time.monotonic()
        try:
            self._publish(data, t)
        except (InvalidInput, KeyError) as e:
            logger.warning("crazyflie: bad log data dropped: %s", e)

    def _publish(self, data: dict[str, float], t: float) -> None:
        cfg = self.config
        tracked = codec.position_tracked(data, cfg.max_position_var_m2)
        if tracked is not None and tracked != self.position_tracked:
            logger.warning("crazyflie: position estimate %s", "back" if tracked else "lost")
            self.position_tracked = tracked
        if "stateEstimate.x" in data:
            if self.position_tracked:  # a dead-reckoned estimate is no position fix
                self.store.set_pose(codec.pose_from_log(data, t))
            self.store.set_velocity(codec.twist_from_log(data, t))
        if "range.front" in data:
            scan = codec.scan_from_log(data, t, cfg.range_max_m)
            if scan is not None:
                self.store.set_ranges(scan)
        battery = codec.battery_from_log(data, t, cfg.low_voltage_v, cfg.critical_voltage_v)
        if battery is not None:
            self.store.set_battery(battery)
        if "supervisor.info" in data:
            self._set_supervisor(int(data["supervisor.info"]))

    def _set_supervisor(self, bits: int) -> None:
        self.supervisor_bits = bits
        sup = codec.Supervisor(bits)
        self.store.set_state(sup.state(self.offboard.is_active, self._clock.now_s()))

    def _on_supervisor(self, pk: Any) -> None:
        data = bytes(pk.data)
        if not data:
            return
        if data[0] == _SUPERVISOR_INFO_REPLY and len(data) >= 3:
            self._set_supervisor(int.from_bytes(data[1:3], "little"))
        elif data[0] == _ARM_REPLY and len(data) >= 3:
            self.arm_result = (bool(data[1]), bool(data[2]))
            if self.supervisor_bits is not None:  # the reply is newer than the last log block
                armed_bit = 1 << codec.BIT_ARMED
                bits = (
                    self.supervisor_bits | armed_bit
                    if data[2]
                    else self.supervisor_bits & ~armed_bit
                )
                self._set_supervisor(bits)
            self.arm_reply.set()

    def _on_failed(self, uri: str, message: str) -> None:
        self._failure = str(message) or "connection failed"
        self._setup_done.set()

    def _on_lost(self, uri: str, message: str) -> None:
        self._mark_lost(f"cflib: {str(message).splitlines()[0] if message else 'connection lost'}")

    def _mark_lost(self, detail: str) -> None:
        if self.lost_detail is None:
            logger.warning("crazyflie:%s: link lost: %s", self.uri, detail)
            self.events.push(LinkEvent(LinkEventKind.LOST, self._clock.now_s(), detail, 2))
        self.lost_detail = detail

    def _on_quality(self, percent: float) -> None:
        quality = max(0.0, min(1.0, float(percent) / 100.0))
        before, self._quality = self._quality, quality
        now = self._clock.now_s()
        if quality < self.config.quality_low and (
            before is None or before >= self.config.quality_low
        ):
            self.events.push(
                LinkEvent(LinkEventKind.QUALITY_LOW, now, f"radio link {quality:.0%}", 4)
            )
        elif (
            quality >= self.config.quality_ok
            and before is not None
            and before < self.config.quality_low
        ):
            self.events.push(
                LinkEvent(LinkEventKind.QUALITY_RESTORED, now, f"radio link {quality:.0%}")
            )

    def _on_console(self, text: str) -> None:
        line = str(text).strip()
        if line:
            self._console.append(line)
            self.events.push(LinkEvent(LinkEventKind.VEHICLE_MESSAGE, self._clock.now_s(), line))

    def console_tail(self) -> list[str]:
        """The latest console lines from the Crazyflie."""
        return list(self._console)

    def _supervise(self) -> None:
        """Bridge thread: link silence -> LOST / restored, supervisor polling if not logged."""
        while not self._closed.wait(0.05):
            last = self._last_log_host
            if last is None:
                continue
            silent_host = time.monotonic() - last
            silent_vehicle = silent_host * self._clock.rate
            cfg = self.config
            if silent_vehicle > cfg.link_timeout_s and silent_host > cfg.min_silence_host_s:
                self._mark_lost(f"no log data for {silent_vehicle:.2f} s")
            elif (
                self.lost_detail is not None
                and silent_host < 0.2
                and self.lost_detail.startswith("no log")
            ):
                self.lost_detail = None
                self.events.push(
                    LinkEvent(LinkEventKind.RECONNECTED, self._clock.now_s(), "log data again")
                )
            if "supervisor.info" not in self._logged:
                self.send_raw(CRTPPort.SUPERVISOR, 0, bytes([0x0C]))

    def send_raw(self, port: int, channel: int, payload: bytes) -> None:
        """Send one raw CRTP packet (no reply tracking)."""
        cf = self.cf
        if cf is None or cf.link is None:
            return
        pk = CRTPPacket()
        pk.set_header(port, channel)
        pk.data = payload
        cf.send_packet(pk)

    def require_link(self, command: str) -> Any:
        """The cflib ``Crazyflie`` if commands can reach it now, else raise."""
        if not self.connected:
            raise NotConnected(f"{command}: crazyflie:{self.uri} not connected (call connect())")
        if self.lost_detail is not None:
            raise LinkLost(f"{command}: link lost ({self.lost_detail})")
        return self.cf

    def link_status(self) -> LinkStatus:
        """Link status on the vehicle clock."""
        now = self._clock.now_s()
        last = self._last_log_host
        last_rx = None if last is None else now - (time.monotonic() - last) * self._clock.rate
        if self._closed.is_set():
            return LinkStatus(LinkState.CLOSED, self._quality, last_rx, "closed", now)
        if self.lost_detail is not None:
            return LinkStatus(LinkState.LOST, self._quality, last_rx, self.lost_detail, now)
        if not self.connected:
            return LinkStatus(LinkState.CONNECTING, None, last_rx, "", now)
        low = self._quality is not None and self._quality < self.config.quality_low
        state = LinkState.DEGRADED if low else LinkState.CONNECTED
        return LinkStatus(state, self._quality, last_rx, "", now)

    def close(self) -> None:
        """Stop the log blocks and the supervision thread, close the link (bounded)."""
        self._closed.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        cf, self.cf = self.cf, None
        if cf is not None:
            cf.close_link()

    def __enter__(self) -> CrazyflieVehicle:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


LATENCY_STOP_JOIN_S = 0.5
"""How long a disconnect waits for cflib's latency ping thread to end, s."""


def bound_latency_stop(cf: Any, timeout_s: float = LATENCY_STOP_JOIN_S) -> None:
    """Make ``cf``'s latency pinger stop without an unbounded join.

    cflib stops its link statistics on ``disconnected``, and ``Latency.stop`` joins the ping
    thread with no timeout. The UDP driver (SITL) reports a dead link from inside
    ``send_packet``, so the disconnect runs in the sending thread while it holds the
    Crazyflie's send lock, and the ping thread may be waiting for that very lock: both wait
    forever (``tests/contract/test_contract_faults.py``, link lost mid-flight over CRTP, hung
    one run in 8). Here the stop sets the ping thread's stop event and waits ``timeout_s`` at
    most; the ping thread ends by itself once the send lock is free. Only this instance is
    changed, and only if it has the attributes this relies on (else cflib's own stop stays).
    """
    latency = getattr(getattr(cf, "link_statistics", None), "latency", None)
    event = getattr(latency, "_stop_event", None)
    if latency is None or not isinstance(event, threading.Event):
        return

    def stop() -> None:
        event.set()
        thread = getattr(latency, "_ping_thread_instance", None)
        if isinstance(thread, threading.Thread) and thread is not threading.current_thread():
            thread.join(timeout_s)

    latency.stop = stop


class _CfLink:
    def __init__(self, vehicle: CrazyflieVehicle) -> None:
        self._v = vehicle

    def status(self) -> LinkStatus:
        return self._v.link_status()

    def readiness(self) -> Readiness:
        return Readiness(
            not (missing := self._v.action.blockers()), tuple(missing), self._v.clock.now_s()
        )

    def wait_ready(self, timeout_s: float) -> None:
        start = time.monotonic()
        while not (ready := self.readiness()).ready:
            self._v.require_link("wait_ready()")
            if time.monotonic() - start > timeout_s:
                missing = ", ".join(ready.waiting_for)
                raise NotReady(
                    f"Crazyflie not ready after {timeout_s:.1f} s: waiting for {missing}"
                )
            time.sleep(0.05)

    def poll_events(self) -> list[LinkEvent]:
        return self._v.events.drain()
