"""``flightstack fly``: a real flight, with a preflight report and an explicit confirmation.

    flightstack fly --link crazyflie:radio://0/80/2M/E7E7E7E7E7
                    --mocap motioncapture:optitrack:HOST:cf1 [--config flight.toml] [--yes]

1. The link is opened, the mocap source started and relayed to the vehicle (mocap fixes also
   feed the pose filter, stamped on the vehicle clock);
2. the preflight report is printed in plain words: link, battery, decks (rangefinders),
   tracking (fresh mocap / position estimate), and the vehicle's own arming checks;
3. nothing arms until the operator types ``yes`` (60 s to answer), unless ``--yes``;
4. the mission runs as in SITL, with the flight log in the run folder; Ctrl-C lands.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import select
import sys
import time
from pathlib import Path

from flightstack.app.config import FlightConfig, load_flight_config
from flightstack.app.recorder import FlightRecorder
from flightstack.app.sitl import settle_gc
from flightstack.app.summary import build_summary
from flightstack.app.wiring import Closeable, open_mocap, open_vehicle, start_mocap_relay
from flightstack.core.errors import ConfigError
from flightstack.core.types import Pose
from flightstack.mission import MissionContext, MissionExecutive, RunLimits, run_mission
from flightstack.mission.decision import warm_up
from flightstack.transport.mocap import MocapSource
from flightstack.transport.vehicle import Vehicle, VehicleClock

logger = logging.getLogger(__name__)

CONFIRM_TIMEOUT_S = 60.0
_TRACKING_FRESH_S = 0.5


class MocapFeed:
    """A ``MocapSource`` as the mission's ``PoseFeed``: host-time stamps moved to vehicle time."""

    def __init__(self, source: MocapSource, clock: VehicleClock) -> None:
        self._source = source
        self._clock = clock

    def latest(self) -> Pose | None:
        """The newest mocap pose, stamped on the vehicle clock (by its age on the host)."""
        pose = self._source.latest()
        if pose is None:
            return None
        age = max(0.0, time.monotonic() - pose.timestamp_s)
        return dataclasses.replace(pose, timestamp_s=self._clock.now_s() - age)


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
        sys.stdout.write("\nno answer: not flying\n")
        return False
    return sys.stdin.readline().strip().lower() == "yes"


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
    """``flightstack fly``; returns 0 when the mission ended landed."""
    cfg = _flight_config(args)
    out: Path = args.out or cfg.log_dir / time.strftime("fly-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    warm_up(cfg.mission.frontier, cfg.mission.planner)
    settle_gc()
    mocap = open_mocap(cfg.mocap_uri) if cfg.mocap_uri else None
    relay: Closeable | None = None
    try:
        vehicle = open_vehicle(cfg.link_uri, timeout_s=20.0)
        try:
            if mocap is not None:
                relay = start_mocap_relay(mocap, vehicle, cfg.mocap_rate_hz)
                vehicle.clock.sleep_s(1.0)  # let the estimator take the first fixes
            return _fly(vehicle, mocap, cfg, out, bool(args.yes))
        finally:
            vehicle.close()
    finally:
        if relay is not None:
            relay.close()
        if mocap is not None:
            mocap.close()


def _fly(
    vehicle: Vehicle, mocap: MocapSource | None, cfg: FlightConfig, out: Path, yes: bool
) -> int:
    lines, ok = preflight_report(vehicle, mocap)
    _say("\n".join(["PREFLIGHT", *lines, "result    " + ("GO" if ok else "NO-GO")]))
    if not ok:
        return 1
    if not yes and not confirm("Arm and fly the mission? Type 'yes': "):
        _say("not armed")
        return 1
    recorder = FlightRecorder(out / "flight.mcap", cfg.mission.map_snapshot_period_s,
                              cfg.mission.cruise_height_m)  # fmt: skip
    try:
        recorder.write_config(cfg.mission)
        feed = MocapFeed(mocap, vehicle.clock) if mocap is not None else None
        ctx = MissionContext(cfg.mission, vehicle, observer=recorder, mocap=feed)
        executive = MissionExecutive(ctx)
        limits = RunLimits(1.0 / cfg.mission.tick_rate_hz)
        run_mission(executive, vehicle.clock, limits, stats=recorder.ticks)
        summary = build_summary({"link": cfg.link_uri}, executive, recorder, None, None, 0.0)
        recorder.write_summary(ctx.now_s, summary)
    finally:
        recorder.close()
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    _say(f"{'LANDED' if summary['landed'] else 'NOT LANDED'}: {summary['termination_reason']}")
    _say(f"run folder: {out}")
    return 0 if summary["landed"] else 1
