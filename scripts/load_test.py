# ruff: noqa: T201 (a command-line script: it prints its figures)
"""A SITL mission under load: telemetry flooded at 10x and garbage to every UDP port.

    python scripts/load_test.py [--link mavlink|crazyflie|both] [--seed N] [--out DIR] [--json]
        [--profile arena] [--density medium] [--speedup 10] [--scale 10] [--rate 1000]

Per link it flies the same mission twice with ``flightstack sitl``: a baseline, then under
load: the emulator sends every telemetry stream at ``--scale`` times its rate
(``--telemetry-scale``: MAVLink streams, CRTP log blocks) while ``load_flood.Flooder`` sends
``--rate`` garbage datagrams a second (random, MAVLink-like with wrong CRCs, CRTP-like) to
every loopback UDP port the flight stack and its emulator have bound (found in ``/proc``,
Linux). It prints per run: completed, landed, coverage, collisions; the executive's setpoint
stream (``/setpoint`` in ``flight.mcap``: mean and worst 1-s window on the vehicle clock, Hz,
and the mean on the wall clock); decision latency (``/decision`` timings: p50 / p95 / p99 /
max of the whole decision, ms, wall) against the bench target; the datagrams sent and what
each side counted (``summary.json``'s ``link_stats``).

Acceptance, per link, under load: the mission completes and lands with no collision, the
setpoint stream's worst 1-s window is at least 20 Hz, and the decision p99 is within
``BENCH_P99_MS`` (README, ``flightstack bench-mission``'s target) or, on a host whose own
baseline already misses it, within ``SLACK`` of that baseline. Exit status 0 only when every
condition holds. The arena profile (5x5 m) flies about 2 minutes of vehicle time, 15-25 s of
wall time at 10x.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from load_flood import Flooder

from flightstack.app.flightlog import read_log

MIN_SETPOINT_HZ = 20.0
BENCH_P99_MS = 30.0
"""Decision-latency target of ``flightstack bench-mission`` (README: p99, 30 ms)."""
SLACK = 1.25
"""Allowed p99 growth over the same host's baseline when the baseline misses the target."""
COMPLETED = ("complete", "coverage plateau")
"""Termination reasons of a mission explored to its end (``flightstack.mission.termination``)."""


def setpoint_rates(times_s: list[float], window_s: float = 1.0) -> tuple[float, float]:
    """(mean, worst ``window_s`` window) rate of a stream of stamps, Hz.

    Windows start every 0.1 s from the first stamp to the last one less ``window_s``.
    """
    t = np.sort(np.asarray(times_s, dtype=np.float64))
    if t.size < 2 or t[-1] - t[0] < window_s:
        return 0.0, 0.0
    mean = (t.size - 1) / (t[-1] - t[0])
    starts = np.arange(t[0], t[-1] - window_s + 1e-9, 0.1)
    counts = np.searchsorted(t, starts + window_s, "left") - np.searchsorted(t, starts, "left")
    return float(mean), float(counts.min() / window_s)


def analyse(run_dir: Path) -> dict[str, Any]:
    """What one run folder says: summary figures, setpoint stream, decision latency."""
    summary = json.loads((run_dir / "summary.json").read_text())
    log = read_log(run_dir / "flight.mcap", ["/setpoint", "/decision"])
    sp = [m for m in log.messages if m.topic == "/setpoint"]
    mean_hz, worst_hz = setpoint_rates([m.log_time_ns / 1e9 for m in sp])
    wall_hz, _ = setpoint_rates([m.publish_time_ns / 1e9 for m in sp])
    total = [float(d["timing_ms"]["total_ms"]) for d in log.topic("/decision")]
    lat = {
        f"p{q}": round(float(np.percentile(total, q)), 2) if total else None for q in (50, 95, 99)
    }
    lat["max"] = round(max(total), 2) if total else None
    return {
        "termination_reason": summary["termination_reason"],
        "completed": summary["final_state"] == "done"
        and summary["termination_reason"] in COMPLETED,
        "landed": bool(summary["landed"]),
        "coverage": summary["coverage"],
        "collisions": summary["collisions"],
        "flight_time_s": summary["flight_time_s"],
        "wall_time_s": summary["wall_time_s"],
        "decisions": len(total),
        "setpoints": len(sp),
        "setpoint_hz": round(mean_hz, 2),
        "setpoint_worst_1s_hz": round(worst_hz, 2),
        "setpoint_wall_hz": round(wall_hz, 1),
        "latency_ms": lat,
        "link_stats": summary.get("link_stats", {}),
        "log_complete": log.complete,
    }


def fly(args: argparse.Namespace, link: str, loaded: bool) -> dict[str, Any]:
    """One ``flightstack sitl`` run, flooded when ``loaded``; its figures."""
    run_dir = args.out / f"{link}-{'load' if loaded else 'baseline'}"
    cmd = [sys.executable, "-m", "flightstack", "sitl", "--link", link,
           "--profile", args.profile, "--density", args.density, "--seed", str(args.seed),
           "--speedup", str(args.speedup), "--out", str(run_dir),
           "--timeout", str(args.timeout)]  # fmt: skip
    if loaded:
        cmd += ["--telemetry-scale", str(args.scale)]
    run_dir.mkdir(parents=True, exist_ok=True)
    with (run_dir / "sitl.out").open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
        flooder = (
            Flooder(proc.pid, args.rate, max_s=args.timeout + 30, seed=args.seed).start()
            if loaded
            else None
        )
        try:
            rc = proc.wait(timeout=args.timeout + 60)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait()
        finally:
            if flooder is not None:
                flooder.stop()
    row: dict[str, Any] = {"link": link, "load": loaded, "rc": rc, "run_dir": str(run_dir)}
    if flooder is not None:
        row["flood"] = {
            "datagrams": flooder.total,
            "ports": {str(p): n for p, n in sorted(flooder.sent.items())},
            "per_port_hz": round(
                max(flooder.sent.values(), default=0) / max(flooder.active_s, 1e-9)
            ),
            "send_errors": flooder.errors,
        }
    try:
        row.update(analyse(run_dir))
    except (OSError, ValueError, KeyError) as e:
        row["error"] = f"no results in {run_dir}: {e}"
    return row


