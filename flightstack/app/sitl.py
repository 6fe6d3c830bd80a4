"""``flightstack sitl``: a whole mission against the emulator, over the real protocol on loopback.

1. ``python -m sim_hil world`` writes the seed's world to the run folder (the same world the
   training env draws for that seed), or ``--world FILE`` is copied there; a ``--faults
   FILE`` is copied there as ``faults.toml`` and named in ``summary.json``;
2. ``python -m sim_hil serve --world ... [--faults ...]`` runs as a separate process in its
   own session (so a Ctrl-C reaches only us, and we land before stopping it), on free
   loopback ports:
   MAVLink ``udpout`` to our ``udpin`` port, or CRTP-over-UDP that cflib connects to;
3. ``open_vehicle`` connects the bridge, the executive flies the mission on the vehicle's
   clock (the emulator's time, ``--speedup`` times real time);
4. the emulator is stopped (SIGINT, then SIGKILL after a timeout) even on error, and writes
   its ground truth; should we die without stopping it (``kill -9``), it stops itself
   (``--parent-pid``); the run folder gets ``flight.mcap``, ``summary.json`` (coverage,
   path_length_m, flight_time_s, termination_reason, collisions, landed, ...), ``map.png``,
   ``world.json``, ``ground_truth.json``, ``emulator.log`` and ``mission.log``.

The emulator is found by module name (``sim_hil``) in a subprocess: ``flightstack`` imports
nothing of it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightstack.app.coverage import TrueWorld, reachable_coverage
from flightstack.app.foxglove_io import parse_endpoint
from flightstack.app.plots import save_map_png
from flightstack.app.recorder import FlightRecorder
from flightstack.app.sitl_inputs import FAULTS_NAME, WORLD_NAME, stage_faults, stage_world
from flightstack.app.summary import build_summary
from flightstack.app.wiring import open_vehicle
from flightstack.core.errors import ConfigError, FlightstackError
from flightstack.estimation import PoseFilterConfig
from flightstack.mission import (
    MissionConfig,
    MissionContext,
    MissionExecutive,
    Progress,
    RunLimits,
    run_mission,
)
from flightstack.mission.config import MapConfig, shipped_model
from flightstack.mission.decision import warm_up
from flightstack.transport.vehicle import Vehicle

logger = logging.getLogger(__name__)

LINKS = ("mavlink", "crazyflie")
AUTOPILOTS = ("emulated", "arducopter")
BRIDGE_IDS = (255, 191)
"""The MAVLink bridge's (system, component) ids (``MavlinkConfig``'s defaults)."""
AIRFRAME_RADIUS_M = {"crazyflie": 0.05, "generic": 0.30}
"""Collision radius of the emulated airframes (``sim_hil.dynamics.VehicleParams``), m."""
CLEARANCE_M = 0.25
"""Planner inflation beyond the airframe radius (tracking error, pole quantisation), m."""
PROFILE_CLEARANCE_M = {"arena": 0.20}
"""``CLEARANCE_M`` of the profiles that fly slower: the arena's 0.5 m/s (the forest's 1 m/s)
tracks closer, and body + 0.20 m is its profile's own 0.25 m, the real-flight safety distance
the training env plans with. With 0.30 m, Nearest's arena flights (low, seeds 2, 3, 6) flew
31.2, 26.1 and 31.7 m against 20.4, 23.5 and 24.5 m with 0.25 m (env 22.4, 17.7, 20.1 m)."""
SAFETY_MARGIN_M = 0.12
"""Proximity stop distance beyond the airframe radius (a reading this close stops it), m."""
CRAWL_MARGIN_M = 0.08
"""A crawl keeps the airframe radius plus this from mapped obstacles (``crawl_floor_m``): a
map cell's centre lies up to 0.07 m off the surface it was hit on, m."""
UNKNOWN_MARGIN_M = 0.15
"""Flight paths keep the airframe radius plus this from unknown cells (unseen poles), m."""
AIRFRAME_STOPPING = {"crazyflie": (0.4, 1.6), "generic": (0.5, 1.5)}
"""Stopping model of the emulated airframes, (``stop_reaction_s``, ``brake_decel_m_s2``):
it covers the stopping distance ``sim_hil`` measures on both firmwares up to its 1 m/s
speed limit plus 0.15 s of flight-stack latency (``tests/unit/app/test_stopping_model.py``;
the generic quad overshoots a hold commanded at 1 m/s by 0.61 m on ArduCopter)."""


