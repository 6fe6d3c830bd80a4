"""Command line of the emulator.

``python -m sim_hil serve``: play one vehicle in one world over real wire protocols::

    python -m sim_hil serve --profile default --density medium --seed 7
        --mavlink udpout:127.0.0.1:14550 --crtp udp://127.0.0.1:19850 [--can virtual:ch0]
        [--mocap udp://127.0.0.1:15000] [--signing-key KEYFILE] [--accept-from SYS:COMP]
        [--speedup 10] [--faults faults.toml] [--world world.json]
        [--autopilot arducopter|px4|crazyflie] [--ground-truth PATH] [--duration S]
        [--parent-pid PID] [--telemetry-scale N]

``--mavlink`` may be repeated. ``--mocap`` streams the emulator's own mocap frames (noise,
latency and dropouts as configured) to a ``simmocap:udp://HOST:PORT`` listener.
``--signing-key`` turns on MAVLink 2 signing on every ``--mavlink`` endpoint: a file holding
the 32-byte secret raw or as 64 hex digits (or, less privately, the 64 hex digits themselves);
the key is never printed or logged. Unsigned, badly signed and replayed packets are then
dropped and counted (``unsigned``, ``bad_signature``, ``replayed`` in the ``stats`` line).
``--accept-from SYS:COMP`` handles MAVLink packets from that one sender only (the others are
counted as ``foreign_sender``).

Standard output is machine-readable, one line each, flushed:

* ``serving KIND ENDPOINT`` per endpoint, with the port really bound (so port 0 picks a free
  one): ``serving mavlink udpin:127.0.0.1:45123``, ``serving crtp udp://127.0.0.1:41234``,
  ``serving can dronecan:virtual:ch0#42``, ``serving mocap udp://127.0.0.1:15000`` (the
  destination);
* ``world ...``: the world and vehicle, then ``ready`` once every endpoint is up and the loop
  starts;
* at the end ``stopped at t=...``, then ``stats KIND ENDPOINT {json}`` per endpoint (its
  counters: malformed input, handler errors, frames sent...).

``--telemetry-scale N`` sends every MAVLink stream and CRTP log block at N times its rate
(default or requested): real extra messages on the wire, for a load test
(``scripts/load_test.py``).

``--parent-pid`` ties the emulator's life to the process that started it: it stops (as on
SIGTERM) when that process dies, even by ``kill -9`` (``sim_hil.lifeline``). SIGINT and
SIGTERM stop the loop cleanly; the ground truth (trajectory, collisions, events) is
then written to ``--ground-truth``. ``--speedup 0`` runs as fast as possible (lockstep with the
clients' own pace is then the clients' job).

``python -m sim_hil world --profile P --density D --seed S --out world.json``: write a world;
``--format sdf --out forest.sdf`` writes it as a Gazebo world instead (``sim_hil.world_sdf``),
``--world world.json`` converts a world file (a run folder's, say) instead of generating one.

``python -m sim_hil physics --autopilot arducopter --world world.json [--port 9002] ...``: be
the physics of a real ArduCopter SITL over its JSON interface (``sim_hil.json_server``).
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any, NamedTuple, Protocol
from urllib.parse import urlparse

import numpy as np

from flightstack.core.errors import ConfigError, FlightstackError
from flightstack.core.hints import with_hint
from flightstack.core.profiles import DENSITIES, PROFILES
from sim_hil import json_server
from sim_hil.autopilot import AutopilotConfig, AutopilotKind
from sim_hil.faults import FaultConfig
from sim_hil.lifeline import watch_parent
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.vehicle_sensors import RangeSamplerConfig
from sim_hil.world import World, world_for_seed
from sim_hil.world_sdf import save_sdf

_SIM_SEED_SALT = 0x51A7
SIGNING_KEY_BYTES = 32
_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")


class _Endpoint(Protocol):
    """What ``serve`` reports of a server."""

    @property
    def endpoint(self) -> str:
        """The served URL, bound port filled in."""
        ...

    @property
    def stats(self) -> dict[str, int]:
        """The server's counters."""
        ...


