"""``flightstack fly``: a real flight, with a preflight report and an explicit confirmation.

    flightstack fly --link crazyflie:radio://0/80/2M/E7E7E7E7E7
                    --mocap motioncapture:optitrack:HOST:cf1 [--config flight.toml] [--yes]

1. The link URI is checked (a malformed one fails at once, before anything starts), the
   link opened within ``[link] connect_timeout_s``, the mocap source started and relayed to
   the vehicle (mocap fixes also feed the pose filter, stamped on the vehicle clock);
2. the preflight report is printed in plain words: link, battery, decks (rangefinders),
   tracking (fresh mocap / position estimate), and the vehicle's own arming checks;
3. nothing arms until the operator types ``yes`` (60 s to answer), unless ``--yes``;
4. the mission runs as in SITL; Ctrl-C lands. The run folder gets ``flight.mcap``,
   ``summary.json``, ``map.png`` and ``map.npz`` (the final map states and geometry).

Exit status: 0 when the mission ended on the ground (a disarm in the air counts as a crash,
not a landing); 1 for a NO-GO preflight, a refused confirmation, a link that does not come up
or a mission that did not end landed; 2 (from the CLI) for a malformed URI or config.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import select
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.app.config import FlightConfig, load_flight_config
from flightstack.app.plots import save_map_png
from flightstack.app.recorder import FlightRecorder
from flightstack.app.sitl import settle_gc
from flightstack.app.summary import build_summary
from flightstack.app.wiring import Closeable, make_vehicle, open_mocap, start_mocap_relay
from flightstack.core.errors import ConfigError, TransportError
from flightstack.core.hints import require_model, with_hint
from flightstack.core.types import Pose
from flightstack.mission import MissionContext, MissionExecutive, RunLimits, run_mission
from flightstack.mission.decision import warm_up
from flightstack.mission.runner import RatedClock
from flightstack.transport.mocap import MocapSource
from flightstack.transport.vehicle import Vehicle, VehicleClock

logger = logging.getLogger(__name__)

CONFIRM_TIMEOUT_S = 60.0
_TRACKING_FRESH_S = 0.5
_SETTLE_S = 1.0
"""Vehicle time given to the vehicle's estimator to take the first mocap fixes, s."""
READY_WAIT_S = 5.0
"""Host time the vehicle gets to report it can arm before the preflight report, s."""


class MocapFeed:
    """A ``MocapSource`` as the mission's ``PoseFeed``: host-time stamps moved to vehicle time.

    A fix's age on the host (s) is scaled by the vehicle clock's measured rate (an emulator
    may run faster than real time), and each source fix is converted once: the same fix
    read again keeps its stamp, so a frozen mocap stream is seen as stale, not refreshed.
    """

    def __init__(self, source: MocapSource, clock: VehicleClock) -> None:
        self._source = source
        self._clock = clock
        self._last: tuple[float, Pose] | None = None

    def latest(self) -> Pose | None:
        """The newest mocap pose, stamped on the vehicle clock (by its age on the host)."""
        pose = self._source.latest()
        if pose is None:
            return None
        if self._last is not None and self._last[0] == pose.timestamp_s:
            return self._last[1]
        age_s = max(0.0, time.monotonic() - pose.timestamp_s) * clock_rate(self._clock)
        moved = dataclasses.replace(pose, timestamp_s=self._clock.now_s() - age_s)
        self._last = (pose.timestamp_s, moved)
        return moved


def clock_rate(clock: VehicleClock) -> float:
    """Vehicle seconds per host second: the clock's measured rate, 1.0 when it has none."""
    if isinstance(clock, RatedClock):
        rate = clock.rate
        if math.isfinite(rate) and rate > 0.0:
            return rate
    return 1.0


def preflight_report(vehicle: Vehicle, mocap: MocapSource | None) -> tuple[list[str], bool]:
    """Plain-words lines about link, battery, decks, tracking and arming; and whether all is ok."""
    lines: list[str] = []
    ok = True
    info = vehicle.info
    status = vehicle.link.status()
    lines.append(f"link      {info.uri}: {status.state.value} ({info.protocol}/{info.autopilot})")
    ok &= status.is_up
    battery = vehicle.telemetry.battery()
    if battery is None:
        lines.append("battery   no reading yet")
        ok = False
    else:
        frac = "" if battery.remaining_frac is None else f", {battery.remaining_frac:.0%}"
        lines.append(f"battery   {battery.voltage_v:.2f} V{frac} ({battery.level.value})")
        ok &= battery.level.value in ("ok", "unknown")
    decks = info.has_rangefinders
    lines.append(
        "decks     " + ("rangefinders present" if decks else "NO rangefinders: cannot map")
    )
    ok &= bool(decks)
    lines.append("tracking  " + _tracking(vehicle, mocap))
    ok &= "fresh" in lines[-1]
    readiness = vehicle.link.readiness()
    if readiness.ready:
        lines.append("arming    the vehicle reports it can arm")
    else:
        lines.append("arming    the vehicle waits for: " + ", ".join(readiness.waiting_for))
        ok = False
    return lines, ok


