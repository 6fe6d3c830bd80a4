# ruff: noqa: T201 (a command-line script: it prints its table)
"""Missions on the real ArduCopter firmware against the emulated one (issue 20, point 3).

    ARDUCOPTER_SITL=/path/to/arducopter python scripts/arducopter_missions.py
        [--seeds 0-9] [--autopilots arducopter emulated] [--speedup 5] [--emulated-speedup 10]
        [--selector policy] [--out runs/arducopter] [--timeout 600]

Per seed (default profile, medium density, the generic quad over MAVLink), one
``flightstack sitl --autopilot A`` run per autopilot, each in its own process and one at a
time (lockstep SITL is CPU bound). A row of the real firmware passes when it landed,
``complete``, at least 95 % of the reachable free area known, no collision; the flown path
(``exploration_path_m``, the odometer until exploration ended) is compared with the same
seed flown on the emulated autopilot: the mean within 10 % and at least 9 of 10 seeds within
20 %. Prints the table, writes ``missions.json`` and exits 0 only when all of that holds.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

COVERAGE_MIN = 0.95
MEAN_TOLERANCE = 0.10
SEED_TOLERANCE = 0.20
SEEDS_WITHIN = 0.9


def parse_seeds(text: str) -> list[int]:
    """``0-9`` or ``1,4,7``."""
    if "-" in text:
        lo, hi = text.split("-", 1)
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(",") if s]


def run_one(autopilot: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """One mission in a child process: its summary plus the process's wall time."""
    out = args.out / f"{autopilot}-{seed}"
    cmd = [sys.executable, "-m", "flightstack", "sitl", "--link", "mavlink", "--vehicle",
           "generic", "--autopilot", autopilot, "--seed", str(seed), "--profile", "default",
           "--density", "medium", "--selector", args.selector, "--speedup",
           str(args.speedup if autopilot == "arducopter" else args.emulated_speedup),
           "--out", str(out), "--timeout", str(args.timeout)]  # fmt: skip
    t0 = time.monotonic()
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout + 180)
        status = done.returncode
    except subprocess.TimeoutExpired:
        status = -1
    wall = time.monotonic() - t0
    try:
        summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        summary = {"termination_reason": f"no summary (exit {status})"}
    summary["process_wall_s"] = wall
    summary["exit_status"] = status
    return summary


def mission_ok(row: dict[str, Any]) -> bool:
    """Landed, complete, >= 95 % known, no collision."""
    return bool(
        row.get("landed")
        and row.get("termination_reason") == "complete"
        and (row.get("coverage") or 0.0) >= COVERAGE_MIN
        and row.get("collisions") == 0
    )


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def table(seeds: list[int], rows: dict[str, dict[int, dict[str, Any]]]) -> list[str]:
    """The printed table, one line per (seed, autopilot)."""
    lines = [
        f"{'seed':>4} {'autopilot':<10} {'path m':>7} {'total m':>7} {'ratio':>6} {'cover':>6} "
        f"{'landed':>6} {'reason':<16} {'coll':>4} {'flight s':>8} {'wall s':>7}"
    ]
    for seed in seeds:
        base = rows.get("emulated", {}).get(seed, {}).get("exploration_path_m")
        for autopilot, by_seed in rows.items():
            r = by_seed.get(seed, {})
            path = r.get("exploration_path_m")
            ratio = path / base if path is not None and base else None
            lines.append(
                f"{seed:>4} {autopilot:<10} {_fmt(path, '7.1f')} "
                f"{_fmt(r.get('path_length_m'), '7.1f')} {_fmt(ratio, '6.2f')} "
                f"{_fmt(r.get('coverage'), '6.1%')} {r.get('landed')!s:>6} "
                f"{str(r.get('termination_reason'))[:16]:<16} {r.get('collisions')!s:>4} "
                f"{_fmt(r.get('flight_time_s'), '8.1f')} {_fmt(r.get('process_wall_s'), '7.1f')}"
            )
    return lines


def verdict(seeds: list[int], rows: dict[str, dict[int, dict[str, Any]]]) -> list[str]:
    """What fails (empty when point 3 holds)."""
    real, emu = rows.get("arducopter", {}), rows.get("emulated", {})
    fails = [f"seed {s}: mission" for s in seeds if not mission_ok(real.get(s, {}))]
    pairs = [
        (real[s]["exploration_path_m"], emu[s]["exploration_path_m"])
        for s in seeds
        if s in real and s in emu and real[s].get("exploration_path_m") and
        emu[s].get("exploration_path_m")
    ]  # fmt: skip
    if not pairs:
        return [*fails, "no path pairs to compare"]
    mean_ratio = statistics.fmean(p for p, _ in pairs) / statistics.fmean(e for _, e in pairs)
    within = sum(abs(p / e - 1.0) <= SEED_TOLERANCE for p, e in pairs)
    print(f"mean flown path {mean_ratio:.3f}x emulated; {within}/{len(pairs)} seeds within 20 %")
    if abs(mean_ratio - 1.0) > MEAN_TOLERANCE:
        fails.append(f"mean path ratio {mean_ratio:.3f}")
    if within < SEEDS_WITHIN * len(pairs):
        fails.append(f"{within}/{len(pairs)} seeds within 20 %")
    return fails


def main() -> int:
    """Run, print, save; exit 0 when point 3 holds."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="0-9")
    p.add_argument("--autopilots", nargs="+", default=["arducopter", "emulated"])
    p.add_argument("--selector", default="policy")
    p.add_argument("--speedup", type=float, default=5.0, help="real firmware's speed-up")
    p.add_argument("--emulated-speedup", type=float, default=10.0)
    p.add_argument("--timeout", type=float, default=600.0)
    p.add_argument("--out", type=Path, default=Path("runs/arducopter"))
    args = p.parse_args()
    seeds = parse_seeds(args.seeds)
    rows: dict[str, dict[int, dict[str, Any]]] = {a: {} for a in args.autopilots}
    for seed in seeds:
        for autopilot in args.autopilots:
            rows[autopilot][seed] = run_one(autopilot, seed, args)
            print(table([seed], {autopilot: {seed: rows[autopilot][seed]}})[1], flush=True)
    print("\n".join(table(seeds, rows)))
    fails = verdict(seeds, rows)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "missions.json").write_text(json.dumps({"rows": rows, "fails": fails}, indent=2))
    print("PASS" if not fails else "FAIL: " + "; ".join(fails))
    return 0 if not fails else 1


if __name__ == "__main__":
    sys.exit(main())