@dataclass(frozen=True)
class SitlOptions:
    """One SITL run.

    Attributes:
        link: ``mavlink`` or ``crazyflie`` (CRTP).
        profile: World and mission profile.
        density: Pole density.
        seed: World seed.
        selector: Frontier selector name.
        model: ONNX model for ``policy``; None: the profile's shipped model (``shipped_model``).
        speedup: Emulator speed, vehicle seconds per wall second.
        out: Run folder (created).
        wall_timeout_s: The mission is aborted (and lands) after this much wall time, s.
        connect_timeout_s: Link connect timeout, s.
        vehicle: Emulated airframe (``crazyflie``: 0.05 m radius; ``generic``: a 1.5 kg quad
            of 0.30 m radius); the emulator's default for the link when None.
        pin_cpu: Pin the flight stack (not the emulator) to this CPU once the emulator runs.
        mission: Mission configuration overrides applied last (``MissionConfig`` fields).
        live: ``HOST:PORT`` to serve the mission live to Foxglove on (port 0: a free one).
        autopilot: ``emulated`` (``sim_hil``'s autopilot) or ``arducopter`` (a real ArduCopter
            SITL binary flying ``sim_hil``'s physics: ``flightstack.app.ardupilot``).
        arducopter: The ArduCopter SITL binary (None: ``$ARDUCOPTER_SITL``).
        signing_key: MAVLink 2 signing key file (32 raw bytes or 64 hex digits) for the
            emulator and the bridge alike; the emulator then also obeys only the bridge's
            ids (``BRIDGE_IDS``), and ``summary.json`` gets the packets each side refused.
        faults: Fault-injection TOML file for the emulator (``python -m sim_hil serve
            --faults``; times on the vehicle clock); copied into the run folder.
        world: World JSON file to fly in instead of the seed's (``sim_hil world`` format);
            copied into the run folder as ``world.json``. Its profile must be ``profile``.
        telemetry_scale: The emulator sends every telemetry stream at this many times its
            rate (``sim_hil serve --telemetry-scale``): a load test's flood.
    """

    link: str = "mavlink"
    profile: str = "default"
    density: str = "medium"
    seed: int = 7
    selector: str = "policy"
    model: Path | None = None
    speedup: float = 10.0
    out: Path = Path("runs/sitl")
    wall_timeout_s: float = 300.0
    connect_timeout_s: float = 30.0
    vehicle: str | None = None
    pin_cpu: int | None = None
    mission: dict[str, Any] = dataclasses.field(default_factory=dict)
    live: str | None = None
    autopilot: str = "emulated"
    arducopter: Path | None = None
    signing_key: Path | None = None
    faults: Path | None = None
    world: Path | None = None
    telemetry_scale: float = 1.0

    def __post_init__(self) -> None:
        """Validate."""
        if self.signing_key is not None and self.link != "mavlink":
            raise ConfigError("--signing-key needs --link mavlink (CRTP has no signing)")
        if self.signing_key is not None and not self.signing_key.is_file():
            raise ConfigError(f"--signing-key: no key file {self.signing_key}")
        if self.live is not None:
            parse_endpoint(self.live)
        if self.autopilot not in AUTOPILOTS:
            raise ConfigError(f"--autopilot must be one of {', '.join(AUTOPILOTS)}")
        if self.autopilot == "arducopter" and (self.link, self.airframe) != ("mavlink", "generic"):
            raise ConfigError("--autopilot arducopter flies the generic quad over --link mavlink")
        if self.link not in LINKS:
            raise ConfigError(f"--link must be one of {', '.join(LINKS)}, got {self.link!r}")
        if not self.speedup > 0.0:
            raise ConfigError(f"--speedup must be > 0, got {self.speedup}")
        if not 1.0 <= self.telemetry_scale <= 50.0:  # also False for NaN
            raise ConfigError(f"--telemetry-scale must be in [1, 50], got {self.telemetry_scale}")
        if self.vehicle not in (None, *AIRFRAME_RADIUS_M):
            raise ConfigError(f"--vehicle must be one of {', '.join(AIRFRAME_RADIUS_M)}")

    @property
    def model_path(self) -> Path:
        """The model the mission flies: ``model``, else the profile's shipped one."""
        return self.model if self.model is not None else shipped_model(self.profile)

    @property
    def airframe(self) -> str:
        """The emulated airframe (the emulator's default: a Crazyflie on CRTP)."""
        if self.vehicle is not None:
            return self.vehicle
        return "crazyflie" if self.link == "crazyflie" else "generic"


