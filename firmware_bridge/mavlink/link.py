"""The MAVLink bridge's I/O thread: receive, heartbeat, link supervision, commands.

Inbound packets that are dropped are counted by kind in ``rx_stats()`` (signing refusals:
``unsigned``, ``bad_signature``, ``replayed``; ``bad_data``; ``not_from_vehicle``).

The thread only does I/O: it drains the connection, hands every message from the target
vehicle to ``MavlinkState``, sends our HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) once a second,
declares the link LOST when the vehicle's HEARTBEAT stops, re-opens dropped TCP/serial links,
and measures packet loss from MAVLink sequence numbers. It never sends setpoints: those go out
from the caller's thread, one per ``offboard.send()``.

Commands (COMMAND_LONG) are sent from the caller's thread and retransmitted with an incremented
``confirmation`` until their COMMAND_ACK arrives or the timeout passes (the MAVLink command
protocol); the ACK is matched by command id.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from firmware_bridge.mavlink import codec, signing
from firmware_bridge.mavlink.codec import M
from firmware_bridge.mavlink.config import MavlinkConfig
from firmware_bridge.mavlink.connection import Endpoint, open_connection, peer_closed
from firmware_bridge.mavlink.failsafe import heartbeat_period_host_s
from firmware_bridge.mavlink.signing import KIND_BY_REASON
from firmware_bridge.mavlink.state import MavlinkState, StatusText
from flightstack.core.errors import LinkTimeout
from flightstack.transport.errors import ConnectFailed, LinkLost, NotConnected
from flightstack.transport.store import EventQueue
from flightstack.transport.timing import LinkClock
from flightstack.transport.vehicle import LinkEvent, LinkEventKind, LinkState, LinkStatus

logger = logging.getLogger(__name__)

_MAX_DRAIN = 200


@dataclass
class _AckWaiter:
    event: threading.Event = field(default_factory=threading.Event)
    result: int = -1


@dataclass(frozen=True)
class Ack:
    """A command's outcome: MAV_RESULT and the STATUSTEXTs received while it was pending."""

    result: int
    texts: tuple[StatusText, ...]
    sends: int = 1  # COMMAND_LONGs sent: more than one when the ACK was slow or lost

    @property
    def accepted(self) -> bool:
        """True for MAV_RESULT_ACCEPTED."""
        return self.result == int(M.MAV_RESULT_ACCEPTED)


