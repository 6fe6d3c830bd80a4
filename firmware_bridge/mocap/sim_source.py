"""The emulator's mocap stream as a ``MocapSource``, and an in-process callback source.

``SimMocapSource`` (URI ``simmocap:udp://HOST:PORT``) listens on a UDP port for one pose per
datagram, 64 bytes little-endian (``encode_datagram`` writes it):
``b"MOCP"``, uint32 sequence, then float64 t (vehicle clock, s), x, y, z (ENU, m),
roll, pitch, yaw (rad, FLU). Out-of-order datagrams (sequence not newer) are dropped.

``CallbackMocapSource`` wraps any ``() -> Pose | None`` (e.g. an in-process simulator's ground
truth) for tests and lockstep SITL.
"""

from __future__ import annotations

import select
import socket
import struct
import threading
import time
from collections.abc import Callable
from urllib.parse import urlparse

from flightstack.core.errors import InvalidInput
from flightstack.core.types import Pose
from flightstack.transport.errors import ConnectFailed, UnsupportedLink

DATAGRAM = struct.Struct("<4sI7d")
MAGIC = b"MOCP"


def encode_datagram(seq: int, pose: Pose) -> bytes:
    """One mocap datagram (the format in the module docstring)."""
    return DATAGRAM.pack(MAGIC, seq & 0xFFFFFFFF, pose.timestamp_s, pose.x, pose.y, pose.z,
                         pose.roll, pose.pitch, pose.yaw)  # fmt: skip


def decode_datagram(data: bytes, received_s: float) -> tuple[int, Pose] | None:
    """(sequence, pose stamped ``received_s``) of a datagram, None if malformed."""
    if len(data) != DATAGRAM.size:
        return None
    magic, seq, _t, x, y, z, roll, pitch, yaw = DATAGRAM.unpack(data)
    if magic != MAGIC:
        return None
    try:
        return int(seq), Pose(x, y, z, yaw, roll, pitch, received_s)
    except InvalidInput:
        return None


class SimMocapSource:
    """Poses from the emulator's UDP mocap stream."""

    def __init__(self, target: str, *, start: bool = True) -> None:
        parsed = urlparse(target)
        if parsed.scheme != "udp" or not parsed.hostname or parsed.port is None:
            raise UnsupportedLink(f"simmocap:{target}: expected udp://HOST:PORT")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((parsed.hostname, parsed.port))
        except OSError as e:
            self._sock.close()
            raise ConnectFailed(f"simmocap:{target}: cannot bind: {e}") from e
        self._sock.settimeout(0.05)
        self._lock = threading.Lock()
        self._latest: Pose | None = None
        self._seq: int | None = None
        self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="simmocap", daemon=True)
        if start:
            self._thread.start()

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port)."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(256)
            except TimeoutError:
                continue
            except OSError:
                return
            self.handle(data, time.monotonic())
            if not self._drain():
                return

    def _drain(self) -> bool:
        """Take every datagram already waiting, in one wake-up (False: the socket closed).

        The stream runs at 100 Hz of vehicle time, 1 kHz at a SITL speed-up of 10: after a
        host stall a backlog waits in the socket, and taking it one wake-up at a time would
        hand out poses that are ever further behind.
        """
        while True:
            try:
                ready, _, _ = select.select([self._sock], [], [], 0.0)
                if not ready:
                    return True
                data = self._sock.recv(256)
            except (TimeoutError, InterruptedError):
                return True
            except (OSError, ValueError):
                return False
            self.handle(data, time.monotonic())

    def handle(self, data: bytes, received_s: float) -> None:
        """Take one datagram (the thread calls this)."""
        decoded = decode_datagram(data, received_s)
        with self._lock:
            if decoded is None or (self._seq is not None and decoded[0] <= self._seq):
                self.dropped += 1
                return
            self._seq, self._latest = decoded

    def latest(self) -> Pose | None:
        """The newest pose (timestamp: host monotonic receive time)."""
        with self._lock:
            return self._latest

    def close(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self._sock.close()


class CallbackMocapSource:
    """A ``MocapSource`` over a callable (no thread)."""

    def __init__(self, fn: Callable[[], Pose | None]) -> None:
        self._fn = fn

    def latest(self) -> Pose | None:
        """Whatever the callable returns now."""
        return self._fn()

    def close(self) -> None:
        """Nothing to release."""