def _tracking(vehicle: Vehicle, mocap: MocapSource | None) -> str:
    if mocap is not None:
        pose = mocap.latest()
        if pose is None:
            return "mocap: no pose received"
        age = time.monotonic() - pose.timestamp_s
        state = "fresh" if age < _TRACKING_FRESH_S else f"stale ({age:.1f} s old)"
        return f"mocap {state} at ({pose.x:.2f}, {pose.y:.2f}, {pose.z:.2f}) m"
    pose = vehicle.telemetry.pose()
    if pose is None:
        return "vehicle position estimate: none"
    age = vehicle.clock.now_s() - pose.timestamp_s
    state = "fresh" if age < _TRACKING_FRESH_S else f"stale ({age:.1f} s old)"
    return f"vehicle estimate {state} at ({pose.x:.2f}, {pose.y:.2f}, {pose.z:.2f}) m"


def _say(text: str) -> None:
    """Operator output of this command (it is part of the CLI)."""
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


def confirm(prompt: str, timeout_s: float = CONFIRM_TIMEOUT_S) -> bool:
    """Ask on the terminal; True only for an explicit ``yes`` within ``timeout_s``."""
    sys.stdout.write(prompt)
    sys.stdout.flush()
    ready, _, _ = select.select([sys.stdin], [], [], timeout_s)
    if not ready:
        _say(f"\nno answer within {timeout_s:.0f} s")
        return False
    line = sys.stdin.readline()
    if not line:
        _say("\nno answer (input closed)")
        return False
    answer = line.strip()
    if answer.lower() != "yes":
        _say(f"answer {answer!r} is not 'yes'")
        return False
    return True


def _flight_config(args: argparse.Namespace) -> FlightConfig:
    cfg = load_flight_config(args.config) if args.config else FlightConfig()
    if args.link:
        cfg = dataclasses.replace(cfg, link_uri=args.link)
    if args.mocap:
        cfg = dataclasses.replace(cfg, mocap_uri=args.mocap)
    if not cfg.link_uri:
        raise ConfigError("no link: give --link URI or [link] uri in the config file")
    return cfg


def run_fly_command(args: argparse.Namespace) -> int:
    """``flightstack fly``; returns 0 when the mission ended landed (see the module docstring).

    Raises:
        ConfigError: Malformed link or mocap URI, a bad config file, or a policy model file
            that does not exist (the CLI exits 2).
    """
    cfg = _flight_config(args)
    selection = cfg.mission.selection
    if selection.selector == "policy" and selection.model_path is not None:
        require_model(
            selection.model_path, 'selector = "nearest" there', "[mission.selection] model_path"
        )
    # A malformed URI (or a missing signing key) fails here, before anything runs.
    vehicle = make_vehicle(cfg.link_uri, **cfg.bridge_options())
    try:
        mocap = open_mocap(cfg.mocap_uri) if cfg.mocap_uri else None
        try:
            if not _connect(vehicle, cfg):
                return 1
            warm_up(cfg.mission.frontier, cfg.mission.planner)
            settle_gc()
            out: Path = args.out or cfg.log_dir / time.strftime("fly-%Y%m%d-%H%M%S")
            run = _Run(out, bool(args.yes), getattr(args, "live", None))
            return _relay_and_fly(vehicle, mocap, cfg, run)
        finally:
            if mocap is not None:
                mocap.close()
    finally:
        vehicle.close()


def _connect(vehicle: Vehicle, cfg: FlightConfig) -> bool:
    """Open the link; on failure say so (naming the URI) and return False."""
    uri = cfg.link_uri
    try:
        vehicle.connect(timeout_s=cfg.connect_timeout_s)
    except TransportError as e:
        detail = with_hint(str(e).removeprefix(f"{uri}: "), e)
        _say(f"PREFLIGHT\nlink      {uri}: NOT connected\nresult    NO-GO (nothing was armed)")
        sys.stderr.write(
            f"error: link {uri} did not come up (connect timeout "
            f"{cfg.connect_timeout_s:.0f} s): {detail}\n"
        )
        return False
    return True


@dataclasses.dataclass(frozen=True)
class _Run:
    """One fly run: its folder, whether the confirmation is skipped, the live view's address."""

    out: Path
    yes: bool
    live: str | None = None


def _relay_and_fly(
    vehicle: Vehicle, mocap: MocapSource | None, cfg: FlightConfig, run: _Run
) -> int:
    relay: Closeable | None = None
    try:
        if mocap is not None:
            relay = start_mocap_relay(mocap, vehicle, cfg.mocap_rate_hz)
            vehicle.clock.sleep_s(_SETTLE_S)
        _wait_ready(vehicle, READY_WAIT_S)
        _wait_fresh_tracking(vehicle, mocap, READY_WAIT_S)
        return _fly(vehicle, mocap, cfg, run)
    finally:
        if relay is not None:
            relay.close()  # before the link closes: no sends on a closed link


