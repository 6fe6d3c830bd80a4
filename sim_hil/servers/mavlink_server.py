"""The emulator's MAVLink 2 endpoint: the vehicle side of an ArduCopter- or PX4-like autopilot.

Wire protocol: MAVLink 2 (pymavlink's ``ardupilotmega`` dialect, a superset of ``common``) as
system 1, component 1 (MAV_COMP_ID_AUTOPILOT1), over the transports of
``mavlink_transport`` (``udpout:``, ``udpin:``/``udp:``, ``tcpin:``, ``tcp:`` URLs, as
pymavlink spells them). Optional MAVLink 2 signing with a 32-byte key: every packet we send is
signed, and unsigned, badly signed and replayed packets (a signing timestamp not newer than
the stream's last) are dropped and counted as ``unsigned``, ``bad_signature`` and
``replayed`` (``mavlink_signing``). With ``config.accept_from`` set, packets from any other
(system, component) are dropped and counted as ``foreign_sender``.

What it sends: HEARTBEAT at 1 Hz (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA with ArduCopter
custom modes, or MAV_AUTOPILOT_PX4 with PX4's packed main/sub mode, by ``autopilot.kind``) and
the streams of ``mavlink_config.DEFAULT_RATES_HZ`` on the vehicle clock; STATUSTEXT as the
autopilot queues it; replies to commands, parameters, missions, TIMESYNC and FTP.

Robustness: random bytes, truncated frames (a UDP datagram that ends inside a packet), bad CRCs
or signatures, unknown message ids and invalid values are counted in ``stats`` and dropped;
``poll`` never blocks and reads a bounded amount per call. Any other exception raised while
handling one inbound message (or building one telemetry message) is caught at that message,
counted as ``handler_error`` (``telemetry_error``) and logged; the loop goes on.

STATUSTEXT: each endpoint reads the autopilot's text ring with its own cursor
(``Autopilot.statustext_since``), so with several endpoints every one sends every text.
"""

from __future__ import annotations

import logging
import struct
from collections import Counter
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightstack.core.errors import ConfigError
from sim_hil.autopilot import Autopilot, AutopilotKind, VehicleSnapshot
from sim_hil.servers import mavlink_telemetry as tm
from sim_hil.servers.common import FaultModel, FaultyLink, HandlerErrors, count
from sim_hil.servers.mavlink_commands import MavlinkCommands
from sim_hil.servers.mavlink_config import MavlinkServerConfig
from sim_hil.servers.mavlink_inbound import MavlinkInbound
from sim_hil.servers.mavlink_params import MavlinkParams
from sim_hil.servers.mavlink_signing import REJECT_KEYS, SigningParser, wall_timestamp
from sim_hil.servers.mavlink_transport import MavlinkTransport, Peer

STATUSTEXT_CHUNK = 50
# What pymavlink's parser raises on garbage it does not catch itself.
_PARSE_ERRORS = (mavlink2.MAVError, struct.error, ValueError, IndexError)
logger = logging.getLogger(__name__)


class _Writer:
    """The file-like object pymavlink writes packed packets to."""

    def __init__(self, link: FaultyLink) -> None:
        self._link = link

    def write(self, data: bytes | bytearray) -> None:
        self._link.transmit(bytes(data))


def _bad_data_key(reason: str) -> str:
    if reason in REJECT_KEYS:
        return REJECT_KEYS[reason]
    text = reason.lower()
    for needle, key in (
        ("prefix", "bad_prefix"),
        ("crc", "bad_crc"),
        ("signature", "bad_signature"),
        ("length", "bad_length"),
    ):
        if needle in text:
            return key
    return "malformed"


