"""``flightstack bench-mission``: per-decision latency of a SITL mission, flight stack on one core.

It flies one SITL mission (``flightstack.app.sitl``) with the flight stack pinned to one CPU
(the emulator runs on the others) and prints, for each stage of a decision, the p50 / p99 /
max wall time over the mission's decisions: map update (one range-scan fusion), frontiers
(flight mask + detection + reachability + blacklist), selection, plan (A* + shortcut), and
the total: one scan fusion plus the whole decision's wall time (the stages and the work
between them, such as the termination check). The target is a p99 total of at most
``TARGET_P99_MS`` at 200x200 cells. The ``cpu_ms`` row is the mission thread's CPU time over
the same decision: where the wall total spikes and it does not, the decision waited for the
scheduler (other threads of the process or other processes), not for computation.

After the mission (emulator stopped, still on the one core) it replays every logged decision
``--replay-repeats`` times (``flightstack.app.bench_replay``): the decision's own cost with
no other thread of the process running, over several times as many samples, and the host's
jitter on a fixed NumPy workload for comparison. The exit status follows the in-flight p99.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from flightstack.app.bench_replay import host_jitter_ms, percentiles, replay_latency
from flightstack.app.sitl import SitlOptions, run_sitl

TARGET_P99_MS = 30.0
STAGES = ("map_ms", "frontiers_ms", "select_ms", "plan_ms", "total_ms", "cpu_ms")


def _last_cpu() -> int:
    if hasattr(os, "sched_getaffinity"):
        return max(os.sched_getaffinity(0))
    return 0


def run_bench(args: argparse.Namespace) -> int:
    """Fly the benchmark mission and print the table; 0 when the p99 target is met."""
    out = Path("runs") / time.strftime(f"bench-mission-{args.link}-%Y%m%d-%H%M%S")
    opts = SitlOptions(link=args.link, seed=args.seed, selector=args.selector, model=args.model,
                       speedup=args.speedup, out=out, pin_cpu=_last_cpu(),
                       vehicle=args.vehicle)  # fmt: skip
    result = run_sitl(opts)
    table = result.summary.get("latency_ms", {})
    rows = {stage: table.get(stage) for stage in STAGES}
    total = rows.get("total_ms") or {}
    ok = bool(total) and total["p99"] <= TARGET_P99_MS
    repeats = int(getattr(args, "replay_repeats", 0))
    replayed = replay_latency(out / "flight.mcap", repeats) if repeats > 0 else []
    replay_rows = percentiles(replayed)
    jitter = host_jitter_ms() if repeats > 0 else {}
    report = {"decisions": result.summary.get("decisions"), "latency_ms": rows,
              "replay": {"repeats": repeats, "samples": len(replayed), "latency_ms": replay_rows},
              "host_jitter_ms": jitter, "target_p99_ms": TARGET_P99_MS, "ok": ok,
              "run": str(out)}  # fmt: skip
    (out / "bench.json").write_text(json.dumps(report, indent=2) + "\n")
    if args.json:
        print(json.dumps(report))
        return 0 if ok else 1
    print(
        f"bench-mission: {result.summary.get('decisions')} decisions, {args.link}, seed "
        f"{args.seed}, selector {result.summary.get('selector_used')}, 200x200 map, one core"
    )
    print(f"{'stage':<14}{'p50 ms':>10}{'p99 ms':>10}{'max ms':>10}")
    for stage, row in rows.items():
        if row:
            print(f"{stage:<14}{row['p50']:>10.2f}{row['p99']:>10.2f}{row['max']:>10.2f}")
    verdict = "meets" if ok else "misses"
    print(
        f"p99 total {total.get('p99', float('nan')):.2f} ms {verdict} the "
        f"{TARGET_P99_MS:.0f} ms target"
    )
    if replay_rows:
        print(f"replayed: {len(replayed)} runs ({repeats} per decision), one core, no other thread")
        for stage, row in replay_rows.items():
            print(f"{stage:<14}{row['p50']:>10.2f}{row['p99']:>10.2f}{row['max']:>10.2f}")
        print(f"host jitter, fixed work: p50 {jitter['p50']:.2f} ms, p99 {jitter['p99']:.2f} ms, "
              f"max {jitter['max']:.2f} ms")  # fmt: skip
    print(f"run folder: {out}")
    return 0 if ok else 1