def _tracking_age_s(vehicle: Vehicle, mocap: MocapSource | None) -> float:
    """Age of the newest position (mocap: host time; the vehicle's: vehicle time), s."""
    if mocap is not None:
        pose = mocap.latest()
        return math.inf if pose is None else time.monotonic() - pose.timestamp_s
    pose = vehicle.telemetry.pose()
    return math.inf if pose is None else vehicle.clock.now_s() - pose.timestamp_s


def _wait_fresh_tracking(vehicle: Vehicle, mocap: MocapSource | None, timeout_s: float) -> None:
    """Give the position ``timeout_s`` (host) to be fresh before the report judges it.

    The planner's warm-up (JIT compilation) holds the interpreter for about a second: the
    link thread's backlog of poses is then still being read, and a report made at once saw
    the vehicle's estimate 4 s (vehicle time, at 5x) old and said NO-GO.
    """
    deadline = time.monotonic() + timeout_s
    while _tracking_age_s(vehicle, mocap) >= _TRACKING_FRESH_S and time.monotonic() < deadline:
        time.sleep(0.05)


def _wait_ready(vehicle: Vehicle, timeout_s: float) -> None:
    """Give the vehicle ``timeout_s`` (host) to be ready; the report says what it still lacks."""
    try:
        vehicle.link.wait_ready(timeout_s)
    except TransportError as e:
        logger.info("not ready after %.0f s: %s", timeout_s, e)


def _fly(vehicle: Vehicle, mocap: MocapSource | None, cfg: FlightConfig, run: _Run) -> int:
    lines, ok = preflight_report(vehicle, mocap)
    _say("\n".join(["PREFLIGHT", *lines, "result    " + ("GO" if ok else "NO-GO")]))
    if not ok:
        _say("not armed: preflight NO-GO")
        return 1
    if not run.yes and not confirm("Arm and fly the mission? Type 'yes': "):
        _say("not armed")
        return 1
    wall0_s = time.monotonic()  # the mission's wall time starts at the confirmation
    run.out.mkdir(parents=True, exist_ok=True)
    recorder = FlightRecorder(run.out / "flight.mcap", cfg.mission.map_snapshot_period_s,
                              cfg.mission.cruise_height_m, live=run.live)  # fmt: skip
    try:
        recorder.write_config(cfg.mission)
        feed = MocapFeed(mocap, vehicle.clock) if mocap is not None else None
        ctx = MissionContext(cfg.mission, vehicle, observer=recorder, mocap=feed)
        executive = MissionExecutive(ctx)
        if ctx.selector.load_note:
            logger.warning("%s", ctx.selector.load_note)
        limits = RunLimits(1.0 / cfg.mission.tick_rate_hz)
        run_mission(executive, vehicle.clock, limits, recorder.ticker(), stats=recorder.ticks)
        summary = _summary(cfg, executive, recorder, time.monotonic() - wall0_s)
        recorder.write_summary(ctx.now_s, summary)
    finally:
        recorder.close()
    _write_outputs(run.out, executive, recorder, summary)
    return 0 if summary["landed"] else 1


def _summary(
    cfg: FlightConfig, executive: MissionExecutive, recorder: FlightRecorder, wall_s: float
) -> dict[str, Any]:
    """``build_summary`` plus what only a real flight knows: a disarm in the air is a crash."""
    summary = build_summary({"link": cfg.link_uri, "mocap": cfg.mocap_uri or None},
                            executive, recorder, None, None, wall_s)  # fmt: skip
    crashed = executive.ctx.hold_cause == "disarmed"
    summary["crashed"] = crashed
    summary["landed"] = bool(summary["landed"]) and not crashed
    return summary


def _write_outputs(
    out: Path, executive: MissionExecutive, recorder: FlightRecorder, summary: dict[str, Any]
) -> None:
    """``summary.json``, ``map.png``, ``map.npz`` and the closing lines."""
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    ctx = executive.ctx
    states, spec = ctx.grid.states(), ctx.spec
    np.savez_compressed(out / "map.npz", states=states, origin_x=spec.origin_x,
                        origin_y=spec.origin_y, resolution_m=spec.resolution_m)  # fmt: skip
    traj = [(x, y) for _, x, y, _ in recorder.memory.trajectory]
    figures = (f"known {_pct(summary['known_fraction'])}, path {summary['path_length_m']} m, "
               f"flight {summary['flight_time_s']} s, wall {summary['wall_time_s']} s")  # fmt: skip
    path_m = summary["path_length_m"]
    title = f"fly: {summary['termination_reason']}, known {_pct(summary['known_fraction'])}"
    title += f", path {path_m:.1f} m" if isinstance(path_m, float) else ""
    save_map_png(out / "map.png", states, spec, traj, None, title, recorder.memory.goals)
    verdict = "LANDED" if summary["landed"] else "CRASHED" if summary["crashed"] else "NOT LANDED"
    reason = summary["termination_reason"]
    if summary["failure"] and summary["failure"] != reason:
        reason = f"{reason} (last problem: {summary['failure']})"
    _say(f"{verdict}: {reason}; {figures}")
    _say(f"run folder: {out}")


def _pct(value: object) -> str:
    return f"{value:.1%}" if isinstance(value, float) else "n/a"
