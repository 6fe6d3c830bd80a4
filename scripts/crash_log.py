# ruff: noqa: T201 (a command-line script: it prints its table)
"""Crash-safe flight log: ``kill -9`` of real SITL missions at five moments, then read back.

    python scripts/crash_log.py [--out runs/crash] [--seed 7] [--json]

For each moment (seen in the log as it is written: the log file appears, take-off, the first
decision, the eighth decision, the return home) one ``flightstack sitl`` mission is started,
killed with SIGKILL at that moment, its emulator (left orphaned by the kill) stopped, and the
log read back with every command that reads logs (``flightstack plot``, ``replay``,
``recover``) and with the ``mcap`` package's own reader on the recovered file. Printed per
moment: the log's size, what it read back (messages, last log time), how much was lost (wall
time from the newest message on disk to the kill, and that in vehicle time at the mission's
measured speed-up), each command's exit status and first line, and whether any printed a
traceback. Exit status 0 when every log read back to within 1 s (wall) of the kill, with no
traceback (see ``ok``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from flightstack.app.flightlog import LogContents, read_log

Moment = tuple[str, Callable[[LogContents], bool]]


def _states(c: LogContents) -> list[str]:
    return [str(m.get("to")) for m in c.topic("/state")]


MOMENTS: list[Moment] = [
    ("log opened", lambda c: True),
    ("take-off", lambda c: "takeoff" in _states(c)),
    ("first decision", lambda c: len(c.topic("/decision")) >= 1),
    ("8th decision", lambda c: len(c.topic("/decision")) >= 8),
    ("return home", lambda c: "return_home" in _states(c)),
]


def launch(out: Path, sitl_args: list[str]) -> subprocess.Popen[str]:
    """``flightstack sitl`` as a child (its output in ``out``)."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "flightstack", "sitl", "--out", str(out), *sitl_args]
    log = (out / "stdout.txt").open("w")
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True)


def children(pid: int) -> list[int]:
    """Direct children of a process (Linux ``/proc``)."""
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError, ValueError):
            kids += [int(x) for x in (task / "children").read_text().split()]
    return kids


def wait_for(
    proc: subprocess.Popen[str], log: Path, ready: Callable[[LogContents], bool], timeout_s: float
) -> bool:
    """Poll the log being written until ``ready`` holds (False: the run ended or timed out)."""
    quiet = logging.getLogger("flightstack.app.flightlog")
    quiet.setLevel(logging.ERROR)  # polls read a log still being written: no warnings
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if log.exists():
            with contextlib.suppress(Exception):  # a poll may race the writer; try again
                if ready(read_log(log, topics=["/state", "/decision"])):
                    return True
        time.sleep(0.2)
    return False


def kill_9(proc: subprocess.Popen[str]) -> tuple[int, list[int]]:
    """SIGKILL the flight stack; the wall time of the kill (ns) and its emulator's pid(s)."""
    kids = children(proc.pid)
    t_ns = time.time_ns()
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    return t_ns, kids


def stop_orphans(pids: list[int]) -> None:
    """Stop what the killed flight stack left running (its emulator)."""
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def _cli(args: list[str]) -> dict[str, Any]:
    done = subprocess.run([sys.executable, "-m", "flightstack", *args], capture_output=True,
                          text=True, timeout=300, check=False)  # fmt: skip
    text = (done.stdout + done.stderr).strip()
    return {"rc": done.returncode, "line": text.splitlines()[0] if text else "",
            "traceback": "Traceback" in text}  # fmt: skip


def _speedup(c: LogContents) -> float:
    poses = [m for m in c.messages if m.topic == "/pose"]
    if len(poses) < 2:
        return 1.0
    dv = poses[-1].log_time_ns - poses[0].log_time_ns
    dw = poses[-1].publish_time_ns - poses[0].publish_time_ns
    return dv / dw if dw > 0 else 1.0