@dataclass(frozen=True)
class SitlResult:
    """What a run produced.

    Attributes:
        summary: The ``summary.json`` content.
        run_dir: The run folder.
    """

    summary: dict[str, Any]
    run_dir: Path

    @property
    def landed(self) -> bool:
        """True when the mission ended on the ground."""
        return bool(self.summary.get("landed"))


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nobody uses right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Emulator:
    """``python -m sim_hil serve`` as a child process, stopped cleanly (context manager)."""

    def __init__(self, args: list[str], log_path: Path) -> None:
        self.args = args
        self.log_path = log_path
        self._proc: subprocess.Popen[bytes] | None = None
        self._log = log_path.open("wb")

    def start(self, ready_timeout_s: float = 60.0) -> None:
        """Start it and wait until it prints its world line.

        Raises:
            FlightstackError: It exited or did not get ready in time.
        """
        # --parent-pid: it stops by itself if we die without stopping it (kill -9).
        cmd = [sys.executable, "-m", "sim_hil", "serve", *self.args, "--parent-pid",
               str(os.getpid())]  # fmt: skip
        logger.info("emulator: %s", " ".join(cmd))
        self._proc = subprocess.Popen(
            cmd, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True
        )
        deadline = time.monotonic() + ready_timeout_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                raise FlightstackError(f"emulator exited ({self._proc.returncode}): {self.tail()}")
            if "world " in self.log_path.read_text(errors="replace"):
                return
            time.sleep(0.1)
        raise FlightstackError(f"emulator not ready after {ready_timeout_s:.0f} s: {self.tail()}")

    def run_on(self, cpus: set[int]) -> None:
        """Move every thread of the emulator onto ``cpus`` (Linux; a no-op elsewhere).

        So a benchmark's "flight stack on one core" does not share that core with the
        emulator, which keeps a core about 90 % busy at a speed-up of 10.
        """
        proc = self._proc
        if proc is None or not cpus or not hasattr(os, "sched_setaffinity"):
            return
        tasks = Path(f"/proc/{proc.pid}/task")
        tids = [int(t.name) for t in tasks.iterdir()] if tasks.is_dir() else [proc.pid]
        for tid in tids:
            with contextlib.suppress(OSError):
                os.sched_setaffinity(tid, cpus)

    def tail(self, lines: int = 5) -> str:
        """The last lines of its log."""
        self._log.flush()
        return " | ".join(self.log_path.read_text(errors="replace").strip().splitlines()[-lines:])

    def stop(self, timeout_s: float = 15.0) -> int | None:
        """SIGINT (it writes its ground truth), then SIGKILL after ``timeout_s``."""
        proc = self._proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                logger.warning("emulator ignored SIGINT; killing it")
                proc.kill()
                proc.wait(timeout=timeout_s)
        self._log.close()
        return proc.returncode

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def settle_gc() -> None:
    """Collect once and freeze what start-up allocated, so the flight's GC passes stay short."""
    gc.collect()
    gc.freeze()


