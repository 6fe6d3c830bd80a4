"""``python -m sim_hil physics``: the JSON physics backend of a real ArduCopter SITL.

::

    python -m sim_hil physics --autopilot arducopter --world world.json [--seed 7]
        [--port 9002] [--mocap udp://127.0.0.1:15000] [--faults faults.toml]
        [--vehicle generic] [--thrust-expo 0.65] [--ground-truth PATH] [--duration S]

Start ArduCopter with ``--model JSON:127.0.0.1 --sim-port-out PORT``: it sends a servo packet
per physics frame to the port this binds (``--port 0`` picks a free one) and waits for our
reply, so the pair runs in lockstep as fast as both can (ArduCopter's ``--speedup`` caps it).
Standard output, one line each, flushed: ``serving json udp://127.0.0.1:PORT``, ``serving
mocap udp://...`` with ``--mocap``, the ``world ...`` line, ``ready``; at the end ``stopped at
t=... s`` and ``stats json ... {json}`` (frames, frames per wall second, resends, malformed
packets). SIGINT and SIGTERM stop it; the ground truth is then written to ``--ground-truth``.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import sys
import threading
import time
from types import FrameType
from typing import Any

import numpy as np

from flightstack.core.errors import ConfigError
from sim_hil.faults import FaultConfig
from sim_hil.json_physics import JsonPhysics, PhysicsConfig
from sim_hil.json_protocol import decode_servo_packet
from sim_hil.world import World, world_for_seed

AUTOPILOTS = ("arducopter",)
_PHYSICS_SEED_SALT = 0x15A0
_RECV_TIMEOUT_S = 0.2
_MAX_PACKET = 1024


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``physics`` subcommand's options (world options are added by the caller)."""
    p.add_argument("--autopilot", choices=AUTOPILOTS, default="arducopter",
                   help="the autopilot whose JSON interface to serve "
                        "(default: %(default)s)")  # fmt: skip
    p.add_argument("--world", help="load this world file instead of generating one")
    p.add_argument(
        "--host", default="127.0.0.1", help="address to bind, loopback (default: %(default)s)"
    )
    p.add_argument(
        "--port",
        type=int,
        default=9002,
        help="UDP port for servo packets, 0: a free one (default: %(default)s)",
    )
    p.add_argument("--mocap", help="send the mocap frames to udp://HOST:PORT (simmocap: listens)")
    p.add_argument("--faults", help="fault-injection TOML file (wind, sensors, mocap, battery)")
    p.add_argument("--vehicle", choices=["generic", "crazyflie"], default="generic",
                   help="emulated airframe (default: %(default)s)")  # fmt: skip
    p.add_argument("--thrust-expo", type=float, default=0.65,
                   help="the autopilot's MOT_THST_EXPO, motor thrust curve "
                        "(default: %(default)s)")  # fmt: skip
    p.add_argument("--ground-truth", help="write the ground truth JSON here on exit")
    p.add_argument("--duration", type=float, help="stop after this much physics time, s")


def build_physics(args: argparse.Namespace) -> JsonPhysics:
    """The physics the ``physics`` arguments describe."""
    world = (
        World.load(args.world)
        if args.world
        else world_for_seed(args.profile, args.density, args.seed)
    )
    faults = FaultConfig.load(args.faults) if args.faults else FaultConfig()
    config = PhysicsConfig(vehicle=args.vehicle, profile=world.profile,
                           thrust_expo=args.thrust_expo, faults=faults)  # fmt: skip
    return JsonPhysics(world, config, np.random.default_rng([args.seed, _PHYSICS_SEED_SALT]))


class PhysicsServer:
    """The UDP side: one reply per servo packet, to the address it came from."""

    def __init__(self, physics: JsonPhysics, host: str, port: int) -> None:
        if not 0 <= port <= 65535:
            raise ConfigError(f"--port must be in 0..65535, got {port}")
        self.physics = physics
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise ConfigError(f"cannot bind UDP {host}:{port} for servo packets: {e}") from e
        self.sock.settimeout(_RECV_TIMEOUT_S)
        self.malformed = 0
        self.polls: list[Any] = []
        self.wall_s = 0.0

    @property
    def endpoint(self) -> str:
        """``udp://HOST:PORT`` with the port really bound."""
        host, port = self.sock.getsockname()[:2]
        return f"udp://{host}:{port}"

    def serve(self, stop: threading.Event, until_s: float | None = None) -> None:
        """Answer servo packets until ``stop`` is set or physics time reaches ``until_s``."""
        phys, sock, polls = self.physics, self.sock, self.polls
        start = None
        while not stop.is_set() and (until_s is None or phys.time_s < until_s):
            try:
                data, addr = sock.recvfrom(_MAX_PACKET)
            except TimeoutError:
                continue
            packet = decode_servo_packet(data)
            if packet is None:
                self.malformed += 1
                continue
            if start is None:
                start = time.monotonic()
            sock.sendto(phys.frame(packet), addr)
            for poll in polls:
                poll(phys.time_s)
        if start is not None:
            self.wall_s = time.monotonic() - start

    def stats(self) -> dict[str, Any]:
        """Frames, frames per wall second, resends, malformed packets, real-time factor."""
        p, wall = self.physics, self.wall_s
        return {
            "frames": p.frames,
            "frames_per_s": round(p.frames / wall, 1) if wall > 0 else None,
            "real_time_factor": round(p.time_s / wall, 2) if wall > 0 else None,
            "resends": p.resends,
            "malformed": self.malformed,
        }

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


def say(line: str) -> None:
    """One machine-readable line on standard output, flushed (launchers wait for them)."""
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def run_physics(args: argparse.Namespace) -> int:
    """The ``physics`` subcommand; returns the exit status."""
    physics = build_physics(args)
    server = PhysicsServer(physics, args.host, args.port)
    stop = threading.Event()

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    stream = None
    try:
        say(f"serving json {server.endpoint}")
        if args.mocap:
            from sim_hil.servers.mocap_stream import MocapStream

            stream = MocapStream(args.mocap)
            physics.add_mocap_listener(stream.publish)
            server.polls.append(stream.poll)
            say(f"serving mocap {stream.endpoint}")
        w = physics.world
        say(f"world {w.profile}/{w.density} seed {w.seed}: {w.n_poles} poles, start "
            f"({w.start.x:.2f}, {w.start.y:.2f}); autopilot {args.autopilot} (JSON physics), "
            f"vehicle {physics.vehicle.name}")  # fmt: skip
        say("ready")
        server.serve(stop, args.duration)
        say(f"stopped at t={physics.time_s:.2f} s")
    finally:
        stats = server.stats()
        say(f"stats json {server.endpoint} {json.dumps(stats, sort_keys=True)}")
        server.close()
        if stream is not None:
            stream.close()
        if args.ground_truth:
            physics.write_ground_truth(args.ground_truth, stats["real_time_factor"])
            say(f"ground truth written to {args.ground_truth}")
    return 0