def verdict(base: dict[str, Any], load: dict[str, Any]) -> dict[str, bool]:
    """The acceptance conditions of one link's loaded run."""
    if "error" in load or "error" in base:
        return {"results": False}
    p99, base_p99 = load["latency_ms"]["p99"], base["latency_ms"]["p99"]
    budget = BENCH_P99_MS if base_p99 <= BENCH_P99_MS else SLACK * base_p99
    return {
        "completed": bool(load["completed"]),
        "landed": bool(load["landed"]),
        "no_collision": load["collisions"] == 0,
        "setpoints_20hz": load["setpoint_worst_1s_hz"] >= MIN_SETPOINT_HZ,
        "latency": p99 is not None and p99 <= budget,
    }


def _counters(row: dict[str, Any]) -> str:
    stats = row.get("link_stats", {})
    bridge = stats.get("bridge", {})
    emu = {k: v for kind in stats.get("emulator", {}).values() for k, v in kind.items()
           if k not in ("rx_messages", "rx_packets", "tx")}  # fmt: skip
    return f"bridge {dict(sorted(bridge.items()))}; emulator {dict(sorted(emu.items()))}"


def print_table(rows: list[dict[str, Any]], verdicts: dict[str, dict[str, bool]]) -> None:
    """The human-readable table."""
    print(f"{'link':10} {'run':8} {'end':14} {'land':5} {'cov':>6} {'coll':>4} "
          f"{'sp Hz':>6} {'worst':>6} {'wallHz':>7} {'p50':>6} {'p95':>6} {'p99':>6} "
          f"{'max':>6} {'sent':>8}")  # fmt: skip
    for r in rows:
        if "error" in r:
            print(f"{r['link']:10} {'load' if r['load'] else 'base':8} {r['error']}")
            continue
        lat = r["latency_ms"]
        cov = r["coverage"] or 0.0
        sent = r.get("flood", {}).get("datagrams", 0)
        print(f"{r['link']:10} {'load' if r['load'] else 'base':8} "
              f"{r['termination_reason'][:14]:14} {'yes' if r['landed'] else 'NO':5} "
              f"{cov:6.1%} {r['collisions']!s:>4} {r['setpoint_hz']:6.1f} "
              f"{r['setpoint_worst_1s_hz']:6.1f} {r['setpoint_wall_hz']:7.1f} "
              f"{lat['p50']!s:>6} {lat['p95']!s:>6} {lat['p99']!s:>6} {lat['max']!s:>6} "
              f"{sent:>8}")  # fmt: skip
    for r in rows:
        if "error" not in r:
            print(f"  {r['link']} {'load' if r['load'] else 'base'}: {_counters(r)}")
        if "flood" in r:
            f = r["flood"]
            print(f"  {r['link']} flood: {f['datagrams']} datagrams to ports {f['ports']} "
                  f"({f['per_port_hz']}/s a port), {f['send_errors']} send errors")  # fmt: skip
    for link, v in verdicts.items():
        bad = [k for k, ok in v.items() if not ok]
        print(f"{link}: {'PASS' if not bad else 'FAIL: ' + ', '.join(bad)}")


def main(argv: list[str] | None = None) -> int:
    """Entry point; 0 when every acceptance condition holds."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--link",
        choices=("mavlink", "crazyflie", "both"),
        default="both",
        help="links to fly the mission on (default: both)",
    )
    p.add_argument("--seed", type=int, default=1, help="world seed (default: 1)")
    p.add_argument("--profile", default="arena", help="mission profile (default: arena)")
    p.add_argument("--density", default="medium", help="pole density (default: medium)")
    p.add_argument(
        "--speedup",
        type=float,
        default=10.0,
        help="emulator speed-up, vehicle s per wall s (default: 10)",
    )
    p.add_argument(
        "--scale", type=float, default=10.0, help="telemetry rate multiplier (default: 10)"
    )
    p.add_argument(
        "--rate", type=float, default=1000.0, help="garbage datagrams/s a port (default: 1000)"
    )
    p.add_argument(
        "--timeout", type=float, default=300.0, help="wall limit of a run, s (default: 300)"
    )
    p.add_argument(
        "--out", type=Path, default=Path("runs") / f"load-{time.strftime('%Y%m%d-%H%M%S')}"
    )
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = p.parse_args(argv)
    links = ("mavlink", "crazyflie") if args.link == "both" else (args.link,)
    rows, verdicts = [], {}
    for link in links:
        base, load = fly(args, link, False), fly(args, link, True)
        rows += [base, load]
        verdicts[link] = verdict(base, load)
    ok = all(all(v.values()) for v in verdicts.values())
    if args.json:
        print(json.dumps({"rows": rows, "verdicts": verdicts, "pass": ok}, indent=2))
    else:
        print_table(rows, verdicts)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
