# ruff: noqa: T201 (a command-line script: it prints its table)
r"""Where two flights of the same world part ways, and how repeatable flights are.

    python scripts/flight_divergence.py runs/A [runs/B ...] [--goal-tol 0.3]

Every acceptance run (``scripts/sitl_acceptance.py``'s folders) flies each world once per
link; two runs fly it twice more. For every pair of flights of one (profile, density, seed,
selector) this reads both flight logs' decisions and prints the first decision whose chosen
goal lies more than ``--goal-tol`` apart, with what differed there: the map cells whose state
differs, the distance between the two decision poses, the frontiers each saw. Pooled per
selector:

* how many pairs lie within 15 % of each other (the path criterion's tolerance);
* the per-flight spread they imply, ``sd = rms(ln(a / b)) / sqrt(2)``;
* the training env's own spread on the same worlds, its episodes differing only in the lidar
  noise stream (``env_paths_m`` of the acceptance rows), for comparison.

A row-by-row criterion "95 % of rows within 15 % of the env" needs a per-flight spread of at
most ``0.15 / 1.96 = 0.077``: flights that part ways more than that, whatever the env, cannot
meet it.

    python scripts/flight_divergence.py runs/A --env [--variant NAME:field=value,...]

``--env`` lays every flight next to the training env's episode of its world and selector
(lidar-noise draw 0; ``--variant`` overrides ``EnvConfig`` fields as ``env_agreement.py``
does) and prints where they part, in the same terms, plus how far the flight's map reaches
past the env's there (cells the flight knows and the env does not) and whether the env's goal
lies outside the flight's geofence. Pooled per selector: the mean flown / env ratio, the rows
within 15 %, and the median parting decision.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

# Sibling scripts, not a package: one key of a flown row, one agreement rule for two flights.
from env_agreement import Key, env_episode, parse_variant, paths_agree, row_key
from sitl_acceptance import PATH_TOLERANCE, path_ok


@dataclass(frozen=True)
class Flight:
    """One mission folder: its summary and its logged decisions."""

    folder: Path
    key: Key
    link: str
    path_m: float
    decisions: list[dict[str, Any]]


@dataclass(frozen=True)
class Divergence:
    """Where a pair of flights first chose differently.

    Attributes:
        index: The first decision whose goals lie apart (the shorter flight's count when none).
        cells: Map cells whose state differs at that decision (-1 when none diverged).
        pose_m: Distance between the two decision poses there, m (nan when none diverged).
        frontiers: Frontiers each flight saw there ((-1, -1) when none diverged).
    """

    index: int
    cells: int
    pose_m: float
    frontiers: tuple[int, int]


def _goal(decision: dict[str, Any]) -> tuple[float, float] | None:
    goal = decision.get("goal_xy")
    return None if goal is None else (float(goal[0]), float(goal[1]))


def first_divergence(
    a: list[dict[str, Any]], b: list[dict[str, Any]], goal_tol_m: float
) -> Divergence:
    """The first decision at which ``a`` and ``b`` (``/decision`` messages) choose apart."""
    from flightstack.app.schemas import unpack_states

    for k, (da, db) in enumerate(zip(a, b, strict=False)):
        ga, gb = _goal(da), _goal(db)
        if ga is not None and gb is not None and math.dist(ga, gb) <= goal_tol_m:
            continue
        if ga is None and gb is None:
            continue
        sa, sb = da["spec"], db["spec"]
        cells = -1
        if (sa["rows"], sa["cols"]) == (sb["rows"], sb["cols"]):
            ma = unpack_states(da["states"], sa["rows"], sa["cols"])
            mb = unpack_states(db["states"], sb["rows"], sb["cols"])
            cells = int(np.count_nonzero(ma != mb))
        pa, pb = da["pose"], db["pose"]
        pose_m = math.hypot(pa["x"] - pb["x"], pa["y"] - pb["y"])
        return Divergence(k, cells, pose_m, (len(da["frontiers"]), len(db["frontiers"])))
    return Divergence(min(len(a), len(b)), -1, math.nan, (-1, -1))


def load_flight(folder: Path) -> Flight | None:
    """A mission folder's flight, or None where it has no summary or no flight log."""
    from flightstack.app import flightlog

    summary_path, log = folder / "summary.json", folder / "flight.mcap"
    if not summary_path.exists() or not log.exists():
        return None
    s = json.loads(summary_path.read_text())
    path = s.get("exploration_path_m")
    if path is None:
        return None
    decisions = flightlog.read_log(log, topics=["/decision"]).topic("/decision")
    return Flight(folder, row_key(s), str(s["link"]), float(path), decisions)


def pairs(flights: list[Flight]) -> list[tuple[Flight, Flight]]:
    """Every pair of flights of the same (profile, density, seed, selector)."""
    by: dict[Key, list[Flight]] = {}
    for f in flights:
        by.setdefault(f.key, []).append(f)
    return [p for key in sorted(by) for p in itertools.combinations(by[key], 2)]


def flight_sd(ratios: list[float]) -> float:
    """Per-flight log spread implied by pairs' path ratios: rms(ln r) / sqrt(2)."""
    if not ratios:
        return math.nan
    return math.sqrt(statistics.fmean([math.log(r) ** 2 for r in ratios]) / 2.0)


def env_sd(rows: list[dict[str, Any]]) -> float:
    """Pooled per-world log spread of the env's noise draws (``env_paths_m``), or nan."""
    variances = []
    seen: set[Key] = set()
    for r in rows:
        key = row_key(r)
        paths = [p for p in r.get("env_paths_m") or [] if p]
        if key in seen or len(paths) < 2:
            continue
        seen.add(key)
        variances.append(statistics.variance([math.log(p) for p in paths]))
    return math.sqrt(statistics.fmean(variances)) if variances else math.nan


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="acceptance run folders")
    p.add_argument("--goal-tol", type=float, default=0.3, help="goals this close agree, m")
    p.add_argument("--env", action="store_true", help="each flight against its env episode")
    p.add_argument("--variant", default="base", help="EnvConfig overrides, NAME:field=value,...")
    p.add_argument("--model", type=Path, default=Path("models/frontier_policy.onnx"))
    return p


