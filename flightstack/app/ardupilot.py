"""``flightstack sitl --autopilot arducopter``: a mission flown by the real ArduCopter firmware.

The same mission as ``flightstack.app.sitl``, with a real ArduCopter SITL binary as the
autopilot instead of ``sim_hil``'s emulation, and ``sim_hil``'s world, dynamics, rangefinders
and mocap as its physics:

1. ``python -m sim_hil world`` writes the seed's world, the shipped parameter files
   (``ardupilot_params/*.parm``: frame, external navigation, rangefinders, stream rates,
   arming checks) are copied into the run folder;
2. ``python -m sim_hil physics`` (``sim_hil.json_server``) binds a free UDP port for
   ArduPilot's servo packets and streams mocap frames to a second one;
3. ``arducopter -w --model JSON:127.0.0.1 --sim-port-out PORT --base-port TCP --speedup S
   --defaults ...`` runs in the run folder (eeprom, logs); both children run in their own
   process groups (sessions), so stopping a group stops everything they started;
4. the MAVLink bridge connects to ArduPilot's SERIAL0 (TCP), the mocap relay forwards the
   emulated mocap frames to it as VISION_POSITION_ESTIMATE (EKF3 external navigation, as in
   an indoor flight), and the executive flies the mission on the vehicle's clock; the ranges
   it maps are ArduPilot's own DISTANCE_SENSOR messages;
5. on exit, Ctrl-C or failure: relay and link closed, ArduCopter's group gets SIGTERM, the
   physics' group SIGINT (it writes ``ground_truth.json``), SIGKILL after a timeout.

The binary is ``--arducopter PATH`` or ``$ARDUCOPTER_SITL``; nothing of ArduPilot ships here.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flightstack.app.wiring import Closeable, open_mocap, start_mocap_relay
from flightstack.core.errors import ConfigError, FlightstackError
from flightstack.mission import MissionConfig
from flightstack.transport.vehicle import Vehicle

if TYPE_CHECKING:
    from flightstack.app.sitl import SitlOptions

logger = logging.getLogger(__name__)

ENV_VAR = "ARDUCOPTER_SITL"
PARAM_FILES = (
    "frame.parm",
    "extnav.parm",
    "rangefinders.parm",
    "streams.parm",
    "arming.parm",
    "guided.parm",
)
HOME = (47.397742, 8.545594, 488.0)
"""SITL home (lat, lon, alt AMSL): the MAVLink bridge's default EKF origin, so the origin it
sends with the first mocap pose is ArduPilot's home and local frames agree."""
BUILD_HINT = (
    "build ArduCopter SITL from ArduPilot's source (https://github.com/ArduPilot/ardupilot): "
    "./waf configure --board sitl && ./waf copter, then pass --arducopter "
    "build/sitl/bin/arducopter or set ARDUCOPTER_SITL to it"
)
MOCAP_RELAY_RATE_HZ = 200.0
"""Host-time polling rate of the mocap relay (a 10x SITL then gets 20 Hz of vehicle time)."""
PREFLIGHT_TIMEOUT_S = 120.0
"""Vehicle time the mission's PREFLIGHT waits for ArduPilot's EKF (aligned after about 20 s
on external navigation, 41 s on GPS), s."""
_LISTEN_GRACE_S = 0.3
_SERVING = re.compile(r"serving json udp://[\d.]+:(\d+)")


def find_arducopter(path: str | Path | None) -> Path:
    """The ArduCopter SITL binary: ``path``, else ``$ARDUCOPTER_SITL``.

    Raises:
        ConfigError: Neither names an executable file (the message says how to build one).
    """
    spec = str(path) if path is not None else os.environ.get(ENV_VAR, "")
    if not spec:
        raise ConfigError(f"no ArduCopter SITL binary given (--arducopter or ${ENV_VAR}); "
                          f"{BUILD_HINT}")  # fmt: skip
    binary = Path(spec).expanduser()
    if not binary.is_file() or not os.access(binary, os.X_OK):
        raise ConfigError(f"ArduCopter SITL binary {binary} is not an executable file; "
                          f"{BUILD_HINT}")  # fmt: skip
    return binary


def copy_param_files(run_dir: Path) -> list[Path]:
    """Copy the shipped parameter files into ``run_dir``; their paths, in load order."""
    folder = resources.files("flightstack.app").joinpath("ardupilot_params")
    out = []
    for name in PARAM_FILES:
        target = run_dir / name
        target.write_text(folder.joinpath(name).read_text(encoding="utf-8"), encoding="utf-8")
        out.append(target)
    return out


def defaults_arg(params: list[Path]) -> str:
    """ArduCopter's ``--defaults`` value: the files' absolute paths, comma-separated.

    ArduCopter runs in the run folder, so a path relative to ours (``flightstack sitl --out
    runs/x``) would not be found there ("PANIC: Failed to load defaults").
    """
    return ",".join(str(p.resolve()) for p in params)


