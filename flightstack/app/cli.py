"""``flightstack``: the command line (also ``python -m flightstack``).

Subcommands:

* ``sitl``: a whole mission against the emulator over MAVLink or CRTP on loopback;
* ``fly``: a real flight (preflight report, explicit confirmation, mission);
* ``replay LOG``: re-run a log's decisions with another selector or model;
* ``plot LOG``: the map and trajectory of a log as a PNG;
* ``recover LOG``: rewrite a log cut short by a crash as a whole MCAP file;
* ``bench-mission``: per-decision latency of a SITL mission on one core;
* ``faults``: the fault matrix, SITL missions judged under each fault
  (``flightstack.app.faults_matrix``);
* ``linktest``: delegated to ``flightstack.app.linktest``;
* ``demo`` and ``bench`` moved to ``python -m training.demo`` and ``python -m
  training.bench_core`` (they need the emulator, which ``flightstack`` does not import);
  ``flightstack demo`` and ``flightstack bench`` say so.

SIGTERM is handled like Ctrl-C: a flying mission lands, and ``sitl`` stops its emulator.

Exit status: 0 when the mission ended landed (``sitl``, ``fly``) or the command succeeded;
1 when a mission did not end landed; 2 for configuration and usage errors.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import NoReturn

from flightstack.app.about import VersionAction
from flightstack.core.errors import FlightstackError
from flightstack.core.hints import link_kind, require_model, with_hint
from flightstack.core.profiles import DENSITIES, PROFILES
from flightstack.mission import Progress
from flightstack.mission.config import shipped_model
from flightstack.policy.registry import SELECTOR_NAMES

_DELEGATES = {
    "linktest": "flightstack.app.linktest",
    "faults": "flightstack.app.faults_matrix",
}
_MOVED = {"demo": "python -m training.demo", "bench": "python -m training.bench_core"}

# Help texts the subcommands share: unit and default of each option (argparse fills in
# %(default)s); tests/unit/app/test_cli_help.py checks every option of every command has one.
_LINK_KIND = (
    "link kind: mavlink (MAVLink over UDP) or crazyflie (CRTP over UDP); sitl opens its own "
    "loopback endpoint, a URI is for 'flightstack fly --link' (default: %(default)s)"
)
_PROFILE = (
    "world, sensor and mission set-up: paper (the reference's), default (ours) or arena "
    "(5x5 m) (default: %(default)s)"
)
_DENSITY = "forest density: 20, 40 or 80 poles on a 20x20 m world (default: %(default)s)"
_SEED = "world seed, an integer: the same seed gives the same forest (default: %(default)s)"
_SELECTOR = "frontier selection method; policy is the learned one (default: %(default)s)"
_MODEL = "ONNX policy file for --selector policy (default: %(default)s)"
_PROFILE_MODEL = (
    "ONNX policy file for --selector policy (default: the profile's shipped model, "
    "models/MODEL_CARD.md)"
)
_SPEEDUP = "emulator speed, vehicle s per wall-clock s, > 0 (default: %(default)s)"
_VERBOSE = "show INFO logs on the console (the run folder keeps them anyway)"
LIVE_DEFAULT = "127.0.0.1:8765"
"""Where ``--live`` serves the Foxglove WebSocket protocol when given without a value."""


class ProgressLine:
    """One refreshing status line on stderr (state, coverage, path length, battery)."""

    def __init__(self, period_s: float = 0.25) -> None:
        self._period = period_s
        self._next = 0.0
        self._width = 0
        self._tty = sys.stderr.isatty()

    def __call__(self, p: Progress) -> None:
        """Show ``p`` (at most every ``period_s`` of wall time)."""
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + (self._period if self._tty else 5.0)
        battery = "  --" if p.battery_frac is None else f"{p.battery_frac:4.0%}"
        text = (f"t {p.time_s:7.1f} s  {p.state.name:<14} known {p.known_fraction:6.1%}  "
                f"path {p.path_length_m:6.1f} m  battery {battery}  decisions {p.decisions:3d}"
                f"  [{p.selector}]")  # fmt: skip
        if self._tty:
            pad = " " * max(0, self._width - len(text))
            sys.stderr.write("\r" + text + pad)
            self._width = len(text)
        else:
            sys.stderr.write(text + "\n")
        sys.stderr.flush()

    def end(self) -> None:
        """Finish the line."""
        if self._tty and self._width:
            sys.stderr.write("\n")
            sys.stderr.flush()


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line that points to ``--help``."""

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE (see PROG --help)`` on stderr and exit 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _sitl_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("sitl", help="fly a mission against the emulator (no hardware)")
    p.add_argument("--link", type=link_kind, choices=("mavlink", "crazyflie"), default="mavlink",
                   help=_LINK_KIND)  # fmt: skip
    p.add_argument("--profile", choices=PROFILES,
                   help="world, sensor and mission set-up: paper, default or arena (5x5 m) "
                        "(default: the --world file's profile, else 'default')")  # fmt: skip
    p.add_argument("--density", choices=DENSITIES, default="medium", help=_DENSITY)
    p.add_argument("--seed", type=int, default=7, help=_SEED)
    p.add_argument("--selector", choices=SELECTOR_NAMES, default="policy", help=_SELECTOR)
    p.add_argument("--model", type=Path, default=None, help=_PROFILE_MODEL)
    p.add_argument("--speedup", type=float, default=10.0, help=_SPEEDUP)
    p.add_argument("--faults", type=Path,
                   help="fault-injection TOML for the emulator (flightstack/app/faults/ has "
                        "the matrix's; default: none)")  # fmt: skip
    p.add_argument("--world", type=Path,
                   help="world JSON to fly in (python -m sim_hil world; "
                        "default: the seed's)")  # fmt: skip
    p.add_argument(
        "--vehicle",
        choices=("crazyflie", "generic"),
        help="emulated airframe (default: crazyflie on CRTP, generic on MAVLink)",
    )
    p.add_argument(
        "--flight-yaw",
        choices=("path", "keep", "sweep"),
        help="heading in flight (default: the profile's): face the path, keep it, or sweep",
    )
    p.add_argument(
        "--autopilot",
        choices=("emulated", "arducopter"),
        default="emulated",
        help="emulated (sim_hil's autopilot) or arducopter (a real ArduCopter SITL binary "
        "flying sim_hil's physics; needs --link mavlink) (default: %(default)s)",
    )
    p.add_argument(
        "--arducopter",
        type=Path,
        help="ArduCopter SITL binary for --autopilot arducopter (default: $ARDUCOPTER_SITL)",
    )
    p.add_argument("--out", type=Path, help="run folder (default runs/sitl-<link>-<seed>-<time>)")
    p.add_argument("--timeout", type=float, default=300.0,
                   help="wall-clock limit of the whole run, s (default: %(default)s)")  # fmt: skip
    p.add_argument("--live", nargs="?", const=LIVE_DEFAULT, metavar="HOST:PORT",
                   help="serve the mission live to Foxglove (WebSocket; default "
                        f"{LIVE_DEFAULT} when given without a value)")  # fmt: skip
    p.add_argument(
        "--signing-key",
        type=Path,
        metavar="KEYFILE",
        help="sign the MAVLink link on both sides with this key file (32 raw bytes or 64 hex "
        "digits); the emulator then obeys only the bridge's ids",
    )
    p.add_argument("--telemetry-scale", type=float, default=1.0, metavar="N",
                   help="the emulator sends every telemetry stream at N times its rate, "
                        "1..50: a load test's flood (scripts/load_test.py) "
                        "(default: %(default)s)")  # fmt: skip
    p.add_argument("-v", "--verbose", action="store_true", help=_VERBOSE)