def extra_cells(env: dict[str, Any], flight: dict[str, Any]) -> tuple[int, int]:
    """(cells the flight's map knows and the env's does not, and the reverse) at a decision."""
    from flightstack.app.schemas import unpack_states

    se, sf = env["spec"], flight["spec"]
    if (se["rows"], se["cols"]) != (sf["rows"], sf["cols"]):
        return -1, -1
    known_e = unpack_states(env["states"], se["rows"], se["cols"]) != -1
    known_f = unpack_states(flight["states"], sf["rows"], sf["cols"]) != -1
    return int(np.count_nonzero(known_f & ~known_e)), int(np.count_nonzero(known_e & ~known_f))


def outside_fence(decision: dict[str, Any], margin_m: float) -> bool:
    """True when the decision's goal cell lies outside the flight's geofence of ``margin_m``.

    The fence is the flight's own mask (``flightstack.mission.decision.arena_fence``).
    """
    from flightstack.core.types import GridSpec
    from flightstack.mission.decision import arena_fence

    goal, sp = _goal(decision), decision["spec"]
    if goal is None:
        return False
    spec = GridSpec(sp["origin_x"], sp["origin_y"], sp["resolution_m"], sp["rows"], sp["cols"])
    row, col = spec.cell_of(*goal)
    return not (spec.contains_cell(row, col) and arena_fence(spec, margin_m)[row, col])


