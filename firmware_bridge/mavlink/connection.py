"""Opening a pymavlink connection from a ``mavlink:`` URI target, with timeouts and MAVLink 2.

URI targets (everything after ``mavlink:``), as pymavlink spells them:

* ``udpin:0.0.0.0:14550``: listen; replies go to whoever sent to us (the usual GCS/companion
  port an autopilot sends to);
* ``udpout:HOST:PORT`` (or ``udp:HOST:PORT``, the same): send to a vehicle listening there;
* ``tcp:HOST:PORT``: connect to a vehicle's TCP server (ArduPilot SITL: 5760); the connect has a
  timeout, and a dropped connection is reported, not retried here (the link thread reopens it);
* ``/dev/ttyUSB0:57600`` (or ``/dev/ttyACM0``, ``COM3:115200``): a serial port at a baud rate.

pymavlink picks MAVLink 1 or 2 through the ``MAVLINK20`` environment variable and switches on
the first byte it receives; we instead install a MAVLink 2 (``ardupilotmega`` dialect) codec on
the connection at once, so our first HEARTBEAT is already MAVLink 2 and signing works.
"""

from __future__ import annotations

import re
import socket
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil

from firmware_bridge.mavlink.signing import CheckedMAVLink
from flightstack.transport.errors import ConnectFailed, UnsupportedLink

_HOST_PORT = re.compile(r"^(?P<host>[A-Za-z0-9_.\-]+|\[[0-9a-fA-F:]+\]):(?P<port>\d{1,5})$")
_SERIAL = re.compile(r"^(?P<dev>(/dev/[^:]+)|(COM\d+))(:(?P<baud>\d+))?$")


@dataclass(frozen=True)
class Endpoint:
    """A parsed ``mavlink:`` target.

    Attributes:
        kind: "udpin", "udpout", "tcp" or "serial".
        device: The pymavlink device string (``udpin:H:P``, ``tcp:H:P``, or the serial path).
        baud: Serial baud rate (0 for sockets).
    """

    kind: str
    device: str
    baud: int = 0

    @property
    def reopenable(self) -> bool:
        """True when a dropped link must be re-opened (TCP, serial); UDP just waits."""
        return self.kind in ("tcp", "serial")


def parse_target(target: str, default_baud: int = 57600) -> Endpoint:
    """Parse the part of a URI after ``mavlink:``.

    Raises:
        UnsupportedLink: The target matches none of the forms in the module docstring.
    """
    kind, sep, rest = target.partition(":")
    if sep and kind in ("udpin", "udpout", "udp", "tcp"):
        match = _HOST_PORT.match(rest)
        if match is None or not 0 < int(match["port"]) < 65536:
            raise UnsupportedLink(f"mavlink:{target}: expected {kind}:HOST:PORT with a valid port")
        kind = "udpout" if kind == "udp" else kind
        return Endpoint(kind, f"{kind}:{rest}")
    serial = _SERIAL.match(target)
    if serial is not None:
        baud = int(serial["baud"]) if serial["baud"] else default_baud
        if baud <= 0:
            raise UnsupportedLink(f"mavlink:{target}: baud rate must be > 0")
        return Endpoint("serial", serial["dev"], baud)
    raise UnsupportedLink(
        f"mavlink:{target}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT "
        "or /dev/SERIAL[:BAUD]"
    )


class _TimeoutTcp(mavutil.mavtcp):  # type: ignore[misc]
    """pymavlink's TCP link with a connect timeout and no printing or sleeping on errors."""

    def __init__(self, device: str, connect_timeout_s: float, **kwargs: Any) -> None:
        self._connect_timeout_s = connect_timeout_s
        self.peer_closed = False
        super().__init__(device, autoreconnect=False, retries=0, **kwargs)

    def do_connect(self) -> None:
        sock = socket.create_connection(self.destination_addr, timeout=self._connect_timeout_s)
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.port = sock

    def handle_eof(self) -> None:
        self.peer_closed = True

    def handle_disconnect(self) -> None:
        self.peer_closed = True


def open_connection(
    endpoint: Endpoint,
    system_id: int,
    component_id: int,
    connect_timeout_s: float,
    signing_key: bytes | None = None,
    signing_link_id: int = 1,
) -> Any:
    """Open the link and install a MAVLink 2 codec (and signing) on it.

    Returns:
        The pymavlink connection (an ``mavutil.mavfile``).

    Raises:
        ConnectFailed: The port cannot be opened, bound or connected.
    """
    ids = {"source_system": system_id, "source_component": component_id}
    try:
        if endpoint.kind == "tcp":
            conn = _TimeoutTcp(endpoint.device[4:], max(0.05, connect_timeout_s), **ids)
        elif endpoint.kind == "serial":
            conn = mavutil.mavlink_connection(endpoint.device, baud=endpoint.baud, **ids)
        else:
            conn = mavutil.mavlink_connection(endpoint.device, **ids)
    except (OSError, ValueError) as e:  # pyserial's SerialException is an OSError
        raise ConnectFailed(f"cannot open mavlink:{endpoint.device}: {e}") from e
    install_codec(conn, system_id, component_id, signing_key, signing_link_id)
    return conn


def install_codec(
    conn: Any,
    system_id: int,
    component_id: int,
    signing_key: bytes | None = None,
    signing_link_id: int = 1,
) -> None:
    """Give a pymavlink connection our MAVLink 2 codec (robust parsing, optional signing)."""
    conn.mav = CheckedMAVLink(conn, srcSystem=system_id, srcComponent=component_id)
    conn.mav.robust_parsing = True
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    conn.first_byte = False
    if signing_key is not None:
        conn.setup_signing(signing_key, sign_outgoing=True, link_id=signing_link_id)


def peer_closed(conn: Any) -> bool:
    """True when a TCP peer closed the connection."""
    return bool(getattr(conn, "peer_closed", False))