def other_cpus(cpu: int) -> set[int]:
    """The CPUs this process may use, less ``cpu`` (all of them if that leaves none)."""
    if not hasattr(os, "sched_getaffinity"):
        return set()
    mine = set(os.sched_getaffinity(0))
    return (mine - {cpu}) or mine


def pin_to_cpu(cpu: int) -> None:
    """Run this process (and numba) on one CPU, so latencies mean "one core"."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):
        logger.info("numba thread count left as is")


def write_world(opts: SitlOptions, path: Path, timeout_s: float = 60.0) -> TrueWorld:
    """Have the emulator write the seed's world file and read it back."""
    cmd = [sys.executable, "-m", "sim_hil", "world", "--profile", opts.profile,
           "--density", opts.density, "--seed", str(opts.seed), "--out", str(path)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    if done.returncode != 0:
        raise FlightstackError(f"sim_hil world failed: {done.stderr.strip() or done.stdout}")
    return TrueWorld.load(path)


def planner_radius_m(profile: str, airframe: str) -> float:
    """The SITL planner's inflation radius for an airframe: its body plus the clearance, m.

    The clearance is ``CLEARANCE_M`` (``PROFILE_CLEARANCE_M`` where a profile has its own);
    never below the profile's own radius (the one the training env plans with).
    """
    base = MissionConfig.for_profile(profile).planner.robot_radius_m
    clearance = PROFILE_CLEARANCE_M.get(profile, CLEARANCE_M)
    return max(base, AIRFRAME_RADIUS_M[airframe] + clearance)


def mission_config(opts: SitlOptions, world: TrueWorld) -> MissionConfig:
    """The mission set-up of a SITL run: the profile's, on the world's arena."""
    model = opts.model_path
    if opts.selector == "policy" and not model.exists():
        logger.warning("model %s not found: flying with 'nearest'", model)
    # Vehicle-time thresholds: a loaded host delays telemetry by tens of ms of wall time,
    # which is half a second of vehicle time at 10x; staleness must not read that as loss.
    stale = max(0.5, 0.15 * opts.speedup)
    pose_filter = PoseFilterConfig(stale_after_s=stale, reinit_after_s=0.6 * stale)
    base = MissionConfig.for_profile(opts.profile)
    # The profile's selection (its detour rule, its model) with the run's selector and seed.
    selection = dataclasses.replace(
        base.selection, selector=opts.selector, model_path=model, seed=opts.seed
    )
    body = AIRFRAME_RADIUS_M[opts.airframe]
    radius = planner_radius_m(opts.profile, opts.airframe)
    reaction, decel = AIRFRAME_STOPPING[opts.airframe]
    safety = dataclasses.replace(
        base.failsafe,
        safety_distance_m=body + SAFETY_MARGIN_M,
        crawl_floor_m=body + CRAWL_MARGIN_M,
        stop_reaction_s=reaction,
        brake_decel_m_s2=decel,
    )
    overrides: dict[str, Any] = {
        "map": MapConfig(side_m=world.arena_side_m),
        "selection": selection,
        "pose_filter": pose_filter,
        "planner": dataclasses.replace(base.planner, robot_radius_m=radius),
        "failsafe": safety,
        "unknown_clearance_m": body + UNKNOWN_MARGIN_M,
        "standoff_max_m": 1.5,
    }
    overrides.update(opts.mission)
    return dataclasses.replace(base, **overrides)


def _emulator_args(opts: SitlOptions, world_path: Path, run_dir: Path) -> tuple[list[str], str]:
    port = free_udp_port()
    args = ["--world", str(world_path), "--seed", str(opts.seed), "--speedup", str(opts.speedup),
            "--ground-truth", str(run_dir / "ground_truth.json"),
            "--vehicle", opts.airframe]  # fmt: skip
    if opts.telemetry_scale != 1.0:
        args += ["--telemetry-scale", str(opts.telemetry_scale)]
    if opts.link == "mavlink":
        if opts.signing_key is not None:  # a path on the command line, never the key itself
            ids = f"{BRIDGE_IDS[0]}:{BRIDGE_IDS[1]}"
            args += ["--signing-key", str(opts.signing_key), "--accept-from", ids]
        return [*args, "--mavlink", f"udpout:127.0.0.1:{port}"], f"mavlink:udpin:127.0.0.1:{port}"
    return [*args, "--crtp", f"udp://127.0.0.1:{port}"], f"crazyflie:udp://127.0.0.1:{port}"


def run_sitl(opts: SitlOptions, progress: Callable[[Progress], None] | None = None) -> SitlResult:
    """Fly one SITL mission (see the module docstring)."""
    if opts.autopilot == "arducopter":
        from flightstack.app.ardupilot import find_arducopter

        find_arducopter(opts.arducopter)  # a missing binary fails before anything starts
    run_dir = opts.out
    run_dir.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(run_dir / "mission.log", mode="w")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logging.getLogger().addHandler(handler)
    wall0 = time.monotonic()
    try:
        world = (
            stage_world(opts.world, opts.profile, run_dir)
            if opts.world is not None
            else write_world(opts, run_dir / WORLD_NAME)
        )
        faults = stage_faults(opts.faults, run_dir)
        config = mission_config(opts, world)
        warm_up(config.frontier, config.planner)
        settle_gc()
        link_stats: dict[str, int] = {}
        if opts.autopilot == "arducopter":
            from flightstack.app.ardupilot import fly_on_arducopter

            executive, recorder = fly_on_arducopter(opts, config, run_dir, progress, _fly)
        else:
            args, uri = _emulator_args(opts, run_dir / WORLD_NAME, run_dir)
            if faults is not None:
                args += ["--faults", str(faults)]
            with Emulator(args, run_dir / "emulator.log") as emulator:
                emulator.start()
                if opts.pin_cpu is not None:
                    emulator.run_on(other_cpus(opts.pin_cpu))
                    pin_to_cpu(opts.pin_cpu)
                executive, recorder = _fly(opts, config, uri, run_dir, progress, link_stats)
        gt = _read_json(run_dir / "ground_truth.json")
        summary = build_summary(opts_dict(opts), executive, recorder, world, gt,
                                time.monotonic() - wall0)  # fmt: skip
        emulator_stats = read_emulator_stats(run_dir / "emulator.log")
        summary["link_stats"] = {"bridge": link_stats, "emulator": emulator_stats}
        if opts.signing_key is not None:
            summary["signing"] = signing_summary(link_stats, run_dir / "emulator.log")
        summary["coverage"] = reachable_coverage(executive.ctx.grid, world)
        _finish(run_dir, executive, recorder, world, summary)
        return SitlResult(summary, run_dir)
    finally:
        logging.getLogger().removeHandler(handler)
        handler.close()


def _fly(
    opts: SitlOptions,
    config: MissionConfig,
    uri: str,
    run_dir: Path,
    progress: Callable[[Progress], None] | None,
    link_stats: dict[str, int] | None = None,
    vehicle_opts: dict[str, Any] | None = None,
    on_connect: Callable[[Vehicle], None] | None = None,
) -> tuple[MissionExecutive, FlightRecorder]:
    recorder = FlightRecorder(run_dir / "flight.mcap", config.map_snapshot_period_s,
                              config.cruise_height_m, background=True, live=opts.live)  # fmt: skip
    try:
        bridge_opts = dict(vehicle_opts or {})
        if opts.signing_key:
            bridge_opts["signing_key_file"] = opts.signing_key
        vehicle = open_vehicle(uri, timeout_s=opts.connect_timeout_s, **bridge_opts)
        try:
            if on_connect is not None:
                on_connect(vehicle)
            recorder.write_config(config)
            ctx = MissionContext(config, vehicle, observer=recorder)
            executive = MissionExecutive(ctx)
            if ctx.selector.load_note:
                logger.warning("%s", ctx.selector.load_note)
            limits = RunLimits(1.0 / config.tick_rate_hz, opts.wall_timeout_s)
            run_mission(executive, vehicle.clock, limits, recorder.ticker(progress),
                        stats=recorder.ticks)  # fmt: skip
        finally:
            if link_stats is not None:
                link_stats.update(getattr(vehicle.link, "stats", dict)())
            vehicle.close()
    except BaseException:
        recorder.close()  # flush the log of a failed run
        raise
    return executive, recorder


def opts_dict(opts: SitlOptions) -> dict[str, Any]:
    """The options as JSON-ready values."""
    return {
        "link": opts.link, "profile": opts.profile, "density": opts.density, "seed": opts.seed,
        "selector": opts.selector, "model": str(opts.model_path),
        "speedup": opts.speedup, "vehicle": opts.airframe, "autopilot": opts.autopilot,
        "faults": FAULTS_NAME if opts.faults else None,
        "telemetry_scale": opts.telemetry_scale,
        "faults_source": str(opts.faults) if opts.faults else None,
        "world_source": str(opts.world) if opts.world else None,
    }  # fmt: skip


def _finish(
    run_dir: Path,
    executive: MissionExecutive,
    recorder: FlightRecorder,
    world: TrueWorld,
    summary: dict[str, Any],
) -> None:
    ctx = executive.ctx
    try:
        recorder.write_summary(ctx.now_s, summary)
    finally:
        recorder.close()
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    traj = [(x, y) for _, x, y, _ in recorder.memory.trajectory]
    title = (
        f"{summary['link']} seed {summary['seed']}: {summary['termination_reason']}, "
        f"coverage {summary['coverage']:.1%}, path {summary['path_length_m']:.1f} m"
    )
    save_map_png(run_dir / "map.png", ctx.grid.states(), ctx.spec, traj, world, title,
                 recorder.memory.goals)  # fmt: skip


SIGNING_REFUSALS = ("unsigned", "bad_signature", "replayed", "foreign_sender")
"""The emulator's counters of packets refused on a signed link."""


def read_emulator_stats(emulator_log: Path) -> dict[str, dict[str, int]]:
    """The emulator's counters by endpoint kind (``mavlink``, ``crtp``...), {} if none.

    They come from the ``stats KIND ENDPOINT {json}`` lines it prints on exit.
    """
    try:
        lines = emulator_log.read_text(errors="replace").splitlines()
    except OSError:
        lines = []
    out: dict[str, dict[str, int]] = {}
    for line in lines:
        parts = line.split(" ", 3)
        if len(parts) == 4 and parts[0] == "stats":
            with contextlib.suppress(ValueError):
                counters = json.loads(parts[3])
                if isinstance(counters, dict):
                    out[parts[1]] = {str(k): int(v) for k, v in counters.items()}
    return out


def signing_summary(bridge: dict[str, int], emulator_log: Path) -> dict[str, Any]:
    """Packets each side refused on a signed link, by kind (``summary.json``'s ``signing``).

    The emulator's counters come from the ``stats mavlink ...`` line it prints on exit.
    """
    counters = read_emulator_stats(emulator_log).get("mavlink", {})
    return {
        "bridge_refused": {k: int(bridge.get(k, 0)) for k in SIGNING_REFUSALS[:3]},
        "emulator_refused": {k: int(counters.get(k, 0)) for k in SIGNING_REFUSALS},
        "emulator_handled": int(counters.get("rx_messages", 0)),
    }


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        logger.warning("no ground truth at %s: %s", path, e)
        return None
    return data if isinstance(data, dict) else None
