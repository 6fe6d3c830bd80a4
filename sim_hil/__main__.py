"""Command line of the emulator.

``python -m sim_hil serve``: play one vehicle in one world over real wire protocols::

    python -m sim_hil serve --profile default --density medium --seed 7
        --mavlink udpout:127.0.0.1:14550 --crtp udp://127.0.0.1:19850 [--can virtual:ch0]
        [--speedup 10] [--faults faults.toml] [--world world.json]
        [--autopilot arducopter|px4|crazyflie] [--ground-truth PATH] [--duration S]

``--mavlink`` may be repeated. Each endpoint served is printed on its own line
(``mavlink udpout:127.0.0.1:14550``). SIGINT and SIGTERM stop the loop cleanly; the ground
truth (trajectory, collisions, events) is then written to ``--ground-truth``. ``--speedup 0``
runs as fast as possible (lockstep with the clients' own pace is then the clients' job).

``python -m sim_hil world --profile P --density D --seed S --out world.json``: write a world.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from urllib.parse import urlparse

import numpy as np

from flightstack.core.errors import ConfigError, FlightstackError
from flightstack.core.profiles import DENSITIES, PROFILES
from sim_hil.autopilot import AutopilotKind
from sim_hil.faults import FaultConfig
from sim_hil.simulator import Server, SimConfig, Simulator
from sim_hil.vehicle_sensors import RangeSamplerConfig
from sim_hil.world import World, world_for_seed

_SIM_SEED_SALT = 0x51A7


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim_hil", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("serve", help="emulate a vehicle over MAVLink / CRTP / CAN")
    _world_args(s)
    s.add_argument("--world", type=Path, help="load this world file instead of generating one")
    s.add_argument("--mavlink", action="append", default=[], help="pymavlink URL (repeatable)")
    s.add_argument("--crtp", help="CRTP-over-UDP endpoint, udp://HOST:PORT")
    s.add_argument("--can", help="DroneCAN range node bus, e.g. virtual:ch0")
    s.add_argument("--speedup", type=float, default=1.0, help="vehicle s per wall s (0 = max)")
    s.add_argument("--faults", type=Path, help="fault-injection TOML file")
    s.add_argument("--autopilot", choices=[k.value for k in AutopilotKind])
    s.add_argument("--vehicle", choices=["crazyflie", "generic"], help="airframe parameters")
    s.add_argument("--lidar", action="store_true", help="fit the optional 360-degree lidar")
    s.add_argument("--no-internal-mocap", action="store_true", help="only client mocap/extpos")
    s.add_argument("--ground-truth", type=Path, help="write the ground truth JSON here on exit")
    s.add_argument("--duration", type=float, help="stop after this much vehicle time, s")
    w = sub.add_parser("world", help="generate a world file")
    _world_args(w)
    w.add_argument("--out", type=Path, required=True, help="output JSON path")
    return p


def _world_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", choices=PROFILES, default="default")
    p.add_argument("--density", choices=DENSITIES, default="medium")
    p.add_argument("--seed", type=int, default=0)


def _kind(args: argparse.Namespace) -> AutopilotKind:
    if args.autopilot is not None:
        return AutopilotKind(args.autopilot)
    if args.crtp and not args.mavlink:
        return AutopilotKind.CRAZYFLIE
    return AutopilotKind.ARDUCOPTER


def _crtp_endpoint(url: str) -> tuple[str, int]:
    parsed = urlparse(url)
    if parsed.scheme != "udp" or not parsed.hostname or parsed.port is None:
        raise ConfigError(f"--crtp must look like udp://127.0.0.1:19850, got {url!r}")
    return parsed.hostname, parsed.port


def build_simulator(args: argparse.Namespace) -> Simulator:
    """The simulator described by the ``serve`` arguments (no servers yet)."""
    world = (
        World.load(args.world)
        if args.world
        else world_for_seed(args.profile, args.density, args.seed)
    )
    faults = FaultConfig.load(args.faults) if args.faults else FaultConfig()
    config = SimConfig(
        autopilot=_kind(args),
        vehicle=args.vehicle,
        profile=world.profile,  # sensor models follow the world's profile
        internal_mocap=not args.no_internal_mocap,
        faults=faults,
        ranges=RangeSamplerConfig(lidar=args.lidar),
    )
    rng = np.random.default_rng([args.seed, _SIM_SEED_SALT])
    return Simulator(world, config, rng)


def add_servers(sim: Simulator, args: argparse.Namespace) -> list[str]:
    """Create the requested servers (imported lazily) and return their endpoint lines."""
    lines: list[str] = []
    ap = sim.autopilot
    for url in args.mavlink:
        from sim_hil.servers.mavlink_server import MavlinkServer

        server: Server = MavlinkServer(ap, url, sim.server_rng(), sim.link_faults("mavlink"))
        sim.add_server(server)
        lines.append(f"mavlink {url}")
    if args.crtp:
        from sim_hil.servers.crtp_server import CrtpServer

        host, port = _crtp_endpoint(args.crtp)
        sim.add_server(CrtpServer(ap, host, port, sim.server_rng(), sim.link_faults("crtp")))
        lines.append(f"crtp udp://{host}:{port}")
    if args.can:
        from sim_hil.servers.can_node import CanRangeNode

        node = CanRangeNode(ap, args.can, sim.server_rng(), sim.link_faults("can"))
        sim.add_server(node)
        lines.append(f"can {getattr(node, 'endpoint', args.can)}")
    return lines


def _serve(args: argparse.Namespace) -> int:
    sim = build_simulator(args)
    stop = threading.Event()

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    try:
        for line in add_servers(sim, args):
            print(line, flush=True)
        w = sim.world
        print(f"world {w.profile}/{w.density} seed {w.seed}: {w.n_poles} poles, start "
              f"({w.start.x:.2f}, {w.start.y:.2f}); autopilot {sim.config.autopilot.value}, "
              f"vehicle {sim.vehicle.name}", flush=True)  # fmt: skip
        speedup = None if args.speedup == 0 else args.speedup
        stats = sim.run(speedup=speedup, until_s=args.duration, stop_event=stop)
        print(f"stopped at t={sim.time_s:.2f} s, real-time factor {stats.real_time_factor:.1f}",
              flush=True)  # fmt: skip
    finally:
        sim.close()
        if args.ground_truth is not None:
            sim.write_ground_truth(args.ground_truth)
            print(f"ground truth written to {args.ground_truth}", flush=True)
    return 0


def _world(args: argparse.Namespace) -> int:
    world = world_for_seed(args.profile, args.density, args.seed)
    world.save(args.out)
    print(f"wrote {args.out}: {world.n_poles} poles, start ({world.start.x:.2f}, "
          f"{world.start.y:.2f})")  # fmt: skip
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "world":
            return _world(args)
        return _serve(args)
    except FlightstackError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