def read_back(log: Path, kill_ns: int) -> dict[str, Any]:
    """Everything the crash test reports about one killed log."""
    row: dict[str, Any] = {"log_bytes": log.stat().st_size if log.exists() else None}
    if not log.exists():
        return row
    c = read_log(log)
    row.update(complete=c.complete, problem=c.problem, poses=len(c.topic("/pose")),
               end_t_s=None if c.end_time_ns is None else c.end_time_ns / 1e9)  # fmt: skip
    if c.end_publish_ns is not None:
        lost_s = (kill_ns - c.end_publish_ns) / 1e9
        row.update(lost_wall_s=lost_s, lost_vehicle_s=lost_s * _speedup(c))
        times = sorted(m.publish_time_ns for m in c.messages)
        if len(times) > 1:  # the stack's own last pause: a stalled tick loop logs nothing
            row["last_gap_wall_s"] = (times[-1] - times[-2]) / 1e9
    row["plot"] = _cli(["plot", str(log), "--out", str(log.with_suffix(".png"))])
    row["replay"] = _cli(["replay", str(log), "--selector", "nearest"])
    row["recover"] = _cli(["recover", str(log)])
    fixed = log.with_name(log.stem + ".recovered.mcap")
    if fixed.exists():
        with fixed.open("rb") as f:
            msgs = [m.log_time for _s, _c, m in make_reader(f).iter_messages()]
        row["mcap_reader"] = {"messages": len(msgs), "end_t_s": max(msgs) / 1e9 if msgs else None}
    return row


def run_moment(name: str, ready: Callable[[LogContents], bool], out: Path,
               sitl_args: list[str]) -> dict[str, Any]:  # fmt: skip
    """One mission killed at one moment."""
    proc = launch(out, sitl_args)
    log = out / "flight.mcap"
    orphans: list[int] = []
    try:
        reached = wait_for(proc, log, ready, 400.0)
        kill_ns, orphans = kill_9(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        stop_orphans(orphans)
    row = {"moment": name, "reached": reached, **read_back(log, kill_ns)}
    return row


def ok(row: dict[str, Any]) -> bool:
    """Read back to within 1 s of the kill, every command answered without a traceback.

    The second is wall time: the newest message on disk is at most 1 s older than the kill.
    In vehicle time that gap also holds any stall of the host (at 10x real time a 0.1 s stall
    is 1 s), so it is printed, not judged; the recorder's own vehicle-time bound is the unit
    test that kills a process writing at a known rate.
    """
    cmds = [row.get(k, {}) for k in ("plot", "replay", "recover")]
    if any(c.get("traceback") for c in cmds):
        return False
    return bool(row.get("lost_wall_s", 0.0) <= 1.0)


def _t(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _line(r: dict[str, Any]) -> str:
    def cmd(k: str) -> str:
        c = r.get(k) or {}
        return f"{k} rc={c.get('rc')}"

    mr = r.get("mcap_reader") or {}
    lost = (f"lost {r['lost_wall_s']:.2f} s wall = {r['lost_vehicle_s']:.2f} s vehicle "
            f"(the stack's last pause {r.get('last_gap_wall_s', 0.0):.2f} s)"
            if "lost_wall_s" in r else "nothing to lose")  # fmt: skip
    return (f"{r['moment']:<15} log {r.get('log_bytes')} B, {r.get('poses')} poses to "
            f"t={_t(r.get('end_t_s'))} s; {lost}; {cmd('plot')}, {cmd('replay')}, "
            f"{cmd('recover')}; mcap reader {mr.get('messages')} messages to "
            f"t={_t(mr.get('end_t_s'))} s; {'OK' if ok(r) else 'FAIL'}")  # fmt: skip


def main() -> int:
    """Entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/crash"))
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--link", default="mavlink")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    sitl_args = ["--link", args.link, "--profile", "default", "--density", "medium",
                 "--seed", str(args.seed)]  # fmt: skip
    rows = []
    for i, (name, ready) in enumerate(MOMENTS):
        rows.append(run_moment(name, ready, args.out / f"{i}-{name.replace(' ', '-')}", sitl_args))
        print(json.dumps(rows[-1]) if args.json else _line(rows[-1]), flush=True)
    return 0 if all(ok(r) for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