def against_env(flights: list[Flight], args: argparse.Namespace) -> int:
    """Print each flight against its env episode, and the pooled figures per selector."""
    from flightstack.mission.config import MissionConfig

    name, overrides = parse_variant(args.variant)
    print(f"env variant {name} {overrides}")
    head = (
        f"{'density':8} {'selector':8} {'seed':>4}  {'link':10} {'part':>4} {'of':>7} "
        f"{'cells':>5} {'pose m':>6} {'+fl/+env':>8} {'fence':>5}  {'flown':>6} {'env':>6}"
    )
    print(head)
    pooled: dict[str, list[tuple[Divergence, float]]] = {}
    envs: dict[Key, tuple[list[dict[str, Any]], float]] = {}
    for f in flights:
        if f.key not in envs:
            record: list[dict[str, Any]] = []
            path_m, _ = env_episode(f.key, args.model, overrides, 0, record)
            envs[f.key] = (record, path_m)
        record, env_m = envs[f.key]
        d = first_divergence(record, f.decisions, args.goal_tol)
        more = (-1, -1)
        fence = ""
        if d.index < min(len(record), len(f.decisions)):
            more = extra_cells(record[d.index], f.decisions[d.index])
            margin = MissionConfig.for_profile(f.key[0]).failsafe.geofence_margin_m
            fence = "out" if outside_fence(record[d.index], margin) else "in"
        pooled.setdefault(f.key[3], []).append((d, f.path_m / env_m))
        of = f"{len(f.decisions)}/{len(record)}"
        print(f"{f.key[1]:8} {f.key[3]:8} {f.key[2]:4d}  {f.link:10} {d.index:4d} {of:>7} "
              f"{d.cells:5d} {d.pose_m:6.2f} {more[0]:>4d}/{more[1]:<3d} {fence:>5}  "
              f"{f.path_m:6.1f} {env_m:6.1f}")  # fmt: skip
    print()
    for selector, items in sorted(pooled.items()):
        ratios = [r for _, r in items]
        within = sum(path_ok(r) for r in ratios)
        index = statistics.median(d.index for d, _ in items)
        at0 = sum(d.index == 0 for d, _ in items)
        print(f"{selector}: {len(items)} flights, {within} within 15 % of the env (draw 0), mean "
              f"flown / env {statistics.fmean(ratios):.3f}; they part at decision {index:g} "
              f"(median), {at0} at the first")  # fmt: skip
    return 0


def main(argv: list[str] | None = None) -> int:
    """Print the pairs and the pooled figures; 1 when no pair was found."""
    args = _parser().parse_args(argv)
    flights: list[Flight] = []
    rows: list[dict[str, Any]] = []
    for run in args.runs:
        acc = run / "acceptance.json"
        if acc.exists():
            data = json.loads(acc.read_text())
            rows += data["rows"] if isinstance(data, dict) else data
        flights += [f for d in sorted(run.iterdir()) if d.is_dir() and (f := load_flight(d))]
    if args.env:
        if not flights:
            print("no flight with a summary and a log in these runs", file=sys.stderr)
            return 1
        return against_env(flights, args)
    found = pairs(flights)
    if not found:
        print("no world was flown twice in these runs", file=sys.stderr)
        return 1
    print(f"{'density':8} {'selector':8} {'seed':>4}  {'links':22} {'part':>4} {'of':>7} "
          f"{'cells':>5} {'pose m':>6} {'front':>5}  {'a m':>6} {'b m':>6} within")  # fmt: skip
    pooled: dict[str, list[tuple[Divergence, float, bool]]] = {}
    for a, b in found:
        d = first_divergence(a.decisions, b.decisions, args.goal_tol)
        within = paths_agree(a.path_m, b.path_m)
        pooled.setdefault(a.key[3], []).append((d, a.path_m / b.path_m, within))
        of = f"{len(a.decisions)}/{len(b.decisions)}"
        print(f"{a.key[1]:8} {a.key[3]:8} {a.key[2]:4d}  {a.link + '/' + b.link:22} "
              f"{d.index:4d} {of:>7} {d.cells:5d} {d.pose_m:6.2f} "
              f"{d.frontiers[0]:2d}/{d.frontiers[1]:<2d}  {a.path_m:6.1f} {b.path_m:6.1f} "
              f"{'yes' if within else 'no'}")  # fmt: skip
    print()
    for selector, items in sorted(pooled.items()):
        ratios = [r for _, r, _ in items]
        agreed = sum(w for _, _, w in items)
        parted = [d for d, _, _ in items if d.cells >= 0]
        at0 = sum(d.index == 0 for d in parted)
        cells = statistics.median(d.cells for d in parted) if parted else math.nan
        index = statistics.median(d.index for d, _, _ in items)
        env = env_sd([r for r in rows if r.get("selector") == selector])
        print(f"{selector}: {len(items)} pairs, {agreed} within 15 % of each other; per-flight "
              f"log-sd {flight_sd(ratios):.3f} (the env's own, noise draws only: {env:.3f}; "
              f"95 % within 15 % needs <= {PATH_TOLERANCE / 1.96:.3f}); they part at decision "
              f"{index:g} (median), {at0} of {len(parted)} at the first, over a median "
              f"{cells:g} map cells")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
