"""The emulator's CRTP endpoint: a Crazyflie as cflib's own UDP link driver sees it.

Wire protocol (``cflib/crtp/udpdriver.py``): one CRTP packet per UDP datagram, no framing or
checksum; byte 0 is the header ``port << 4 | 0b1100 | channel``, then 0-30 payload bytes.
Connect with ``udp://HOST:PORT``; replies go back to the sender's address. cflib never
retransmits over UDP, so every request below is answered:

* 15 link control: echo (ch 0, link statistics pings echoed verbatim), source (ch 1:
  ``Bitcraze Crazyflie`` + padding), the ``0xFF`` null/scan probe.
* 13 platform: protocol version (reports 12), firmware and device name; arming and crash
  recovery on the platform channel; the app channel (ch 2) echoes its packets.
* 5 log and 2 param: ``crtp_log`` and ``crtp_params``; 4 memory: no memories.
* 3 / 7 / 8 / 6 / 9 setpoints, high-level commander, localization and supervisor:
  ``crtp_commander``.

One link per Crazyflie, as a radio paired to its address: the first sender of cflib's link opener
(``LINK_OPENER``) becomes the client (a load test's garbage, sent before the flight stack connected,
had become the client and kept cflib out), and packets from any other address are counted
(``foreign_sender``) and dropped unhandled, so stray datagrams (garbage, another program) neither
command the vehicle nor take its telemetry. Another sender takes the link over only with the request
cflib opens every connection with (``LINK_OPENER``: link control, source channel, payload 0), and
only once the client has been silent ``TAKEOVER_SILENCE_S``: a flight stack that reconnects from a
new socket. (Either rule alone let a flood of garbage steal the link: a silence while a landing
Crazyflie's client was quiet; a random opener mid-flight.)

Malformed input (empty or oversize datagrams, unknown ports, wrong lengths, NaN values) is
counted in ``stats`` and dropped; ``poll`` never blocks. Any other exception raised while
handling one datagram (or building one log-data packet) is caught there, counted as
``handler_error`` (``telemetry_error``) and logged; the loop goes on.
"""

from __future__ import annotations

import logging
import socket
import struct
from collections import Counter

import numpy as np

from sim_hil.autopilot import Autopilot, VehicleSnapshot
from sim_hil.servers.common import FaultModel, FaultyLink, HandlerErrors, count
from sim_hil.servers.crtp_commander import BadSetpointError, CrtpCommander
from sim_hil.servers.crtp_log import CrtpLog
from sim_hil.servers.crtp_params import CrtpParams
from sim_hil.servers.crtp_toc import LogContext, supervisor_info

CRTP_PROTOCOL_VERSION = 12
FIRMWARE_VERSION = b"2024.10.emulated"
DEVICE_TYPE_NAME = b"CF21"
MAX_PAYLOAD = 30
MAX_READS_PER_POLL = 512
P_CONSOLE, P_PARAM, P_COMMANDER, P_MEM, P_LOG, P_LOC = 0, 2, 3, 4, 5, 6
P_GENERIC, P_HL, P_SUPERVISOR, P_PLATFORM, P_LINK = 7, 8, 9, 13, 15
NULL_HEADER = 0xFF
LINK_OPENER = bytes([0xFD, 0x00])
"""cflib's first packet on connecting: link control (15), source channel (1), payload 0."""
TAKEOVER_SILENCE_S = 0.5
"""The client must have been silent this long (vehicle s) for an opener to take its link: a
flood of random CRTP makes the two opener bytes now and then (1 in about 300,000), and took a
streaming client's link mid-flight (scripts/load_test.py: the flooder then armed the
emergency-stop watchdog and the vehicle fell)."""
logger = logging.getLogger(__name__)
# (port, channel) pairs whose first payload byte is a command (for the ``received`` tally).
_COMMAND_CHANNELS = frozenset(
    {
        (5, 0),
        (5, 1),
        (2, 0),
        (2, 3),
        (8, 0),
        (7, 0),
        (7, 1),
        (6, 1),
        (9, 0),
        (9, 1),
        (13, 0),
        (13, 1),
        (4, 0),
    }
)


def header(port: int, channel: int) -> int:
    """CRTP header byte as cflib builds it (reserved bits set)."""
    return (port & 0x0F) << 4 | 0x0C | (channel & 0x03)


