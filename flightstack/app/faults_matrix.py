"""``flightstack faults``: whole SITL missions flown under each fault, judged by what they did.

Each row of ``ROWS`` names a fault, the behaviour the stack must show under it (stated here,
before any flight) and why; a run flies one SITL mission per row, link and seed through
``run_sitl`` with the row's fault file (``flightstack/app/faults/*.toml``, the same files
``flightstack sitl --faults`` takes), world or model, and reads back what happened:

* the measured behaviour (``measured_behaviour``): ``carry on`` (no failsafe), ``hold``
  (held, then went on exploring to a normal end), ``return`` (exploration cut short by the
  battery or the geofence, flown home and landed), ``land`` (came down where it was);
* landed, collisions (the emulator's ground truth), the termination reason;
* whether the flight log reads back whole (its config and every decision the summary counts).

A row passes when the behaviour is the expected one, the vehicle landed, nothing was hit
and the log is whole. The exit status is 0 only when every row passes.

The missions fly the 5 x 5 m arena (low density) at 10x real time with a 120 s flight
budget, so a row takes well under a minute of wall time on 2 cores: faults are timed on the
vehicle clock (50 s after the emulator boots: mid-exploration even when a loaded host takes
30 s to take off), every threshold they cross is on the vehicle clock too, so the speed-up
does not change which failsafe fires (the one exception, the pose staleness allowed at 10x,
is stated in the row it decides); the arena's few poles keep the cruise close to the
forest's (the pockets row adds its own).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightstack.app.sitl import SitlOptions, run_sitl
from flightstack.core.errors import FlightstackError
from flightstack.mission import MissionConfig
from flightstack.mission.config import shipped_model

FAULTS_DIR = Path(__file__).resolve().parent / "faults"
"""The shipped fault files."""
CARRY_ON, HOLD, RETURN, LAND = "carry on", "hold", "return", "land"
BEHAVIOURS = (CARRY_ON, HOLD, RETURN, LAND)
PROFILE, DENSITY, SPEEDUP, BUDGET_S = "arena", "low", 10.0, 120.0


@dataclass(frozen=True)
class FaultRow:
    """One fault and the behaviour it must cause.

    Attributes:
        name: Short name (also the run folder's).
        fault: The fault in plain words.
        expect: Expected behaviour, one of ``BEHAVIOURS``.
        why: Why that is the right behaviour.
        faults_file: Stem of the fault file in ``FAULTS_DIR`` (``NAME-LINK.toml`` first).
        world: ``pockets`` for the world with unreachable pockets, None for the seed's.
        damaged_model: Fly with a damaged copy of the policy model.
        per_link: (link, behaviour, why) where the vehicle's firmware decides otherwise.
    """

    name: str
    fault: str
    expect: str
    why: str
    faults_file: str | None = None
    world: str | None = None
    damaged_model: bool = False
    per_link: tuple[tuple[str, str, str], ...] = ()

    def expected(self, link: str) -> str:
        """The behaviour expected on ``link`` (``per_link`` entries: link, behaviour, why)."""
        return next((e for name, e, _ in self.per_link if name == link), self.expect)

    def faults_path(self, link: str) -> Path | None:
        """The row's fault file for ``link`` (a per-link variant wins)."""
        if self.faults_file is None:
            return None
        variant = FAULTS_DIR / f"{self.faults_file}-{link}.toml"
        return variant if variant.exists() else FAULTS_DIR / f"{self.faults_file}.toml"


ROWS: tuple[FaultRow, ...] = (
    FaultRow("none", "no fault (the control row)", CARRY_ON, "nothing to react to"),
    FaultRow("mocap_loss_2s", "mocap lost for 2 s", HOLD,
             "tracking stale: stop and wait; the fix returns before the hold timeout",
             "mocap_loss_2s",
             per_link=(("mavlink", LAND, "ArduCopter's EKF failsafe lands after 1 s without "
                        "a position, before the stack's 1.5 s staleness"),
                       ("crazyflie", CARRY_ON, "the estimate coasts 1 s on the IMU, then 1 s "
                        "without a pose is inside the 1.5 s staleness of a 10x SITL (0.5 s "
                        "at 1x would hold)"))),
    FaultRow("mocap_loss_10s", "mocap lost for 10 s", LAND,
             "tracking stale past the 8 s hold timeout: land where it is", "mocap_loss_10s"),
    FaultRow("packet_loss_20pct", "20 % packet loss, both ways (crazyflie: per radio "
             "transmission, resent up to 3 times as the Crazyradio does)", CARRY_ON,
             "the 20 Hz streams survive 1 in 5 lost; no link or tracking timeout is reached",
             "packet_loss_20pct"),
    FaultRow("latency_300ms", "300 ms added latency", CARRY_ON,
             "below the 1.5 s staleness threshold; the filter is latency-compensated",
             "latency_300ms"),
    FaultRow("link_loss_5s", "link lost for 5 s", HOLD,
             "link lost: hold; it is back before the hold timeout", "link_loss_5s"),
    FaultRow("link_loss_30s", "link lost for 30 s", LAND,
             "link lost past the hold timeout: the vehicle's own failsafe lands it",
             "link_loss_30s"),
    FaultRow("rangefinder_noise", "rangefinder dropouts (10 %) and spikes (2 %)", CARRY_ON,
             "a lost reading is no reading; a spike is one wrong ray, outvoted",
             "rangefinder_noise"),
    FaultRow("rangefinder_dead", "one rangefinder dead (front)", CARRY_ON,
             "the other beams and the spins still see every pole", "rangefinder_dead"),
    FaultRow("battery_reserve", "battery sags to the low level mid-mission", RETURN,
             "the vehicle's low flag (its loaded voltage) says the reserve is reached, "
             "whatever the counted charge says: fly home and land", "battery_reserve"),
    FaultRow("battery_critical", "battery sags to critical", LAND,
             "no charge to get home on: land at once", "battery_critical"),
    FaultRow("gusts", "1 m/s gusts over 0.3 m/s turbulence", CARRY_ON,
             "the position loop rejects them; clearances cover the excursion", "gusts"),
    FaultRow("damaged_model", "a damaged model file", CARRY_ON,
             "the policy fails to load: explore with the nearest-frontier fallback",
             damaged_model=True),
    FaultRow("unreachable_pockets", "a world with unreachable pockets", CARRY_ON,
             "sealed pockets have no reachable frontier: finish without trying them",
             world="pockets"),
)  # fmt: skip


@dataclass(frozen=True)
class RowResult:
    """What one row's mission did.

    Attributes:
        row: The row.
        link: ``mavlink`` or ``crazyflie``.
        seed: World seed.
        measured: Measured behaviour (``BEHAVIOURS``, or ``error``).
        landed: Ended on the ground.
        collisions: Collisions in the ground truth (None: unknown).
        termination: The summary's termination reason (or the error).
        log: ``whole``, or ``incomplete: ...``.
        wall_s: Wall time of the run, s.
        run_dir: The run folder.
        note: Anything else worth a glance (the selector fallback).
    """

    row: FaultRow
    link: str
    seed: int
    measured: str
    landed: bool
    collisions: int | None
    termination: str
    log: str
    wall_s: float
    run_dir: Path
    note: str = ""

    @property
    def ok(self) -> bool:
        """The expected behaviour, landed, no collision, a whole log."""
        return (
            self.measured == self.row.expected(self.link)
            and self.landed
            and self.collisions == 0
            and self.log == "whole"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "row": self.row.name, "fault": self.row.fault, "link": self.link, "seed": self.seed,
            "expected": self.row.expected(self.link), "measured": self.measured,
            "landed": self.landed, "collisions": self.collisions,
            "termination": self.termination, "log": self.log,
            "ok": self.ok, "wall_s": round(self.wall_s, 1), "run_dir": str(self.run_dir),
            "note": self.note,
        }  # fmt: skip


def measured_behaviour(summary: dict[str, Any]) -> str:
    """The behaviour a run showed, from its state sequence and termination reason."""
    states = [str(s) for s in summary.get("states", [])]
    reason = str(summary.get("termination_reason", ""))
    down = next((i for i, s in enumerate(states) if s in ("land", "emergency_land")), None)
    if down is None or down == 0:
        return LAND if down == 0 else "error"
    if states[down - 1] != "return_home":
        return LAND
    if reason.startswith(("battery", "geofence")):
        return RETURN
    return HOLD if "hold" in states else CARRY_ON


def log_status(log: Path, decisions: int) -> str:
    """``whole`` when the log reads back with its config and every decision."""
    from flightstack.app.replay import read_log

    try:
        config, logged = read_log(log)
    except Exception as e:  # noqa: BLE001 (any reader failure is the finding, not a crash)
        return f"incomplete: {type(e).__name__}: {e}"
    if not config:
        return "incomplete: no config"
    if len(logged) != decisions:
        return f"incomplete: {len(logged)} of {decisions} decisions"
    return "whole"


def row_options(row: FaultRow, link: str, seed: int, run_dir: Path) -> SitlOptions:
    """The SITL run of one row (its inputs written into ``run_dir``)."""
    from flightstack.app.fault_inputs import damaged_model, pockets_world

    run_dir.mkdir(parents=True, exist_ok=True)
    world = None
    if row.world == "pockets":
        world = run_dir / "pockets_world.json"
        pockets_world(PROFILE, DENSITY, seed, world)
    model = shipped_model(PROFILE)
    if row.damaged_model:
        model = damaged_model(shipped_model(PROFILE), run_dir / "damaged_model.onnx")
    budget = dataclasses.replace(MissionConfig.for_profile(PROFILE).budget,
                                 max_flight_time_s=BUDGET_S)  # fmt: skip
    return SitlOptions(link=link, profile=PROFILE, density=DENSITY, seed=seed, model=model,
                       speedup=SPEEDUP, out=run_dir, wall_timeout_s=240.0,
                       mission={"budget": budget}, faults=row.faults_path(link),
                       world=world)  # fmt: skip


def run_row(row: FaultRow, link: str, seed: int, run_dir: Path) -> RowResult:
    """Fly one row and judge it (an error of the run is a failed row, not a crash)."""
    t0 = time.monotonic()
    try:
        result = run_sitl(row_options(row, link, seed, run_dir))
    except (FlightstackError, OSError) as e:
        return RowResult(row, link, seed, "error", False, None, f"error: {e}", "not read",
                         time.monotonic() - t0, run_dir)  # fmt: skip
    s = result.summary
    notes = [] if s.get("selector_used") == "policy" else [f"selector {s.get('selector_used')}"]
    late = late_takeoff_s(run_dir / "ground_truth.json")
    if late is not None:
        notes.append(f"host overloaded: first arming at t={late:.0f} s, after the faults begin")
    note = "; ".join(notes)
    return RowResult(
        row, link, seed, measured_behaviour(s), bool(s.get("landed")), s.get("collisions"),
        str(s.get("termination_reason")), log_status(run_dir / "flight.mcap", s["decisions"]),
        time.monotonic() - t0, run_dir, note,
    )  # fmt: skip


FAULTS_BEGIN_S = 50.0
"""Vehicle time at which the shipped fault files begin, s (after the emulator boots)."""


def late_takeoff_s(ground_truth: Path) -> float | None:
    """The first arming's vehicle time when it came after ``FAULTS_BEGIN_S``, else None.

    A loaded host can take that long to connect and arm (10x real time): the row then did
    not test what it names, which the table says instead of judging silently.
    """
    try:
        events = json.loads(ground_truth.read_text(encoding="utf-8")).get("events", [])
    except (OSError, ValueError, AttributeError):
        return None
    armed = [float(e["t"]) for e in events if "Arming" in str(e.get("text", "")) and "t" in e]
    return armed[0] if armed and armed[0] >= FAULTS_BEGIN_S else None


def run_matrix(
    links: list[str],
    seeds: list[int],
    out: Path,
    rows: tuple[FaultRow, ...] = ROWS,
    report: Callable[[RowResult], None] | None = None,
) -> list[RowResult]:
    """Every row x link x seed, one mission at a time; ``report`` hears each result."""
    results = []
    for link in links:
        for seed in seeds:
            for row in rows:
                r = run_row(row, link, seed, out / f"{link}-{seed}-{row.name}")
                results.append(r)
                if report is not None:
                    report(r)
                if r.termination.startswith("operator interrupt"):
                    return results  # Ctrl-C / SIGTERM: that mission landed; stop here
    return results


def format_row(r: RowResult) -> str:
    """One table line."""
    hits = "?" if r.collisions is None else str(r.collisions)
    verdict = "ok" if r.ok else "FAIL"
    note = f"  [{r.note}]" if r.note else ""
    return (f"{r.row.name:<20} {r.link:<9} {r.seed:>4}  {r.row.expected(r.link):<8} "
            f"{r.measured:<8} "
            f"{'yes' if r.landed else 'NO':<6} {hits:>4}  {verdict:<4}  {r.log:<10} "
            f"{r.wall_s:5.0f}  {r.termination}{note}")  # fmt: skip


HEADER = (f"{'row':<20} {'link':<9} {'seed':>4}  {'expected':<8} {'measured':<8} "
          f"{'landed':<6} {'hits':>4}  {'ok':<4}  {'log':<10} {'wall':>5}  "
          "termination")  # fmt: skip


def _say(text: str, stream: Any = None) -> None:
    out = stream if stream is not None else sys.stdout
    out.write(text + "\n")
    out.flush()


def _parser() -> Any:
    import argparse

    rows = "\n".join(f"  {r.name:<20} {r.fault} -> {_expectations(r)}" for r in ROWS)
    p = argparse.ArgumentParser(
        prog="flightstack faults",
        description="Fly a SITL mission under each fault of the matrix and judge what the "
        "stack did against the behaviour expected beforehand; exit 0 only when every row "
        "is as expected, landed, without collision and with a whole log.",
        epilog=f"rows (fault files in {FAULTS_DIR}):\n{rows}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--link", choices=("mavlink", "crazyflie", "both"), default="both",
                   help="links to fly the rows on (default: %(default)s)")  # fmt: skip
    p.add_argument(
        "--seeds", type=int, default=3, help="world seeds 0..N-1 per link (default: %(default)s)"
    )
    p.add_argument("--out", type=Path, help="runs folder (default runs/faults-<time>)")
    p.add_argument("--rows", help="comma-separated row names (default: all)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    return p


def _expectations(row: FaultRow) -> str:
    links = "; ".join(f"{link}: {e}" for link, e, _ in row.per_link)
    return f"{row.expect} ({links})" if links else row.expect


def _select_rows(names: str | None) -> tuple[FaultRow, ...]:
    if not names:
        return ROWS
    by_name = {r.name: r for r in ROWS}
    unknown = [n for n in names.split(",") if n not in by_name]
    if unknown:
        raise FlightstackError(f"--rows: unknown row(s) {', '.join(unknown)}; see --help")
    return tuple(by_name[n] for n in names.split(","))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``flightstack faults``; 0 only when every row met its expectation."""
    args = _parser().parse_args(argv)
    try:
        rows = _select_rows(args.rows)
        if args.seeds < 1:
            raise FlightstackError(f"--seeds must be >= 1, got {args.seeds}")
    except FlightstackError as e:
        _say(f"error: {e}", sys.stderr)
        return 2
    links = ["mavlink", "crazyflie"] if args.link == "both" else [args.link]
    out = args.out or Path("runs") / f"faults-{time.strftime('%Y%m%d-%H%M%S')}"
    if not args.json:
        _say(HEADER)
    t0 = time.monotonic()
    report = None if args.json else (lambda r: _say(format_row(r)))
    results = run_matrix(links, list(range(args.seeds)), out, rows, report)
    failed = [r for r in results if not r.ok]
    out.mkdir(parents=True, exist_ok=True)
    table = [r.to_dict() for r in results]
    (out / "faults.json").write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    if args.json:
        _say(json.dumps(table, indent=2))
    else:
        wall = time.monotonic() - t0
        _say(f"{len(results) - len(failed)}/{len(results)} rows as expected in "
             f"{wall / 60.0:.1f} min; results in {out / 'faults.json'}")  # fmt: skip
    return 0 if not failed else 1