class Served(NamedTuple):
    """One endpoint ``serve`` runs: its kind (``mavlink``, ``crtp``, ``can``, ``mocap``)."""

    kind: str
    server: _Endpoint

    def line(self) -> str:
        """``serving KIND ENDPOINT``."""
        return f"serving {self.kind} {self.server.endpoint}"

    def stats_line(self) -> str:
        """``stats KIND ENDPOINT {json counters}``."""
        stats: dict[str, Any] = dict(self.server.stats)
        return f"stats {self.kind} {self.server.endpoint} {json.dumps(stats, sort_keys=True)}"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim_hil", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("serve", help="emulate a vehicle over MAVLink / CRTP / CAN")
    _world_args(s)
    s.add_argument("--world", type=Path, help="load this world file instead of generating one")
    s.add_argument(
        "--mavlink",
        action="append",
        default=[],
        help="pymavlink URL to serve, e.g. udpout:127.0.0.1:14550 (repeatable; default: none)",
    )
    s.add_argument(
        "--crtp",
        help="CRTP-over-UDP endpoint to serve, udp://HOST:PORT (port 0: a free one; default: none)",
    )
    s.add_argument("--can", help="DroneCAN range node bus, e.g. virtual:ch0 (default: none)")
    s.add_argument("--mocap", help="send the mocap frames to udp://HOST:PORT (simmocap: listens)")
    s.add_argument(
        "--signing-key",
        metavar="KEYFILE",
        help="MAVLink 2 signing key: a file with 32 raw bytes or 64 hex digits (or the hex)",
    )
    s.add_argument(
        "--accept-from",
        metavar="SYS:COMP",
        help="MAVLink: handle packets only from this system:component id (e.g. 255:191)",
    )
    s.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        help="vehicle s per wall-clock s, 0 = as fast as possible (default: %(default)s)",
    )
    s.add_argument("--faults", type=Path, help="fault-injection TOML file")
    s.add_argument(
        "--telemetry-scale",
        type=float,
        default=1.0,
        metavar="N",
        help="send every telemetry stream (MAVLink streams, CRTP log blocks) at N times its "
        "rate, 1..50: a load test's flood (default: %(default)s)",
    )
    s.add_argument(
        "--autopilot",
        choices=[k.value for k in AutopilotKind],
        help="autopilot to emulate (default: crazyflie with only --crtp, else arducopter)",
    )
    s.add_argument(
        "--vehicle",
        choices=["crazyflie", "generic"],
        help="airframe parameters (default: crazyflie for the crazyflie autopilot, else generic)",
    )
    s.add_argument("--lidar", action="store_true", help="fit the optional 360-degree lidar")
    s.add_argument("--no-internal-mocap", action="store_true", help="only client mocap/extpos")
    s.add_argument(
        "--stock-firmware",
        action="store_true",
        help="a Crazyflie without the project's onboard link-watchdog app (linkwd: a lost link "
        "stops the motors after 2 s) (default: the app is flashed, off until enabled)",
    )
    s.add_argument("--ground-truth", type=Path, help="write the ground truth JSON here on exit")
    s.add_argument(
        "--duration",
        type=float,
        help="stop after this much vehicle time, s (default: run until SIGINT/SIGTERM)",
    )
    s.add_argument(
        "--parent-pid",
        type=int,
        help="stop cleanly as soon as this process (our parent) is gone (see sim_hil.lifeline; "
        "default: none)",
    )
    w = sub.add_parser("world", help="generate a world file (JSON, or SDF for Gazebo)")
    _world_args(w)
    w.add_argument("--out", type=Path, required=True, help="output world file path")
    w.add_argument(
        "--format",
        choices=("json", "sdf"),
        default="json",
        help="json: our world file; sdf: a Gazebo world (default: %(default)s)",
    )
    w.add_argument("--world", type=Path, help="convert this world file instead of generating one")
    ph = sub.add_parser("physics", help="be the physics of a real autopilot (ArduPilot JSON)")
    _world_args(ph)
    json_server.add_arguments(ph)
    return p


def _world_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--profile",
        choices=PROFILES,
        default="default",
        help="world profile (default: %(default)s)",
    )
    p.add_argument(
        "--density", choices=DENSITIES, default="medium", help="pole density (default: %(default)s)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="world seed, an integer (default: %(default)s)"
    )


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
        autopilot_config=AutopilotConfig(onboard_apps=() if args.stock_firmware else ("linkwd",)),
    )
    rng = np.random.default_rng([args.seed, _SIM_SEED_SALT])
    return Simulator(world, config, rng)


def load_signing_key(spec: str) -> bytes:
    """The 32-byte MAVLink signing secret named by ``--signing-key``.

    Args:
        spec: A file holding 32 raw bytes or 64 hex digits (surrounding whitespace allowed),
            or the 64 hex digits themselves.

    Raises:
        ConfigError: Neither a readable key file nor 64 hex digits (the value is not echoed
            when it might be a key).
    """
    path = Path(spec)
    if path.is_file():
        data = path.read_bytes()
        if len(data) == SIGNING_KEY_BYTES:
            return data
        text = data.strip()
        if _HEX_KEY.fullmatch(text.decode("ascii", errors="replace")):
            return bytes.fromhex(text.decode("ascii"))
        raise ConfigError(
            f"--signing-key file {spec}: need {SIGNING_KEY_BYTES} raw bytes or 64 hex digits, "
            f"found {len(data)} bytes"
        )
    if _HEX_KEY.fullmatch(spec):
        return bytes.fromhex(spec)
    shown = "the value given" if re.fullmatch(r"[0-9a-fA-F]+", spec) else repr(spec)
    raise ConfigError(f"--signing-key: {shown} is neither a key file nor 64 hex digits")