class CrtpServer:
    """CRTP-over-UDP endpoint of one emulated Crazyflie.

    Args:
        autopilot: The emulated autopilot (Crazyflie flavour).
        host: Address to bind, e.g. ``127.0.0.1``.
        port: UDP port to bind (cflib's scan probes 19850-19859); 0 picks a free one.
        rng: Source of randomness for link-fault decisions.
        faults: Optional link-fault model.
        telemetry_scale: Log-block rates times this (``CrtpLog``; 1: as the firmware).
    """

    def __init__(
        self,
        autopilot: Autopilot,
        host: str,
        port: int,
        rng: np.random.Generator,
        faults: FaultModel | None = None,
        telemetry_scale: float = 1.0,
    ) -> None:
        self._ap = autopilot
        self.stats: dict[str, int] = {}
        self.received: Counter[str] = Counter()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._sock.bind((host, port))
        self._client: tuple[str, int] | None = None
        self._client_last_s = 0.0  # vehicle time of the client's last datagram
        self._link = FaultyLink(faults, rng, self.stats, self._send_raw)
        self._log = CrtpLog(telemetry_scale=telemetry_scale)
        self._params = CrtpParams(autopilot.params, self.stats)
        self._commander = CrtpCommander(autopilot, self.stats)
        self._errors = HandlerErrors(f"crtp {self.endpoint}", self.stats, logger)
        self._closed = False

    @property
    def endpoint(self) -> str:
        """The cflib URI of this endpoint, e.g. ``udp://127.0.0.1:19850``."""
        host, port = self._sock.getsockname()[:2]
        return f"udp://{host}:{port}"

    @property
    def log_toc_crc(self) -> int:
        """CRC32 of the log TOC (what cflib's TOC cache is keyed by)."""
        return self._log.crc

    def _send_raw(self, data: bytes) -> None:
        if self._client is None:
            return
        try:
            self._sock.sendto(data, self._client)
        except OSError:
            count(self.stats, "socket_errors")

    def _reply(self, port: int, channel: int, payload: bytes) -> None:
        self._link.transmit(bytes([header(port, channel)]) + payload[:MAX_PAYLOAD])

    def poll(self, now_s: float) -> None:
        """Drain the socket, answer requests, send due log data (vehicle clock ``now_s``)."""
        if self._closed:
            return
        self._link.set_time(now_s)
        snap: VehicleSnapshot | None = None
        for _ in range(MAX_READS_PER_POLL):
            try:
                data, addr = self._sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                count(self.stats, "socket_errors")
                continue
            if self._link.drop_incoming():
                continue
            snap = snap or self._ap.snapshot()
            self._handle_datagram(data, (str(addr[0]), int(addr[1])), snap, now_s)
        self._commander.check_watchdog(now_s)
        if self._log.any_due(now_s):  # the snapshot only when log data goes out
            try:
                for payload in self._log.due_data(self._ap.snapshot(), self._log_context()):
                    self._reply(P_LOG, 2, payload)
            except Exception as e:  # noqa: BLE001 - the per-message boundary: count, log, go on
                self._errors.report("telemetry_error", "log data", e)

    def _log_context(self) -> LogContext:
        store = self._ap.params
        disabled = "commander.enHighLevel" in store and store.get("commander.enHighLevel") == 0
        # The supervisor's bit says who flies the vehicle now (the onboard app may have handed
        # it to the high-level commander), not which packet came last.
        return LogContext(self._ap.high_level_active, disabled)

    def feed(self, data: bytes, addr: tuple[str, int], now_s: float) -> None:
        """Handle one CRTP datagram from ``addr`` (what ``poll`` does with each it reads)."""
        self._handle_datagram(data, addr, self._ap.snapshot(), now_s)

    def _handle_datagram(
        self, data: bytes, addr: tuple[str, int], snap: VehicleSnapshot, now_s: float
    ) -> None:
        if not data or len(data) > MAX_PAYLOAD + 1:
            count(self.stats, "bad_length")
            return
        head, payload = data[0], bytes(data[1:])
        if head == NULL_HEADER and not payload:
            # cflib's scan probe (a fresh socket per port): answer it without taking it
            # for the link's client.
            self.received["null"] += 1
            try:
                self._sock.sendto(bytes([NULL_HEADER]), addr)
            except OSError:
                count(self.stats, "socket_errors")
            return
        if not self._take_client(addr, data, now_s):
            count(self.stats, "foreign_sender")
            return
        port, channel = head >> 4, head & 0x03
        key = f"P{port}C{channel}"
        if payload and (port, channel) in _COMMAND_CHANNELS:
            key += f":{payload[0]}"
        self.received[key] += 1
        count(self.stats, "rx_packets")
        try:
            self._dispatch(port, channel, payload, snap, now_s)
        except (BadSetpointError, struct.error, IndexError):
            count(self.stats, "bad_packet")
        except Exception as e:  # noqa: BLE001 - the per-message boundary: count, log, go on
            self._errors.report("handler_error", key, e)

    def _take_client(self, addr: tuple[str, int], data: bytes, now_s: float) -> bool:
        """True when ``addr`` is (or now becomes) the link's client."""
        if self._client is None and data != LINK_OPENER:
            return False  # a link begins with cflib's opener: garbage first must not own it
        if self._client is not None and addr != self._client:
            silent_s = now_s - self._client_last_s
            if data != LINK_OPENER or silent_s < TAKEOVER_SILENCE_S:
                return False
            logger.info("crtp %s: %s reconnected as %s", self.endpoint, self._client, addr)
        self._client = addr
        self._client_last_s = now_s
        self._ap.link_watchdog.packet_received(now_s)
        return True

    def _dispatch(
        self, port: int, channel: int, payload: bytes, snap: VehicleSnapshot, now_s: float
    ) -> None:
        if port == P_LINK:
            self._link_control(channel, payload)
        elif port == P_PLATFORM:
            self._platform(channel, payload)
        elif port == P_LOG:
            self._logging(channel, payload)
        elif port == P_PARAM:
            self._param(channel, payload)
        elif port == P_MEM:
            self._memory(channel, payload)
        elif port == P_COMMANDER:
            self._commander.legacy_rpyt(payload, snap)
        elif port == P_GENERIC:
            self._commander.generic(channel, payload, snap)
        elif port == P_HL:
            self._commander.high_level(payload)
        elif port == P_LOC:
            self._commander.localization(channel, payload, now_s)
        elif port == P_SUPERVISOR:
            info = supervisor_info(snap, self._log_context())
            reply = self._commander.supervisor(channel, payload, info, now_s)
            if reply is not None:
                self._reply(P_SUPERVISOR, channel, reply)
        else:
            count(self.stats, "unknown_port")

    def _link_control(self, channel: int, payload: bytes) -> None:
        if channel == 0:
            self._reply(P_LINK, 0, payload)  # echo: link statistics pings
        elif channel == 1:
            self._reply(P_LINK, 1, b"Bitcraze Crazyflie".ljust(MAX_PAYLOAD, b"\0"))
        elif channel != 2:  # 2 = sink: swallow
            count(self.stats, "unsupported")

    def _platform(self, channel: int, payload: bytes) -> None:
        if channel == 2:
            self._reply(P_PLATFORM, 2, payload)  # app channel: an echoing app
            return
        if not payload:
            raise BadSetpointError("empty platform request")
        cmd = payload[0]
        if channel == 1:
            answers = {
                0: bytes([0, CRTP_PROTOCOL_VERSION]),
                1: bytes([1]) + FIRMWARE_VERSION,
                2: bytes([2]) + DEVICE_TYPE_NAME,
            }
            if cmd in answers:
                self._reply(P_PLATFORM, 1, answers[cmd])
            else:
                count(self.stats, "unsupported")
        elif channel == 0 and cmd == 1 and len(payload) >= 2:
            self._ap.arm() if payload[1] else self._ap.disarm()  # legacy arming request
        elif channel != 0 or cmd not in (0, 2, 3):
            count(self.stats, "unsupported")

    def _logging(self, channel: int, payload: bytes) -> None:
        if not payload:
            raise BadSetpointError("empty log request")
        reply = self._log.toc(payload) if channel == 0 else None
        if channel == 1:
            reply = self._log.settings(payload)
        if reply is None:
            count(self.stats, "bad_packet")
            return
        self._reply(P_LOG, channel, reply)

    def _param(self, channel: int, payload: bytes) -> None:
        handlers = {
            0: self._params.toc,
            1: self._params.read,
            2: self._params.write,
            3: self._params.misc,
        }
        reply = handlers[channel](payload)
        if reply is None:
            count(self.stats, "bad_packet")
            return
        self._reply(P_PARAM, channel, reply)

    def _memory(self, channel: int, payload: bytes) -> None:
        if channel == 0 and payload[:1] == b"\x01":
            self._reply(P_MEM, 0, b"\x01\x00")  # CMD_INFO_NBR: no memories
        elif channel == 0 and payload:
            self._reply(P_MEM, 0, payload[:2])  # details of a memory we do not have
        else:
            count(self.stats, "unsupported")

    def close(self) -> None:
        """Close the socket; later polls do nothing."""
        self._closed = True
        self._sock.close()