def free_tcp_base(attempts: int = 50) -> int:
    """A TCP port P with P, P + 2 and P + 3 free on 127.0.0.1 (ArduPilot's SERIAL0..2)."""
    for _ in range(attempts):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            base = int(s.getsockname()[1])
        if base + 3 <= 65535 and all(_tcp_free(base + k) for k in (0, 2, 3)):
            return base
    raise FlightstackError("no free loopback TCP ports for ArduPilot's serial ports")


def _tcp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


class GroupProcess:
    """A child in its own session; ``stop`` signals its whole process group."""

    def __init__(self, name: str, cmd: list[str], log_path: Path, cwd: Path) -> None:
        self.name = name
        self.log_path = log_path
        logger.info("%s: %s", name, " ".join(cmd))
        self._log = log_path.open("wb")
        try:
            self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, cwd=cwd,
                                         start_new_session=True)  # fmt: skip
        except OSError as e:
            self._log.close()
            raise FlightstackError(f"cannot start {name} ({cmd[0]}): {e}") from e

    def text(self) -> str:
        """Its log so far."""
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def tail(self, lines: int = 5) -> str:
        """The last lines of its log, on one line."""
        return " | ".join(self.text().strip().splitlines()[-lines:])

    def wait_for(self, pattern: re.Pattern[str], timeout_s: float) -> re.Match[str]:
        """Wait until its log matches ``pattern``.

        Raises:
            FlightstackError: It exited first, or the timeout passed.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = pattern.search(self.text())
            if found:
                return found
            if self.proc.poll() is not None:
                code = self.proc.returncode
                raise FlightstackError(f"{self.name} exited ({code}): {self.tail()}")
            time.sleep(0.05)
        raise FlightstackError(f"{self.name} not ready after {timeout_s:.0f} s: {self.tail()}")

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> int | None:
        """Signal the group, then SIGKILL it after ``timeout_s``; the exit status."""
        proc = self.proc
        with contextlib.suppress(ProcessLookupError):
            if proc.poll() is None:
                os.killpg(proc.pid, sig)
                try:
                    proc.wait(timeout=timeout_s)
                except subprocess.TimeoutExpired:
                    logger.warning("%s ignored signal %d; killing its group", self.name, sig)
            os.killpg(proc.pid, signal.SIGKILL)  # children it left behind, if any
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=timeout_s)
        self._log.close()
        return proc.returncode


class ArduPilotStack:
    """Physics backend + ArduCopter SITL for one run; the link URI the bridge connects to.

    Use as a context manager: everything started is stopped on exit, whatever happened.
    """

    def __init__(self, opts: SitlOptions, run_dir: Path, world_path: Path) -> None:
        self.opts = opts
        self.run_dir = run_dir
        self.world_path = world_path
        self.binary = find_arducopter(opts.arducopter)
        self.mocap_port = 0
        self.tcp_port = 0
        self._procs: list[tuple[GroupProcess, int]] = []
        self._closers: list[Closeable] = []

    @property
    def uri(self) -> str:
        """The MAVLink link of ArduPilot's SERIAL0."""
        return f"mavlink:tcp:127.0.0.1:{self.tcp_port}"

    @property
    def vehicle_opts(self) -> dict[str, Any]:
        """Bridge options: mocap goes out as VISION_POSITION_ESTIMATE."""
        return {"mocap_message": "vision_position_estimate"}

    def start(self, ready_timeout_s: float = 60.0) -> None:
        """Start the physics, then ArduCopter (which waits for the bridge on SERIAL0)."""
        from flightstack.app.sitl import free_udp_port

        self.mocap_port = free_udp_port()
        physics = GroupProcess("sim_hil physics", self._physics_cmd(), self.run_dir / "physics.log",
                               Path.cwd())  # fmt: skip
        self._procs.append((physics, signal.SIGINT))
        json_port = int(physics.wait_for(_SERVING, ready_timeout_s).group(1))
        physics.wait_for(re.compile(r"^ready$", re.M), ready_timeout_s)
        params = copy_param_files(self.run_dir)
        self.tcp_port = free_tcp_base()
        # Line-buffered stdout (glibc), so its log is readable while it runs.
        line_buffered = ["stdbuf", "-oL"] if shutil.which("stdbuf") else []
        cmd = [*line_buffered, str(self.binary), "-w", "--model", "JSON:127.0.0.1", "--speedup",
               f"{self.opts.speedup:g}", "--base-port", str(self.tcp_port), "--sim-port-out",
               str(json_port), "--home", ",".join(f"{v:g}" for v in (*HOME, 0.0)),
               "--defaults", defaults_arg(params)]  # fmt: skip
        ardu = GroupProcess("arducopter", cmd, self.run_dir / "arducopter.log", self.run_dir)
        self._procs.append((ardu, signal.SIGTERM))
        ardu.wait_for(re.compile(r"bind port \d+ for SERIAL0"), ready_timeout_s)
        time.sleep(_LISTEN_GRACE_S)  # it listens right after binding

    def _physics_cmd(self) -> list[str]:
        o = self.opts
        cmd = [sys.executable, "-m", "sim_hil", "physics", "--autopilot", "arducopter",
               "--world", str(self.world_path), "--seed", str(o.seed), "--port", "0",
               "--mocap", f"udp://127.0.0.1:{self.mocap_port}", "--vehicle", o.airframe,
               "--ground-truth", str(self.run_dir / "ground_truth.json")]  # fmt: skip
        faults = getattr(o, "faults", None)
        return [*cmd, "--faults", str(faults)] if faults else cmd

    def on_connect(self, vehicle: Vehicle) -> None:
        """Start relaying the emulated mocap frames to the connected vehicle."""
        source = open_mocap(f"simmocap:udp://127.0.0.1:{self.mocap_port}")
        self._closers.append(source)
        self._closers.append(start_mocap_relay(source, vehicle, MOCAP_RELAY_RATE_HZ))

    def stop(self) -> None:
        """Stop the relay, ArduCopter, then the physics (which writes its ground truth)."""
        for closer in reversed(self._closers):
            with contextlib.suppress(Exception):
                closer.close()
        self._closers.clear()
        for proc, sig in reversed(self._procs):
            proc.stop(sig)
        self._procs.clear()

    def __enter__(self) -> ArduPilotStack:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