class MavlinkServer:
    """MAVLink endpoint of one emulated vehicle.

    Args:
        autopilot: The emulated autopilot (its ``kind`` picks ArduCopter or PX4 behaviour).
        url: pymavlink connection string, e.g. ``udpout:127.0.0.1:14550``, ``udpin:0.0.0.0:14540``,
            ``tcpin:127.0.0.1:5760``.
        rng: Source of randomness for link-fault decisions.
        faults: Optional link-fault model (drops, delays).
        signing_key: 32-byte MAVLink 2 signing secret; None disables signing.
        config: Identity, geodetic origin, stream rates; defaults to ``MavlinkServerConfig()``.

    Raises:
        ConfigError: A malformed URL or signing key.
    """

    def __init__(
        self,
        autopilot: Autopilot,
        url: str,
        rng: np.random.Generator,
        faults: FaultModel | None = None,
        *,
        signing_key: bytes | None = None,
        config: MavlinkServerConfig | None = None,
    ) -> None:
        self._ap = autopilot
        self._cfg = config or MavlinkServerConfig()
        self.stats: dict[str, int] = {}
        self.received: Counter[str] = Counter()
        self.sent: Counter[str] = Counter()
        self._transport = MavlinkTransport(url)
        self._link = FaultyLink(faults, rng, self.stats, self._transport.send)
        self._mav = mavlink2.MAVLink(
            _Writer(self._link), self._cfg.system_id, self._cfg.component_id
        )
        if signing_key is not None:
            self._setup_signing(signing_key)
        self._udp_parser = self._new_parser()
        self._stream_parsers: dict[Peer, Any] = {}
        self._ctx = tm.TelemetryContext(self._cfg, autopilot.kind, self._cfg.origin)
        self._sched = tm.StreamScheduler(dict(self._cfg.rates_hz), self._cfg.telemetry_scale)
        self._params = MavlinkParams(
            autopilot.params, autopilot.kind is AutopilotKind.PX4, self.stats
        )
        commands = MavlinkCommands(autopilot, self._ctx, self._sched, self._mav)
        self._inbound = MavlinkInbound(
            autopilot,
            self._ctx,
            self._sched,
            self._params,
            commands,
            self._mav,
            self._send,
            self._flush_statustext,
            self.stats,
        )
        self._statustext_id = 0
        self._statustext_cursor = 0
        self._errors = HandlerErrors(f"mavlink {self.endpoint}", self.stats, logger)
        self._closed = False

    @property
    def endpoint(self) -> str:
        """The URL this server serves, with the bound port filled in."""
        return self._transport.endpoint

    def _setup_signing(self, key: bytes) -> None:
        if not isinstance(key, bytes | bytearray) or len(key) != 32:
            raise ConfigError("MAVLink signing key must be 32 bytes")
        signing = self._mav.signing
        signing.secret_key = bytes(key)
        signing.sign_outgoing = True
        signing.link_id = 0
        # The signing timestamp is wall-clock time by the MAVLink spec, not the vehicle clock.
        signing.timestamp = wall_timestamp()

    def _new_parser(self) -> Any:
        parser = SigningParser(None, self._cfg.system_id, self._cfg.component_id)
        parser.robust_parsing = True
        parser.signing = self._mav.signing  # one signing state: keys, stream timestamps
        return parser

    def poll(self, now_s: float) -> None:
        """Drain the sockets, answer requests, send due telemetry (vehicle clock ``now_s``)."""
        if self._closed:
            return
        self._link.set_time(now_s)
        if self._mav.signing.secret_key is not None:
            # pymavlink only adds 1 per packet sent; follow the wall clock, as the spec asks,
            # or a peer that (re)connects minutes later takes our packets for replays.
            self._mav.signing.timestamp = max(self._mav.signing.timestamp, wall_timestamp())
        chunks = self._transport.receive()
        if chunks:
            snap = self._ap.snapshot()
            for data, peer, is_stream in chunks:
                if self._link.drop_incoming():
                    continue
                self.feed(data, peer, is_stream, snap)
        self._outgoing("STATUSTEXT", None)
        self._outgoing("PARAM_VALUE", None)
        due = self._sched.due(now_s)
        if due:
            # The snapshot is built only when something is sent: polls come every tick.
            snap = self._ap.snapshot()
            for name in due:
                self._outgoing(name, snap)
        self.stats["socket_errors"] = self._transport.errors

    def feed(
        self, data: bytes, peer: Peer, is_stream: bool, snap: VehicleSnapshot | None = None
    ) -> None:
        """Decode and handle what one datagram (or TCP chunk) from ``peer`` carried.

        Args:
            data: The bytes received.
            peer: Who sent them (a UDP peer becomes a destination once it speaks MAVLink).
            is_stream: True for a TCP chunk (a packet may continue in the next chunk).
            snap: The vehicle snapshot the handlers see; a fresh one when None.
        """
        msgs = self._parse(data, peer, is_stream)
        if msgs:
            snap = snap or self._ap.snapshot()
            for msg in msgs:
                self._dispatch(msg, peer, snap)

    def _outgoing(self, name: str, snap: VehicleSnapshot | None) -> None:
        """Send queued texts, a parameter batch or one due stream; never raises.

        Args:
            name: ``STATUSTEXT``, ``PARAM_VALUE`` (with ``snap`` None) or a stream's name.
            snap: The snapshot a stream is built from.

        An exception is counted as ``telemetry_error`` and logged.
        """
        try:
            if name == "STATUSTEXT":
                self._flush_statustext("")
                return
            if snap is None:
                msgs = self._params.pending_batch(self._mav, self._cfg.params_per_poll)
            else:
                msgs = tm.BUILDERS[name](self._mav, snap, self._ctx)
            for msg in msgs:
                self._send(msg)
        except Exception as e:  # noqa: BLE001 - the per-message boundary: count, log, go on
            self._errors.report("telemetry_error", name, e)

    def _parse(self, data: bytes, peer: Peer, is_stream: bool) -> list[Any]:
        parser = self._stream_parsers.get(peer) if is_stream else self._udp_parser
        if parser is None:
            parser = self._stream_parsers[peer] = self._new_parser()
        try:
            msgs = parser.parse_buffer(data) or []
        except _PARSE_ERRORS:
            count(self.stats, "malformed")
            msgs = []
            parser = self._reset_parser(peer, is_stream)
        except Exception as e:  # noqa: BLE001 - a parser bug must not end the loop
            self._errors.report("handler_error", "parse", e)
            msgs = []
            parser = self._reset_parser(peer, is_stream)
        if not is_stream and parser.buf_len() > 0:
            # A datagram ended inside a packet: drop the tail rather than glue it to the next.
            count(self.stats, "truncated")
            self._reset_parser(peer, is_stream)
        return [m for m in msgs if self._accept(m)]

    def _reset_parser(self, peer: Peer, is_stream: bool) -> Any:
        parser = self._new_parser()
        if is_stream:
            self._stream_parsers[peer] = parser
        else:
            self._udp_parser = parser
        return parser

    def _accept(self, msg: Any) -> bool:
        if isinstance(msg, mavlink2.MAVLink_bad_data):
            count(self.stats, _bad_data_key(str(msg.reason)))
            return False
        if isinstance(msg, mavlink2.MAVLink_unknown):
            count(self.stats, "unknown_id")
            return False
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (self._cfg.system_id, self._cfg.component_id):
            count(self.stats, "own_echo")
            return False
        if self._cfg.accept_from is not None and src != self._cfg.accept_from:
            count(self.stats, "foreign_sender")
            return False
        return True

    def _dispatch(self, msg: Any, peer: Peer, snap: VehicleSnapshot) -> None:
        self._transport.add_peer(peer)
        mtype = msg.get_type()
        self.received[mtype] += 1
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            mtype = f"{mtype}:{msg.command}"
            self.received[mtype] += 1
        count(self.stats, "rx_messages")
        try:
            self._inbound.handle(msg, snap)
        except Exception as e:  # noqa: BLE001 - the per-message boundary: count, log, go on
            self._errors.report("handler_error", mtype, e)

    def _send(self, msg: Any) -> None:
        self._mav.send(msg)
        self.sent[msg.get_type()] += 1

    def _flush_statustext(self, reason: str) -> None:
        """Send what the autopilot queued; make sure ``reason`` (a refusal) is among it."""
        self._statustext_cursor, texts = self._ap.statustext_since(self._statustext_cursor)
        if reason and all(reason != text for _, text in texts):
            texts.append((mavlink2.MAV_SEVERITY_CRITICAL, reason))
        for severity, text in texts:
            self._send_statustext(int(severity), text)

    def _send_statustext(self, severity: int, text: str) -> None:
        raw = text.encode("ascii", errors="replace")
        if len(raw) <= STATUSTEXT_CHUNK:
            self._send(self._mav.statustext_encode(severity, raw))
            return
        # MAVLink 2 chunking: one id, increasing chunk_seq; the last chunk is shorter than 50.
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [raw[i : i + STATUSTEXT_CHUNK] for i in range(0, len(raw), STATUSTEXT_CHUNK)]
        if len(chunks[-1]) == STATUSTEXT_CHUNK:
            chunks.append(b"")
        for seq, chunk in enumerate(chunks):
            self._send(self._mav.statustext_encode(severity, chunk, self._statustext_id, seq))

    def close(self) -> None:
        """Close the sockets; later polls do nothing."""
        self._closed = True
        self._transport.close()
