"""Garbage datagrams for a load test, and the UDP ports of a process tree to aim them at.

``garbage(rng)`` makes one datagram of 1..300 bytes: random bytes, or a frame that looks like
MAVLink 2 (the 0xFD magic, a plausible header, a wrong CRC or a cut end), or one that looks
like CRTP (a header byte with the reserved bits set, 0..30 payload bytes). None of them is a
valid MAVLink packet, so a receiver that checks CRCs must drop every one.

``udp_ports(pids)`` reads Linux's ``/proc/<pid>/fd`` socket inodes and ``/proc/net/udp`` to
say which loopback UDP ports those processes have bound; ``process_tree(pid)`` is a process
and its descendants. ``Flooder`` sends ``rate_hz`` datagrams a second to each port it finds
(rediscovered every half second), from one socket bound to 127.0.0.1, until it is stopped, its
time is up or it has sent its maximum: bounded, loopback only.
"""

from __future__ import annotations

import os
import socket
import struct
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np

MAX_LEN = 300
MAVLINK2_MAGIC = 0xFD
CRTP_PORTS = (0, 2, 3, 5, 6, 7, 8, 9, 13, 15)
LOOPBACK_HEX = ("0100007F", "00000000")  # 127.0.0.1 and 0.0.0.0 as /proc/net/udp writes them


def garbage(rng: np.random.Generator) -> bytes:
    """One garbage datagram, 1..``MAX_LEN`` bytes (random, MAVLink-like or CRTP-like)."""
    kind = int(rng.integers(0, 4))
    if kind == 1:
        return _mavlink_like(rng)
    if kind == 2:
        return _crtp_like(rng)
    n = int(rng.integers(1, MAX_LEN + 1))
    return rng.bytes(n)


def _mavlink_like(rng: np.random.Generator) -> bytes:
    """A MAVLink 2 frame with a random header and payload and a wrong CRC, or cut short."""
    payload_len = int(rng.integers(0, 256))
    msg_id = int(rng.integers(0, 1 << 24))
    head = struct.pack("<BBBBBBB", MAVLINK2_MAGIC, payload_len, 0, 0,
                       int(rng.integers(0, 256)), 255, 190)  # fmt: skip
    frame = head + msg_id.to_bytes(3, "little") + rng.bytes(payload_len)
    # The real CRC needs the message's CRC_EXTRA; a random one is wrong but for 1 in 65536,
    # and an unknown id never decodes: either way no receiver may take it for a packet.
    frame += rng.bytes(2)
    cut = int(rng.integers(1, len(frame) + 1)) if rng.random() < 0.3 else len(frame)
    return frame[: min(cut, MAX_LEN)]


def _crtp_like(rng: np.random.Generator) -> bytes:
    """A CRTP packet: header ``port << 4 | 0x0C | channel``, 0..30 random payload bytes."""
    port = int(rng.choice(CRTP_PORTS))
    header = (port << 4) | 0x0C | int(rng.integers(0, 4))
    return bytes([header]) + rng.bytes(int(rng.integers(0, 31)))


def process_tree(root: int, proc: Path = Path("/proc")) -> list[int]:
    """``root`` and every descendant of it that is alive now (Linux ``/proc``)."""
    parents: dict[int, list[int]] = {}
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        # "pid (comm) state ppid ...": comm may hold spaces and parentheses.
        fields = stat.rsplit(")", 1)[-1].split()
        if len(fields) > 1:
            parents.setdefault(int(fields[1]), []).append(int(entry.name))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(parents.get(pid, []))
    return out


def socket_inodes(pid: int, proc: Path = Path("/proc")) -> set[int]:
    """Inodes of the sockets process ``pid`` holds open (empty if it is gone)."""
    out = set()
    try:
        fds = list((proc / str(pid) / "fd").iterdir())
    except OSError:
        return out
    for fd in fds:
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            out.add(int(target[8:-1]))
    return out


def parse_proc_udp(text: str) -> dict[int, int]:
    """``/proc/net/udp`` as {socket inode: local port} for sockets bound to loopback or any."""
    out = {}
    for line in text.splitlines()[1:]:
        fields = line.split()
        if len(fields) < 10:
            continue
        addr, _, port_hex = fields[1].partition(":")
        if addr in LOOPBACK_HEX and int(port_hex, 16):
            out[int(fields[9])] = int(port_hex, 16)
    return out


def udp_ports(pids: list[int], proc: Path = Path("/proc")) -> dict[int, int]:
    """The loopback UDP ports the processes ``pids`` have bound, as {port: pid}."""
    try:
        table = parse_proc_udp((proc / "net" / "udp").read_text())
    except OSError:
        return {}
    out = {}
    for pid in pids:
        for inode in socket_inodes(pid, proc):
            if inode in table:
                out[table[inode]] = pid
    return out


class Flooder:
    """Sends garbage to every UDP port of a process tree, in a thread, bounded.

    Args:
        root_pid: The process whose tree is flooded (its ports rediscovered every 0.5 s).
        rate_hz: Datagrams a second to each port.
        max_s: It stops after this much wall time, s.
        seed: Seed of the garbage.
        max_datagrams: It stops after sending this many in all.
        min_ports: It starts once the tree has bound this many ports (2: both sides of the
            link, so the flood hits a link that is up, as "during a mission" means).
    """

    def __init__(
        self,
        root_pid: int,
        rate_hz: float = 1000.0,
        max_s: float = 600.0,
        seed: int = 0,
        max_datagrams: int = 5_000_000,
        min_ports: int = 2,
    ) -> None:
        self.min_ports = min_ports
        self.root_pid = root_pid
        self.rate_hz = rate_hz
        self.max_s = max_s
        self.max_datagrams = max_datagrams
        self.sent: Counter[int] = Counter()
        self.errors = 0
        self.active_s = 0.0
        self._rng = np.random.default_rng(seed)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flooder", daemon=True)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.setblocking(False)
        self.own_port: int = self._sock.getsockname()[1]

    def start(self) -> Flooder:
        """Start flooding (returns self)."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop and close the socket."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._sock.close()

    @property
    def total(self) -> int:
        """Datagrams sent, all ports together."""
        return sum(self.sent.values())

    def _run(self) -> None:
        t0 = time.monotonic()
        ports: dict[int, int] = {}
        next_scan = t0
        last = t0
        owed = 0.0
        while not self._stop.is_set() and self.total < self.max_datagrams:
            now = time.monotonic()
            if now - t0 > self.max_s:
                break
            if now >= next_scan:
                found = udp_ports(process_tree(self.root_pid))
                found.pop(self.own_port, None)
                ports = found if ports or len(found) >= self.min_ports else {}
                next_scan = now + 0.5
            if ports:
                self.active_s += now - last
                owed += (now - last) * self.rate_hz
                n = int(owed)
                owed -= n
                self._burst(sorted(ports), n)
            last = now
            self._drain()
            self._stop.wait(0.01)

    def _burst(self, ports: list[int], n: int) -> None:
        for _ in range(n):
            for port in ports:
                try:
                    self._sock.sendto(garbage(self._rng), ("127.0.0.1", port))
                    self.sent[port] += 1
                except OSError:
                    self.errors += 1  # the port closed under us (ECONNREFUSED): go on

    def _drain(self) -> None:
        """Throw away what came back (a udpin peer copies its traffic to every sender)."""
        for _ in range(10_000):
            try:
                self._sock.recv(4096)
            except OSError:
                return