class MavlinkLink:
    """Owns the pymavlink connection and the I/O thread."""

    def __init__(
        self,
        endpoint: Endpoint,
        config: MavlinkConfig,
        signing_key: bytes | None,
        state: MavlinkState,
        clock: LinkClock,
        events: EventQueue,
    ) -> None:
        self._endpoint = endpoint
        self._cfg = config
        self._key = signing_key
        self._state = state
        self._clock = clock
        self._events = events
        self._conn: Any = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._first_heartbeat = threading.Event()
        self._acks: dict[int, _AckWaiter] = {}
        self._lost_detail: str | None = None
        self._closed = False
        self._next_heartbeat_s = 0.0
        self._reopen_at_s = 0.0
        self._quality: float | None = None
        self._quality_mark = (0.0, 0, 0)
        self.on_reconnect: Callable[[], None] | None = None
        self.rejected: Counter[str] = Counter()
        self.periodic: list[Callable[[], None]] = []
        self.boot_host_s = time.monotonic()

    def open(self, timeout_s: float) -> None:
        """Open the connection and start the I/O thread.

        Raises:
            ConnectFailed: The port cannot be opened.
        """
        conn = self._open(timeout_s)
        with self._lock:
            self._conn = conn
        self._thread = threading.Thread(target=self._run, name="mavlink-link", daemon=True)
        self._thread.start()

    def _open(self, timeout_s: float) -> Any:
        cfg = self._cfg
        return open_connection(
            self._endpoint,
            cfg.system_id,
            cfg.component_id,
            timeout_s,
            self._key,
            cfg.signing_link_id,
        )

    def close(self) -> None:
        """Stop the thread (bounded wait) and close the connection."""
        self._closed = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            if self._conn is not None:
                self._conn.close()
            self._conn = None

    def wait_heartbeat(self, timeout_s: float) -> bool:
        """Block until the vehicle's first HEARTBEAT (True) or the timeout (False)."""
        return self._first_heartbeat.wait(timeout_s)

    @property
    def is_lost(self) -> bool:
        """True while the link is known to be down."""
        return self._lost_detail is not None

    def status(self) -> LinkStatus:
        """Link status on the vehicle clock."""
        now = self._clock.now_s()
        hb = self._state.heartbeat_host_s
        last_rx = None if hb is None else now - (time.monotonic() - hb) * self._clock.rate
        if self._closed:
            return LinkStatus(LinkState.CLOSED, None, last_rx, "closed", now)
        if self._lost_detail is not None:
            return LinkStatus(LinkState.LOST, self._quality, last_rx, self._lost_detail, now)
        if hb is None:
            return LinkStatus(LinkState.CONNECTING, None, None, "waiting for HEARTBEAT", now)
        quality = self._quality
        state = LinkState.DEGRADED if quality is not None and quality < 0.8 else LinkState.CONNECTED
        return LinkStatus(state, quality, last_rx, "", now)

    def send(self, encode: Callable[[Any], None]) -> None:
        """Run ``encode(mav)`` under the link lock (``mav`` is pymavlink's MAVLink object).

        Raises:
            LinkLost: The connection is closed or being re-opened.
        """
        with self._lock:
            if self._conn is None:
                raise LinkLost(f"mavlink:{self._endpoint.device} is not open ({self._lost_detail})")
            encode(self._conn.mav)

    def target(self) -> tuple[int, int]:
        """(system, component) of the vehicle.

        Raises:
            NotConnected: No vehicle HEARTBEAT yet.
        """
        target = self._state.target
        if target is None:
            raise NotConnected("no vehicle HEARTBEAT received yet (call connect() first)")
        return target

    def command(
        self,
        command: int,
        params: tuple[float, float, float, float, float, float, float],
        timeout_s: float,
        keepalive: Callable[[], None] | None = None,
    ) -> Ack:
        """Send COMMAND_LONG and wait for its final COMMAND_ACK.

        Args:
            command: MAV_CMD id.
            params: param1..param7.
            timeout_s: Overall timeout, s (host time).
            keepalive: Called every 50 ms while waiting (PX4 needs setpoints to keep flowing
                while it switches to OFFBOARD).

        Raises:
            LinkTimeout: No final ACK within ``timeout_s``.
            LinkLost: The link went down while waiting.
        """
        sysid, compid = self.target()
        name = codec.command_name(command)
        waiter = _AckWaiter()
        start = time.monotonic()
        deadline, next_send, next_keep, confirmation = start + timeout_s, start, start, 0
        self._acks[command] = waiter
        try:
            while True:
                now = time.monotonic()
                if waiter.event.is_set():
                    if waiter.result != M.MAV_RESULT_IN_PROGRESS:
                        break
                    waiter.event.clear()
                    next_send = deadline  # in progress: the vehicle has it; stop resending
                if self._lost_detail is not None:
                    raise LinkLost(f"{name}: link lost while waiting for COMMAND_ACK")
                if now >= deadline:
                    raise LinkTimeout(f"{name}: no COMMAND_ACK within {timeout_s:.1f} s")
                if now >= next_send:
                    conf = min(confirmation, 255)
                    self.send(command_sender(sysid, compid, command, conf, params))
                    confirmation, next_send = confirmation + 1, now + self._retry_host_s()
                if keepalive is not None and now >= next_keep:
                    keepalive()
                    next_keep = now + 0.05
                waiter.event.wait(0.01)
        finally:
            self._acks.pop(command, None)
        return Ack(waiter.result, tuple(self._state.texts_since(start - 0.05)), confirmation)

    def _retry_host_s(self) -> float:
        """``command_retry_s`` (vehicle time) in host seconds.

        A SITL vehicle at 10x would otherwise wait 10 of its seconds for a retry: ArduCopter
        disarms 10 s after arming when no take-off came (issue 21: 20 % loss at 10x).
        """
        rate = self._clock.rate
        rate = rate if math.isfinite(rate) and rate > 0.0 else 1.0
        return self._cfg.command_retry_s / min(max(rate, 0.1), 100.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            conn = self._conn
            if conn is None:
                self._try_reopen()
                self._stop.wait(0.05)
                continue
            try:
                conn.select(0.01)
                with self._lock:
                    msgs = _drain(conn) if self._conn is conn else []
            except (OSError, ValueError) as e:
                self._drop(f"link error: {e}")
                continue
            if peer_closed(conn):
                self._drop("the vehicle closed the TCP connection")
            for msg in msgs:
                self._dispatch(msg)
            self._tick()

    def rx_stats(self) -> dict[str, int]:
        """Inbound packets dropped, by kind.

        ``unsigned``, ``bad_signature``, ``replayed`` (signing), ``bad_data`` (bad CRC,
        garbage), ``not_from_vehicle`` (another sender).
        """
        return dict(self.rejected)

    def _dispatch(self, msg: Any) -> None:
        if msg.get_type() == "BAD_DATA":
            self.rejected[KIND_BY_REASON.get(str(getattr(msg, "reason", "")), "bad_data")] += 1
            return
        if not self._state.is_from_vehicle(msg):
            self.rejected["not_from_vehicle"] += 1
            return
        self._state.handle(msg)
        kind = msg.get_type()
        if kind == "HEARTBEAT" and self._state.heartbeat_host_s is not None:
            self._on_heartbeat()
        elif kind == "COMMAND_ACK":
            waiter = self._acks.get(int(msg.command))
            if waiter is not None and int(msg.target_system) in (0, self._cfg.system_id):
                waiter.result = int(msg.result)
                waiter.event.set()

    def _on_heartbeat(self) -> None:
        if not self._first_heartbeat.is_set():
            self._first_heartbeat.set()
            self._events.push(LinkEvent(LinkEventKind.CONNECTED, self._clock.now_s(), "HEARTBEAT"))
        if self._lost_detail is not None:
            self._lost_detail = None
            logger.info("mavlink:%s: link restored", self._endpoint.device)
            self._events.push(
                LinkEvent(LinkEventKind.RECONNECTED, self._clock.now_s(), "HEARTBEAT again")
            )
            if self.on_reconnect is not None:
                self.on_reconnect()

    def _tick(self) -> None:
        now = time.monotonic()
        if now >= self._next_heartbeat_s:
            period = heartbeat_period_host_s(self._cfg.heartbeat_period_s, self._clock.rate)
            self._next_heartbeat_s = now + period
            self._follow_wall_clock()
            try:
                self.send(_send_heartbeat)
            except LinkLost:
                return
            self._update_quality(now)
        self._check_silence(now)
        for hook in self.periodic:
            hook()

    def _follow_wall_clock(self) -> None:
        """Keep our signing timestamp at least at wall-clock time.

        pymavlink adds 1 per packet sent; a vehicle would take a re-opened link's packets,
        stamped far behind its own clock, for replays.
        """
        with self._lock:
            mav = getattr(self._conn, "mav", None)
            if mav is not None and mav.signing.secret_key is not None:
                mav.signing.timestamp = max(mav.signing.timestamp, signing.wall_timestamp())

    def _check_silence(self, now: float) -> None:
        hb = self._state.heartbeat_host_s
        if hb is None or self._lost_detail is not None:
            return
        silent_host = now - hb
        silent_vehicle = silent_host * self._clock.rate
        if (
            silent_vehicle > self._cfg.heartbeat_timeout_s
            and silent_host > self._cfg.min_silence_host_s
        ):
            self._mark_lost(f"no HEARTBEAT for {silent_vehicle:.1f} s")

    def _mark_lost(self, detail: str) -> None:
        if self._lost_detail is None:
            logger.warning("mavlink:%s: link lost: %s", self._endpoint.device, detail)
            self._events.push(LinkEvent(LinkEventKind.LOST, self._clock.now_s(), detail, 2))
        self._lost_detail = detail

    def _drop(self, reason: str) -> None:
        with self._lock:
            if self._conn is not None:
                with contextlib.suppress(OSError):
                    self._conn.close()
            self._conn = None
        self._mark_lost(reason)
        self._reopen_at_s = time.monotonic() + self._cfg.reconnect_period_s

    def _try_reopen(self) -> None:
        if self._closed or time.monotonic() < self._reopen_at_s:
            return
        self._reopen_at_s = time.monotonic() + self._cfg.reconnect_period_s
        try:
            conn = self._open(min(1.0, self._cfg.reconnect_period_s))
        except ConnectFailed as e:
            logger.debug("mavlink:%s: re-open failed: %s", self._endpoint.device, e)
            return
        with self._lock:
            self._conn = conn
        logger.info("mavlink:%s: re-opened; waiting for HEARTBEAT", self._endpoint.device)

    def _update_quality(self, now: float) -> None:
        conn = self._conn
        if conn is None:
            return
        t0, count0, loss0 = self._quality_mark
        count, loss = int(conn.mav_count), int(conn.mav_loss)
        if now - t0 >= 2.0:
            received, lost = count - count0, loss - loss0
            if received + lost > 10:
                quality = received / (received + lost)
                self._report_quality(quality)
                self._quality = quality
            self._quality_mark = (now, count, loss)

    def _report_quality(self, quality: float) -> None:
        before = self._quality
        now = self._clock.now_s()
        if quality < 0.8 and (before is None or before >= 0.8):
            detail = f"link quality {quality:.0%} (packet loss)"
            self._events.push(LinkEvent(LinkEventKind.QUALITY_LOW, now, detail, 4))
        elif quality >= 0.9 and before is not None and before < 0.8:
            self._events.push(LinkEvent(LinkEventKind.QUALITY_RESTORED, now, f"{quality:.0%}"))


def _send_heartbeat(mav: Any) -> None:
    mav.heartbeat_send(
        M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
    )


def _drain(conn: Any) -> list[Any]:
    """Every message already received, at most ``_MAX_DRAIN``."""
    msgs = []
    for _ in range(_MAX_DRAIN):
        msg = conn.recv_msg()
        if msg is None:
            break
        msgs.append(msg)
    return msgs


def command_sender(
    sysid: int,
    compid: int,
    command: int,
    confirmation: int,
    params: tuple[float, float, float, float, float, float, float],
) -> Callable[[Any], None]:
    """An ``encode(mav)`` that sends one COMMAND_LONG."""

    def encode(mav: Any) -> None:
        mav.command_long_send(sysid, compid, command, confirmation, *params)

    return encode