def _fly_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("fly", help="fly a real mission (preflight report, confirmation)")
    p.add_argument("--link", help="vehicle link URI (overrides the config file)")
    p.add_argument(
        "--mocap",
        help="mocap source URI, e.g. motioncapture:optitrack:HOST:cf1 (overrides the config file)",
    )
    p.add_argument("--config", type=Path, help="flight TOML file")
    p.add_argument("--out", type=Path, help="run folder (default: the config's log_dir/fly-<time>)")
    p.add_argument("--yes", action="store_true", help="skip the confirmation (scripted SITL use)")
    p.add_argument("--live", nargs="?", const=LIVE_DEFAULT, metavar="HOST:PORT",
                   help="serve the mission live to Foxglove (WebSocket; default "
                        f"{LIVE_DEFAULT} when given without a value)")  # fmt: skip
    p.add_argument("-v", "--verbose", action="store_true", help=_VERBOSE)


def build_parser() -> argparse.ArgumentParser:
    """The ``flightstack`` argument parser."""
    parser: argparse.ArgumentParser = OneLineParser(
        prog="flightstack", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--version", action=VersionAction)
    sub = parser.add_subparsers(dest="command", required=True)
    _sitl_parser(sub)
    _fly_parser(sub)
    r = sub.add_parser("replay", help="re-run a log's decisions through another selector")
    r.add_argument("log", type=Path, help="flight log (flight.mcap) of a sitl or fly run")
    who = r.add_mutually_exclusive_group(required=True)
    who.add_argument("--selector", choices=SELECTOR_NAMES, help="replay with this method")
    who.add_argument("--model", type=Path, help="replay with this ONNX policy file")
    r.add_argument("--json", action="store_true", help="print the report as JSON")
    pl = sub.add_parser("plot", help="PNG of a log's map and trajectory")
    pl.add_argument("log", type=Path, help="flight log (flight.mcap) of a sitl or fly run")
    pl.add_argument("--out", type=Path, help="PNG path (default: the log's path with .png)")
    rc = sub.add_parser("recover", help="rewrite a cut flight log (a crash) as a whole MCAP")
    rc.add_argument("log", type=Path, help="the flight log (.mcap)")
    rc.add_argument("--out", type=Path, help="file to write (default LOG.recovered.mcap)")
    b = sub.add_parser("bench-mission", help="per-decision latency of a SITL mission, one core")
    b.add_argument("--link", type=link_kind, choices=("mavlink", "crazyflie"), default="mavlink",
                   help=_LINK_KIND)  # fmt: skip
    b.add_argument("--seed", type=int, default=7, help=_SEED)
    b.add_argument("--selector", choices=SELECTOR_NAMES, default="policy", help=_SELECTOR)
    b.add_argument("--model", type=Path, default=Path("models/frontier_policy.onnx"), help=_MODEL)
    b.add_argument("--speedup", type=float, default=10.0, help=_SPEEDUP)
    b.add_argument("--vehicle", choices=("crazyflie", "generic"), help="emulated airframe")
    b.add_argument("--replay-repeats", type=int, default=5,
                   help="runs of each decision replayed after the flight, 0 = none "
                        "(default: %(default)s)")  # fmt: skip
    b.add_argument("--json", action="store_true", help="print the report as one JSON object")
    for name in _DELEGATES:
        sub.add_parser(name, help=f"see: flightstack {name} --help", add_help=False)
    for name, command in _MOVED.items():
        sub.add_parser(name, help=f"moved: {command}", add_help=False)
    return parser


def _run_sitl(args: argparse.Namespace) -> int:
    from flightstack.app.sitl import SitlOptions, run_sitl

    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = args.out or Path("runs") / f"sitl-{args.link}-{args.seed}-{stamp}"
    opts = SitlOptions(link=args.link, profile=_sitl_profile(args), density=args.density,
                       seed=args.seed, selector=args.selector, model=args.model,
                       speedup=args.speedup, out=out, wall_timeout_s=args.timeout,
                       vehicle=args.vehicle, live=args.live,
                       mission={"flight_yaw": args.flight_yaw} if args.flight_yaw else {},
                       autopilot=args.autopilot, arducopter=args.arducopter,
                       signing_key=args.signing_key,
                       faults=args.faults, world=args.world,
                       telemetry_scale=args.telemetry_scale)  # fmt: skip
    line = ProgressLine()
    try:
        result = run_sitl(opts, line)
    finally:
        line.end()
    s = result.summary
    print(
        f"{'LANDED' if result.landed else 'NOT LANDED'}: {s['termination_reason']}; "
        f"coverage {s['coverage']:.1%}, path {s['path_length_m']} m, "
        f"flight {s['flight_time_s']} s, collisions {s['collisions']}, wall {s['wall_time_s']} s"
    )
    if s.get("selector_note"):
        print(f"note: {s['selector_note']}")
    if "signing" in s:
        sig = s["signing"]
        print(f"signed link: refused by the bridge {sig['bridge_refused']}, "
              f"by the emulator {sig['emulator_refused']}")  # fmt: skip
    print(f"run folder: {result.run_dir}")
    return 0 if result.landed else 1


def _sitl_profile(args: argparse.Namespace) -> str:
    """``--profile``, else the ``--world`` file's profile, else ``default``."""
    if args.profile is not None:
        return str(args.profile)
    if args.world is not None:
        from flightstack.app.coverage import TrueWorld

        return TrueWorld.load(args.world).profile or "default"
    return "default"


def _delegate(name: str, argv: Sequence[str]) -> int:
    module = importlib.import_module(_DELEGATES[name])
    status = module.main(list(argv))
    return int(status or 0)


def _moved(name: str, argv: Sequence[str]) -> int:
    command = " ".join([_MOVED[name], *argv])
    print(f"error: 'flightstack {name}' moved: run {command} (it needs the train extra)",
          file=sys.stderr)  # fmt: skip
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``flightstack`` console script; returns the exit status."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    on_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if on_main else None
    try:
        if args_list and args_list[0] in _DELEGATES:
            return _delegate(args_list[0], args_list[1:])
        if args_list and args_list[0] in _MOVED:
            return _moved(args_list[0], args_list[1:])
        return _main(build_parser().parse_args(args_list))
    finally:
        if on_main:
            signal.signal(signal.SIGTERM, previous)


def _main(args: argparse.Namespace) -> int:
    verbose = getattr(args, "verbose", False)
    console = logging.StreamHandler(sys.stderr)
    console.setLevel(logging.INFO if verbose else logging.WARNING)
    console.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(console)
    root.setLevel(logging.INFO)  # run folders keep INFO logs; the console shows less
    try:
        return _dispatch(args)
    except FlightstackError as e:
        print(f"error: {with_hint(str(e), e)}", file=sys.stderr)
        return 2
    except OSError as e:  # a port in use, an unwritable --out: one line, the fix if known
        print(f"error: {with_hint(str(e), e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _check_model(args: argparse.Namespace) -> None:
    """Stop before anything starts when the model to fly or replay does not exist."""
    if args.command == "sitl" and args.selector == "policy":
        require_model(args.model or shipped_model(_sitl_profile(args)))
    elif args.command == "bench-mission" and args.selector == "policy":
        require_model(args.model)
    elif args.command == "replay" and args.model is not None:
        require_model(args.model, instead="--selector NAME")


def _terminate(signum: int, _frame: FrameType | None) -> None:
    """SIGTERM is a Ctrl-C: the mission lands and the emulator is stopped, not orphaned."""
    raise KeyboardInterrupt(f"signal {signum}")


def _dispatch(args: argparse.Namespace) -> int:
    _check_model(args)
    if args.command == "sitl":
        return _run_sitl(args)
    if args.command == "fly":
        from flightstack.app.fly import run_fly_command

        return run_fly_command(args)
    if args.command == "replay":
        from flightstack.app.replay import format_report, replay

        report = replay(args.log, selector=args.selector, model=args.model)
        print(json.dumps(report.to_dict(), indent=2) if args.json else format_report(report))
        return 0
    if args.command == "plot":
        from flightstack.app.plots import plot_log

        print(plot_log(args.log, args.out))
        return 0
    if args.command == "recover":
        from flightstack.app.flightlog import recover, recover_line

        print(recover_line(*recover(args.log, args.out)))
        return 0
    if args.command == "bench-mission":
        from flightstack.app.bench_mission import run_bench

        return run_bench(args)
    raise FlightstackError(f"unknown command {args.command!r}")