def parse_accept_from(spec: str) -> tuple[int, int]:
    """``--accept-from SYS:COMP`` as (system id, component id).

    Raises:
        ConfigError: Not two integers in 0..255 joined by a colon.
    """
    sys_s, sep, comp_s = spec.partition(":")
    try:
        ids = (int(sys_s), int(comp_s))
    except ValueError:
        ids = (-1, -1)
    if not sep or not all(0 <= i <= 255 for i in ids):
        raise ConfigError(f"--accept-from must be SYS:COMP with ids in 0..255, got {spec!r}")
    return ids


def add_servers(sim: Simulator, args: argparse.Namespace) -> list[Served]:
    """Create the requested servers (imported lazily), add them to ``sim``, return them."""
    served: list[Served] = []
    ap = sim.autopilot
    key = load_signing_key(args.signing_key) if args.signing_key else None
    if key is not None and not args.mavlink:
        raise ConfigError("--signing-key needs a --mavlink endpoint")
    accept = parse_accept_from(args.accept_from) if getattr(args, "accept_from", None) else None
    if accept is not None and not args.mavlink:
        raise ConfigError("--accept-from needs a --mavlink endpoint")
    for url in args.mavlink:
        from sim_hil.servers.mavlink_config import MavlinkServerConfig
        from sim_hil.servers.mavlink_server import MavlinkServer

        mav = MavlinkServer(
            ap,
            url,
            sim.server_rng(),
            sim.link_faults("mavlink"),
            signing_key=key,
            config=MavlinkServerConfig(accept_from=accept, telemetry_scale=args.telemetry_scale),
        )
        sim.add_server(mav)
        served.append(Served("mavlink", mav))
    if args.crtp:
        from sim_hil.servers.crtp_server import CrtpServer

        host, port = _crtp_endpoint(args.crtp)
        crtp = CrtpServer(ap, host, port, sim.server_rng(), sim.link_faults("crtp"),
                          telemetry_scale=args.telemetry_scale)  # fmt: skip
        sim.add_server(crtp)
        served.append(Served("crtp", crtp))
    if args.can:
        from sim_hil.servers.can_node import CanRangeNode

        node = CanRangeNode(ap, args.can, sim.server_rng(), sim.link_faults("can"))
        sim.add_server(node)
        served.append(Served("can", node))
    if args.mocap:
        from sim_hil.servers.mocap_stream import MocapStream

        stream = MocapStream(args.mocap)
        sim.add_server(stream)
        sim.add_mocap_listener(stream.publish)
        served.append(Served("mocap", stream))
    return served


def _serve(args: argparse.Namespace) -> int:
    sim = build_simulator(args)
    stop = threading.Event()

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    if args.parent_pid is not None:
        watch_parent(args.parent_pid, stop)
    served: list[Served] = []
    try:
        served = add_servers(sim, args)
        for endpoint in served:
            print(endpoint.line(), flush=True)
        w = sim.world
        print(f"world {w.profile}/{w.density} seed {w.seed}: {w.n_poles} poles, start "
              f"({w.start.x:.2f}, {w.start.y:.2f}); autopilot {sim.config.autopilot.value}, "
              f"vehicle {sim.vehicle.name}", flush=True)  # fmt: skip
        speedup = None if args.speedup == 0 else args.speedup
        print("ready", flush=True)
        stats = sim.run(speedup=speedup, until_s=args.duration, stop_event=stop)
        print(f"stopped at t={sim.time_s:.2f} s, real-time factor {stats.real_time_factor:.1f}",
              flush=True)  # fmt: skip
    finally:
        for endpoint in served:
            print(endpoint.stats_line(), flush=True)
        sim.close()
        if args.ground_truth is not None:
            sim.write_ground_truth(args.ground_truth)
            print(f"ground truth written to {args.ground_truth}", flush=True)
    return 0


def _world(args: argparse.Namespace) -> int:
    if args.world is not None:
        world = World.load(args.world)
    else:
        world = world_for_seed(args.profile, args.density, args.seed)
    if args.format == "sdf":
        save_sdf(world, args.out)
    else:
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
        if args.command == "physics":
            return json_server.run_physics(args)
        return _serve(args)
    except FlightstackError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a port in use gets its fix: one line, no traceback
        print(f"error: {with_hint(str(e), e)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    # Servers log the errors they catch (handler_error...) to stderr; stdout stays parseable.
    logging.basicConfig(stream=sys.stderr, level=logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")  # fmt: skip
    sys.exit(main())