FlyFn = Callable[..., tuple[Any, Any]]
"""``flightstack.app.sitl._fly``: (opts, config, uri, run_dir, progress, **link options)."""


def arducopter_mission(config: MissionConfig) -> MissionConfig:
    """The SITL mission set-up, with time for ArduPilot's EKF to align before take-off."""
    return dataclasses.replace(
        config, preflight_timeout_s=max(config.preflight_timeout_s, PREFLIGHT_TIMEOUT_S)
    )


def fly_on_arducopter(
    opts: SitlOptions,
    config: MissionConfig,
    run_dir: Path,
    progress: Callable[[Any], None] | None,
    fly: FlyFn,
) -> tuple[Any, Any]:
    """Start the physics and ArduCopter, fly the mission with ``fly``, stop them all.

    Returns:
        What ``fly`` returns (the executive and the flight recorder).
    """
    with ArduPilotStack(opts, run_dir, run_dir / "world.json") as stack:
        stack.start()
        return fly(opts, arducopter_mission(config), stack.uri, run_dir, progress,
                   vehicle_opts=stack.vehicle_opts, on_connect=stack.on_connect)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """``python -m flightstack.app.ardupilot``: run physics + ArduCopter until Ctrl-C.

    For tools that fly on their own (``flightstack linktest``, MAVProxy): prints the world
    line, ``link mavlink:tcp:...`` (ArduPilot's SERIAL0) and ``mocap simmocap:udp://...``
    (where the emulated mocap frames go: relay them to the vehicle, e.g. linktest's
    ``--mocap``), then waits. Exit status 2 on a configuration error.
    """
    import argparse

    from flightstack.app.sitl import SitlOptions, write_world

    p = argparse.ArgumentParser(
        prog="python -m flightstack.app.ardupilot",
        description="sim_hil physics + ArduCopter SITL, until Ctrl-C",
    )
    p.add_argument("--seed", type=int, default=7, help="world seed (default: %(default)s)")
    p.add_argument("--density", default="medium", help="pole density (default: %(default)s)")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="vehicle s per wall-clock s (default: %(default)s)")  # fmt: skip
    p.add_argument("--arducopter", type=Path, help=f"the binary (default: ${ENV_VAR})")
    p.add_argument("--out", type=Path, default=Path("runs/arducopter-stack"),
                   help="run folder (default: %(default)s)")  # fmt: skip
    args = p.parse_args(argv)
    try:
        opts = SitlOptions(seed=args.seed, density=args.density, speedup=args.speedup,
                           out=args.out, autopilot="arducopter",
                           arducopter=args.arducopter)  # fmt: skip
        args.out.mkdir(parents=True, exist_ok=True)
        write_world(opts, args.out / "world.json")
        with ArduPilotStack(opts, args.out, args.out / "world.json") as stack:
            stack.start()
            sys.stdout.write(f"link {stack.uri}\nmocap simmocap:udp://127.0.0.1:"
                             f"{stack.mocap_port}\nready\n")  # fmt: skip
            sys.stdout.flush()
            with contextlib.suppress(KeyboardInterrupt):
                while all(proc.proc.poll() is None for proc, _ in stack._procs):
                    time.sleep(0.5)
    except FlightstackError as e:
        sys.stderr.write(f"error: {e}\n")
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
