# ruff: noqa: T201 (a command-line script: it prints its figures)
"""A whole SITL mission on a signed MAVLink link, attacked all along; prints what each side refused.

    python scripts/signed_mission.py --key KEYFILE [--out DIR] [--seed 1] [--profile arena]
        [--density low] [--rate 4]

Runs ``flightstack sitl --link mavlink --signing-key KEYFILE`` and, while it flies, sends
``--rate`` packets a second of each kind to both ends of the link: to the bridge, position
reports "from the vehicle" that are unsigned, signed with another key, or replayed (signed
with the key but stamped two minutes ago, then re-sent as they are); to the emulator, forced
DISARM commands "from the bridge" of the same three kinds, plus correctly signed ones from
foreign ids. Any of them obeyed would show (a disarm in mid-air is a crash). At the end it
prints the mission's summary line, the packets sent by kind and ``summary.json``'s
``signing`` counters. The emulator's UDP port is read from ``/proc`` (Linux).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

EPOCH_S = 1_420_070_400
MINUTE = 60 * 100_000


class _Capture:
    def __init__(self) -> None:
        self.data = b""

    def write(self, data: bytes) -> None:
        self.data = bytes(data)


def _signed(key: bytes | None, src: tuple[int, int], stamp_offset: int = 0) -> Any:
    out = _Capture()
    mav = mavlink2.MAVLink(out, *src)
    mav.out = out
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, 9
        mav.signing.timestamp = int((time.time() - EPOCH_S) * 100_000) + stamp_offset
    return mav


def _disarm(mav: Any) -> bytes:
    mav.command_long_send(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)
    return bytes(mav.out.data)


def _position(mav: Any) -> bytes:
    mav.local_position_ned_send(1000, 50.0, 50.0, -30.0, 0.0, 0.0, 0.0)
    return bytes(mav.out.data)


def _udp_ports(pid: int) -> list[int]:
    """Local UDP ports of the sockets process ``pid`` holds."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = []
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[9] in inodes:
            ports.append(int(fields[1].split(":")[1], 16))
    return ports


def _emulator_pid(out: Path) -> int | None:
    marker = str(out / "ground_truth.json")
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"sim_hil" in cmd and marker.encode() in cmd:
            return int(proc.name)
    return None


def _endpoints(out: Path, sitl: subprocess.Popen[bytes]) -> tuple[int, int] | None:
    """(bridge port, emulator port) once the emulator serves, None if the run ended first."""
    while sitl.poll() is None:
        log = out / "emulator.log"
        text = log.read_text(errors="replace") if log.exists() else ""
        pid = _emulator_pid(out)
        if "ready" in text and pid is not None:
            bridge = int(text.split("serving mavlink udpout:127.0.0.1:")[1].split()[0])
            ports = _udp_ports(pid)
            if ports:
                return bridge, ports[0]
        time.sleep(0.2)
    return None


def attack(
    key: bytes, bridge: int, emulator: int, period_s: float, sock: socket.socket
) -> Counter[str]:
    """One round: a packet of each kind to each side; returns what was sent."""
    sent: Counter[str] = Counter()
    old = -2 * MINUTE
    to_bridge = {
        "unsigned": _position(_signed(None, (1, 1))),
        "bad_signature": _position(_signed(bytes(32), (1, 1))),
        "replayed": _position(_signed(key, (1, 1), old)),
    }
    to_emulator = {
        "unsigned": _disarm(_signed(None, (255, 191))),
        "bad_signature": _disarm(_signed(bytes(32), (255, 191))),
        "replayed": _disarm(_signed(key, (255, 191), old)),
        "foreign_sender": _disarm(_signed(key, (200, 1))),
    }
    for kind, packet in to_bridge.items():
        sock.sendto(packet, ("127.0.0.1", bridge))
        sent[f"bridge {kind}"] += 1
    for kind, packet in to_emulator.items():
        sock.sendto(packet, ("127.0.0.1", emulator))
        sent[f"emulator {kind}"] += 1
    time.sleep(period_s)
    return sent


def main(argv: list[str] | None = None) -> int:
    """Entry point; see the module docstring."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--key", type=Path, required=True, help="signing key file (raw or hex)")
    p.add_argument("--out", type=Path, default=Path("runs/signed_mission"))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--profile", default="arena")
    p.add_argument("--density", default="low")
    p.add_argument("--rate", type=float, default=4.0, help="attack rounds per second")
    args = p.parse_args(argv)
    raw = args.key.read_bytes()
    key = raw if len(raw) == 32 else bytes.fromhex(raw.decode().strip())
    cmd = [sys.executable, "-m", "flightstack", "sitl", "--link", "mavlink", "--profile",
           args.profile, "--density", args.density, "--seed", str(args.seed),
           "--signing-key", str(args.key), "--out", str(args.out)]  # fmt: skip
    sitl = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    sent: Counter[str] = Counter()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        ends = _endpoints(args.out, sitl)
        while ends is not None and sitl.poll() is None:
            sent += attack(key, ends[0], ends[1], 1.0 / args.rate, sock)
    stdout = sitl.communicate()[0].decode(errors="replace")
    print(stdout.strip())
    print(f"sent: {dict(sorted(sent.items()))}")
    summary = json.loads((args.out / "summary.json").read_text())
    print(f"summary signing: {json.dumps(summary.get('signing'))}")
    return sitl.returncode or 0


if __name__ == "__main__":
    sys.exit(main())
