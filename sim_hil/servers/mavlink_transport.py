"""Non-blocking loopback transports for the emulator's MAVLink endpoint.

URL forms (pymavlink's connection strings, seen from the vehicle):

* ``udpout:HOST:PORT`` - send to a ground station listening on HOST:PORT (``udpin`` there);
  replies come back to our ephemeral source port.
* ``udpin:HOST:PORT`` (or ``udp:HOST:PORT``) - bind HOST:PORT; every address that has sent us
  a valid MAVLink packet becomes a peer and gets all our traffic.
* ``tcpin:HOST:PORT`` - listen for TCP ground stations (MAVProxy ``--master=tcp:...``).
* ``tcp:HOST:PORT`` - connect out to a listening TCP ground station, reconnecting when lost.

Nothing here blocks: every socket is non-blocking, a poll reads at most a bounded number of
datagrams or chunks, and TCP output is buffered per client with a cap.
"""

from __future__ import annotations

import errno
import socket
from dataclasses import dataclass, field

from flightstack.core.errors import ConfigError

Peer = tuple[str, int]

MAX_READS_PER_POLL = 512
MAX_UDP_PEERS = 8
MAX_TCP_CLIENTS = 8
TCP_OUT_CAP_BYTES = 1 << 20
_READ_SIZE = 65536


@dataclass
class _TcpClient:
    sock: socket.socket
    peer: Peer
    out: bytearray = field(default_factory=bytearray)


def parse_url(url: str) -> tuple[str, str, int]:
    """Split a pymavlink connection string into (kind, host, port).

    Raises:
        ConfigError: Unknown scheme or a malformed host/port.
    """
    scheme, _, rest = url.partition(":")
    kinds = {"udpout": "udpout", "udpin": "udpin", "udp": "udpin", "tcpin": "tcpin", "tcp": "tcp"}
    if scheme not in kinds:
        raise ConfigError(f"MAVLink URL {url!r}: scheme must be one of {sorted(kinds)}")
    host, _, port_s = rest.rpartition(":")
    try:
        port = int(port_s)
    except ValueError as e:
        raise ConfigError(f"MAVLink URL {url!r}: bad port {port_s!r}") from e
    if not host or not 0 <= port <= 65535:
        raise ConfigError(f"MAVLink URL {url!r}: need HOST:PORT")
    return kinds[scheme], host, port


class MavlinkTransport:
    """One MAVLink endpoint's sockets; ``receive`` returns (bytes, peer, is_stream) chunks.

    Args:
        url: A pymavlink connection string (see the module docstring).
    """

    def __init__(self, url: str) -> None:
        self.kind, host, port = parse_url(url)
        self._addr: Peer = (host, port)
        self._udp: socket.socket | None = None
        self._listener: socket.socket | None = None
        self._clients: list[_TcpClient] = []
        self._udp_peers: list[Peer] = []
        self._polls_to_reconnect = 0
        self.errors = 0
        if self.kind in ("udpout", "udpin"):
            self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._udp.setblocking(False)
            if self.kind == "udpin":
                self._udp.bind(self._addr)
            else:
                self._udp_peers.append(self._addr)
        elif self.kind == "tcpin":
            self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind(self._addr)
            self._listener.listen(MAX_TCP_CLIENTS)
            self._listener.setblocking(False)

    @property
    def endpoint(self) -> str:
        """What this transport serves, e.g. ``udpin:127.0.0.1:14550``."""
        sock = self._udp or self._listener
        if self.kind == "udpout" or sock is None:
            return f"{self.kind}:{self._addr[0]}:{self._addr[1]}"
        host, port = sock.getsockname()[:2]
        return f"{self.kind}:{host}:{port}"

    def add_peer(self, peer: Peer) -> None:
        """Remember a UDP sender that spoke valid MAVLink, so it gets our traffic."""
        if self.kind != "udpin" or peer in self._udp_peers:
            return
        if len(self._udp_peers) >= MAX_UDP_PEERS:
            self._udp_peers.pop(0)
        self._udp_peers.append(peer)

    def receive(self) -> list[tuple[bytes, Peer, bool]]:
        """Drain what has arrived, at most ``MAX_READS_PER_POLL`` reads; never blocks."""
        if self._udp is not None:
            return self._receive_udp(self._udp)
        self._accept_or_connect()
        chunks: list[tuple[bytes, Peer, bool]] = []
        for client in list(self._clients):
            if client.out:
                self._flush(client)
            chunks.extend(self._receive_tcp(client))
        return chunks

    def _receive_udp(self, sock: socket.socket) -> list[tuple[bytes, Peer, bool]]:
        out: list[tuple[bytes, Peer, bool]] = []
        for _ in range(MAX_READS_PER_POLL):
            try:
                data, addr = sock.recvfrom(_READ_SIZE)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                # ICMP port-unreachable from a vanished peer surfaces here on Linux.
                self.errors += 1
                continue
            out.append((data, (str(addr[0]), int(addr[1])), False))
        return out

    def _receive_tcp(self, client: _TcpClient) -> list[tuple[bytes, Peer, bool]]:
        out: list[tuple[bytes, Peer, bool]] = []
        for _ in range(64):
            try:
                data = client.sock.recv(_READ_SIZE)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop_client(client)
                break
            if not data:
                self._drop_client(client)
                break
            out.append((data, client.peer, True))
        return out

    def _accept_or_connect(self) -> None:
        if self._listener is not None:
            while len(self._clients) < MAX_TCP_CLIENTS:
                try:
                    sock, addr = self._listener.accept()
                except (BlockingIOError, InterruptedError):
                    return
                except OSError:
                    self.errors += 1
                    return
                sock.setblocking(False)
                self._clients.append(_TcpClient(sock, (str(addr[0]), int(addr[1]))))
        elif self.kind == "tcp" and not self._clients:
            # Retry a refused outgoing connection every ~100 polls, not on every poll.
            self._polls_to_reconnect -= 1
            if self._polls_to_reconnect <= 0:
                self._polls_to_reconnect = 100
                self._connect_out()

    def _connect_out(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setblocking(False)
        code = sock.connect_ex(self._addr)
        if code not in (0, errno.EINPROGRESS, errno.EALREADY, errno.EWOULDBLOCK):
            sock.close()
            return
        self._clients.append(_TcpClient(sock, self._addr))

    def _drop_client(self, client: _TcpClient) -> None:
        if client in self._clients:
            self._clients.remove(client)
        client.sock.close()

    def send(self, data: bytes) -> None:
        """Send one packed MAVLink packet to every peer; drops (and counts) on errors."""
        if self._udp is not None:
            for peer in self._udp_peers:
                try:
                    self._udp.sendto(data, peer)
                except OSError:
                    self.errors += 1
            return
        for client in list(self._clients):
            if len(client.out) + len(data) > TCP_OUT_CAP_BYTES:
                self.errors += 1
                continue
            client.out.extend(data)
            self._flush(client)

    def _flush(self, client: _TcpClient) -> None:
        try:
            sent = client.sock.send(client.out)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop_client(client)
            return
        del client.out[:sent]

    def close(self) -> None:
        """Close every socket."""
        for client in list(self._clients):
            self._drop_client(client)
        for sock in (self._udp, self._listener):
            if sock is not None:
                sock.close()
        self._udp = self._listener = None
