"""The emulator's motion-capture output over UDP: what ``simmocap:udp://HOST:PORT`` listens to.

The simulator's ``MocapSystem`` (``sim_hil.vehicle_sensors``) captures the true pose at its
frame rate (100 Hz by default) with Gaussian noise, delivers each frame after its latency and
loses frames in bursts and loss windows, as configured (``SimConfig.mocap`` plus the fault
file's ``[mocap]``). ``MocapStream`` is handed every delivered frame (``publish``, at its
delivery time on the vehicle clock) and sends it at the next ``poll`` as one UDP datagram to
``HOST:PORT``, where the flight stack's ``SimMocapSource`` listens. A lost frame is simply never
sent, as with a real mocap system; the sequence number counts sent frames.

Datagram, 64 bytes, little-endian (``struct`` format ``<4sI7d``)::

    offset  0  4s       magic b"MOCP"
    offset  4  uint32   sequence, +1 per datagram (wraps at 2**32)
    offset  8  float64  t: vehicle clock at capture (time of validity), s
    offset 16  float64  x, y, z: position in the ENU world frame, m
    offset 40  float64  roll, pitch, yaw: FLU body in ENU, rad (pitch positive nose-down,
                        yaw counter-clockwise from +x)

Nothing here blocks: the socket is non-blocking, a send error is counted in ``stats`` and the
frame dropped, and at most ``max_queue`` frames wait for a poll.
"""

from __future__ import annotations

import socket
import struct
from collections import deque
from urllib.parse import urlparse

from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose
from sim_hil.servers.common import count
from sim_hil.vehicle_sensors import MocapSample

DATAGRAM = struct.Struct("<4sI7d")
MAGIC = b"MOCP"
DEFAULT_MAX_QUEUE = 1000


def encode_frame(seq: int, pose: Pose) -> bytes:
    """One mocap datagram (the format in the module docstring).

    Args:
        seq: Sequence number (taken modulo 2**32).
        pose: Measured pose (ENU, m, rad); ``timestamp_s`` is the vehicle-clock capture time.
    """
    return DATAGRAM.pack(MAGIC, seq & 0xFFFFFFFF, pose.timestamp_s, pose.x, pose.y, pose.z,
                         pose.roll, pose.pitch, pose.yaw)  # fmt: skip


def parse_mocap_url(url: str) -> tuple[str, int]:
    """(host, port) of a ``udp://HOST:PORT`` destination.

    Raises:
        ConfigError: Another scheme, no host, or a port outside 1..65535.
    """
    try:
        parsed = urlparse(url)
        port = parsed.port
    except ValueError as e:
        raise ConfigError(f"mocap URL {url!r}: {e}") from e
    if parsed.scheme != "udp" or not parsed.hostname or port is None or not 0 < port <= 65535:
        raise ConfigError(f"mocap URL must look like udp://127.0.0.1:15000, got {url!r}")
    return parsed.hostname, port


def _resolve(host: str, port: int) -> str:
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as e:
        raise ConfigError(f"mocap host {host!r} does not resolve: {e}") from e
    return str(infos[0][4][0])


class MocapStream:
    """Sends the emulator's delivered mocap frames to one UDP listener.

    Args:
        url: Destination, ``udp://HOST:PORT`` (where ``simmocap:udp://HOST:PORT`` binds).
        max_queue: Frames held between polls at most; older ones are dropped (counted).

    Raises:
        ConfigError: A malformed URL or a ``max_queue`` below 1.
    """

    def __init__(self, url: str, *, max_queue: int = DEFAULT_MAX_QUEUE) -> None:
        if max_queue < 1:
            raise ConfigError("mocap stream max_queue must be >= 1")
        host, port = parse_mocap_url(url)
        self._url_host = host
        self._dest = (_resolve(host, port), port)  # once: sendto must not look names up
        self.stats: dict[str, int] = {}
        self._queue: deque[MocapSample] = deque()
        self._max_queue = max_queue
        self._seq = 0
        self._sock: socket.socket | None = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)

    @property
    def endpoint(self) -> str:
        """The destination, e.g. ``udp://127.0.0.1:15000``."""
        return f"udp://{self._url_host}:{self._dest[1]}"

    @property
    def sent(self) -> int:
        """Datagrams sent so far."""
        return self.stats.get("tx_frames", 0)

    def publish(self, sample: MocapSample) -> None:
        """Queue one delivered frame; it goes out at the next ``poll``."""
        if self._sock is None:
            return
        if len(self._queue) >= self._max_queue:
            self._queue.popleft()
            count(self.stats, "queue_overflow")
        self._queue.append(sample)

    def poll(self, now_s: float) -> None:
        """Send the queued frames (vehicle time ``now_s``; frames carry their own stamps)."""
        sock = self._sock
        while self._queue and sock is not None:
            sample = self._queue.popleft()
            try:
                sock.sendto(encode_frame(self._seq, sample.pose), self._dest)
            except OSError:
                count(self.stats, "socket_errors")
                continue
            self._seq = (self._seq + 1) & 0xFFFFFFFF
            count(self.stats, "tx_frames")

    def close(self) -> None:
        """Close the socket; later polls and publishes do nothing."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self._queue.clear()
