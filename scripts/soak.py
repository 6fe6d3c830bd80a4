# ruff: noqa: T201 (a command-line script: it prints its figures)
"""Soak: N SITL missions back to back in ONE flight-stack process, checked for leaks.

    python scripts/soak.py [--missions 50] [--first-seed 0] [--link mavlink|crazyflie|alternate]
        [--profile arena] [--density low] [--selector policy|nearest] [--speedup 10]
        [--warmup 3] [--out DIR] [--json FILE]

Each mission is ``flightstack.app.sitl.run_sitl`` (the in-process entry point of
``flightstack sitl``: its own emulator child, bridge, recorder and mission log), seeds
``first_seed .. first_seed + N - 1``; ``alternate`` flies MAVLink on even missions and
Crazyflie on odd ones. After each mission (a ``gc.collect()`` and a short settle, so a thread
that is already on its way out is not counted) it records what the mission did (landed,
termination reason, coverage, collisions, or the exception) and what this process holds:
resident memory (``VmRSS``), live threads (by name), open file descriptors and how many of
them are sockets, live child processes (and zombies), and the handlers on every logger.

Verdict (exit 0 only when all hold):

* no failure: every mission landed with termination reason ``complete``, hit nothing and
  raised nothing;
* RSS growth under ``--max-growth`` (10 %), measured from the end of the warm-up (the first
  ``--warmup`` missions, 3 by default) to the end of the last mission. Not from the first
  mission: the first missions still grow the process by one-off amounts that are no leak:
  numba compiles (or loads from its cache) the mapping and planning kernels on first call,
  onnxruntime's arena grows to the model's working set, the second link's libraries (cflib,
  pymavlink dialects) are imported on their first mission, and CPython's allocator keeps
  its high-water pools. With ``alternate`` three missions cover both links at least once.
  The growth from the first mission is printed as well;
* threads, fds, sockets, children, zombies and logging handlers back to the baseline (after
  the warm-up, so that a library's one-off worker thread started on its first use is in the
  baseline) after every later mission: none above it, so none grows monotonically.

``--json FILE`` gets every per-mission row and the verdict.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from flightstack.app.sitl import SitlOptions, run_sitl

COUNTED = ("threads", "os_threads", "fds", "sockets", "children", "zombies", "log_handlers")
"""The resources that must come back to the baseline after every mission."""


@dataclass(frozen=True)
class Resources:
    """What this process holds at one moment.

    Attributes:
        rss_kib: Resident memory (``VmRSS``), KiB.
        threads: Live Python thread count (``threading.enumerate``).
        thread_names: Their names, sorted.
        os_threads: Threads of the process as the kernel counts them (``/proc/self/task``):
            with native ones (onnxruntime's and numba's pools, libusb) that Python does not see.
        fds: Open file descriptors.
        sockets: How many of those are sockets.
        children: Live (not zombie) child processes.
        zombies: Child processes that exited and were never waited for.
        child_cmds: ``PID: command line`` of each live child.
        log_handlers: Handlers on the root logger and every named logger.
        handler_names: ``logger: HandlerType`` of each of them.
    """

    rss_kib: int
    threads: int
    thread_names: list[str]
    os_threads: int
    fds: int
    sockets: int
    children: int
    zombies: int
    child_cmds: list[str]
    log_handlers: int
    handler_names: list[str]


def rss_kib() -> int:
    """This process's resident memory (``VmRSS`` in ``/proc/self/status``), KiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


def os_threads() -> int:
    """Threads of this process as the kernel counts them (``/proc/self/task``)."""
    return sum(1 for _ in Path("/proc/self/task").iterdir())


def open_fds() -> tuple[int, int]:
    """(open file descriptors, how many are sockets) of this process."""
    fds = sockets = 0
    for entry in Path("/proc/self/fd").iterdir():
        try:
            target = os.readlink(entry)
        except OSError:  # the fd of the directory listing itself, closed by now
            continue
        fds += 1
        sockets += target.startswith("socket:")
    return fds, sockets


def child_processes() -> tuple[list[str], int]:
    """(``PID: cmdline`` of each live child of this process, number of zombie children)."""
    me, live, zombies = os.getpid(), [], 0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            state, ppid = (entry / "stat").read_text().rsplit(") ", 1)[1].split()[:2]
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, IndexError, ValueError):
            continue  # gone while we looked
        if int(ppid) != me:
            continue
        if state == "Z":
            zombies += 1
        else:
            live.append(f"{entry.name}: {cmd.strip()[:120]}")
    return live, zombies


def log_handlers() -> list[str]:
    """``logger: HandlerType`` of each handler on the root logger and every named logger.

    Libraries add a ``NullHandler`` to their logger on import (cflib's ``usb``): a one-off.
    """
    loggers = [logging.getLogger()] + [
        lg for lg in logging.Logger.manager.loggerDict.values() if isinstance(lg, logging.Logger)
    ]
    return sorted(f"{lg.name}: {type(h).__name__}" for lg in loggers for h in lg.handlers)


def resources(settle_s: float = 0.5) -> Resources:
    """A snapshot of this process, after a collection and ``settle_s`` for exiting threads."""
    gc.collect()
    time.sleep(settle_s)
    threads = threading.enumerate()
    fds, sockets = open_fds()
    live, zombies = child_processes()
    handlers = log_handlers()
    return Resources(rss_kib(), len(threads), sorted(t.name for t in threads), os_threads(), fds,
                     sockets, len(live), zombies, live, len(handlers), handlers)  # fmt: skip


def link_of(mission: int, link: str) -> str:
    """The link mission ``mission`` (0-based) flies: ``alternate`` starts with MAVLink."""
    if link == "alternate":
        return ("mavlink", "crazyflie")[mission % 2]
    return link


def fly_one(mission: int, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """Fly one mission and return its row (the result, then the resources after it)."""
    link = link_of(mission, args.link)
    opts = SitlOptions(link=link, profile=args.profile, density=args.density, seed=seed,
                       selector=args.selector, speedup=args.speedup,
                       out=args.out / f"{mission:03d}-{link}-seed{seed}",
                       wall_timeout_s=args.timeout)  # fmt: skip
    row: dict[str, Any] = {"mission": mission, "seed": seed, "link": link}
    t0 = time.monotonic()
    try:
        s = run_sitl(opts).summary
        row.update(landed=bool(s.get("landed")), termination_reason=s.get("termination_reason"),
                   coverage=s.get("coverage"), collisions=s.get("collisions"),
                   error=None)  # fmt: skip
    except Exception as e:  # noqa: BLE001 (a soak records a failed mission and flies on)
        row.update(landed=False, termination_reason=None, coverage=None, collisions=None,
                   error=f"{type(e).__name__}: {e}")  # fmt: skip
    row["wall_s"] = round(time.monotonic() - t0, 2)
    row.update(asdict(resources()))
    row["failed"] = bool(failure(row))
    return row


def failure(row: dict[str, Any]) -> str:
    """Why a mission failed ('' if it did not): raised, not landed, not complete, a collision."""
    if row["error"]:
        return str(row["error"])
    if not row["landed"]:
        return "not landed"
    if row["termination_reason"] != "complete":
        return f"reason {row['termination_reason']!r}"
    if row["collisions"] != 0:
        return f"collisions {row['collisions']}"
    return ""


def verdict(rows: list[dict[str, Any]], warmup: int, max_growth: float) -> dict[str, Any]:
    """The soak's verdict over its rows (see the module docstring); ``ok`` says it passed."""
    base = rows[min(warmup, len(rows)) - 1]
    last, first = rows[-1], rows[0]
    growth = (last["rss_kib"] - base["rss_kib"]) / base["rss_kib"]
    later = rows[min(warmup, len(rows)) :]
    above = {k: [r["mission"] for r in later if r[k] > base[k]] for k in COUNTED}
    out = {
        "missions": len(rows),
        "failures": [{"mission": r["mission"], "why": failure(r)} for r in rows if r["failed"]],
        "warmup": warmup,
        "rss_first_kib": first["rss_kib"],
        "rss_base_kib": base["rss_kib"],
        "rss_last_kib": last["rss_kib"],
        "rss_max_kib": max(r["rss_kib"] for r in rows),
        "rss_growth": round(growth, 4),
        "rss_growth_from_first": round((last["rss_kib"] - first["rss_kib"]) / first["rss_kib"], 4),
        "rss_slope_kib_per_mission": rss_slope([r["rss_kib"] for r in rows[warmup - 1 :]]),
        "baseline": {k: base[k] for k in COUNTED},
        "after_first": {k: first[k] for k in COUNTED},
        "max": {k: max(r[k] for r in rows) for k in COUNTED},
        "above_baseline": {k: v for k, v in above.items() if v},
    }
    out["ok"] = not out["failures"] and growth < max_growth and not out["above_baseline"]
    return out


def rss_slope(values: list[int]) -> float | None:
    """Least-squares slope of RSS over consecutive missions, KiB a mission (None: under 2).

    Two single readings are noisy (the allocator hands freed pages back or keeps them): a
    leak shows as a slope that stays positive over many missions.
    """
    n = len(values)
    if n < 2:
        return None
    mean_x, mean_y = (n - 1) / 2, sum(values) / n
    cov = sum((i - mean_x) * (v - mean_y) for i, v in enumerate(values))
    var = sum((i - mean_x) ** 2 for i in range(n))
    return round(cov / var, 1)


def _line(r: dict[str, Any]) -> str:
    what = "ok" if not r["failed"] else f"FAIL {failure(r)}"
    cov = "-" if r["coverage"] is None else f"{r['coverage']:.1%}"
    return (f"{r['mission']:3d} {r['link']:9s} seed {r['seed']:3d} {what[:40]:40s} cov {cov:>6s} "
            f"wall {r['wall_s']:6.1f} s  rss {r['rss_kib'] / 1024:7.1f} MiB  thr {r['threads']:2d}"
            f"/{r['os_threads']:2d}  "
            f"fd {r['fds']:3d}  sock {r['sockets']:2d}  child {r['children']}  "
            f"zomb {r['zombies']}  logh {r['log_handlers']}")  # fmt: skip


def _summary(v: dict[str, Any]) -> list[str]:
    lines = [
        f"missions {v['missions']}, failures {len(v['failures'])}"
        + "".join(f"; #{f['mission']}: {f['why']}" for f in v["failures"]),
        f"RSS after mission 1 {v['rss_first_kib'] / 1024:.1f} MiB, after the warm-up "
        f"({v['warmup']}) {v['rss_base_kib'] / 1024:.1f} MiB, last {v['rss_last_kib'] / 1024:.1f}"
        f" MiB, max {v['rss_max_kib'] / 1024:.1f} MiB: growth {v['rss_growth']:+.1%} from the "
        f"warm-up ({v['rss_growth_from_first']:+.1%} from mission 1); trend from the warm-up "
        f"{v['rss_slope_kib_per_mission']} KiB a mission",
        "after mission 1 " + ", ".join(f"{k} {n}" for k, n in v["after_first"].items()),
        "baseline        " + ", ".join(f"{k} {n}" for k, n in v["baseline"].items()),
        "max             " + ", ".join(f"{k} {n}" for k, n in v["max"].items()),
        f"above the baseline: {v['above_baseline'] or 'none'}",
        f"SOAK {'PASS' if v['ok'] else 'FAIL'}",
    ]
    return lines


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--missions", type=int, default=50, help="missions to fly (default: 50)")
    p.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="seed of the first mission; each next one +1 (default: 0)",
    )
    p.add_argument(
        "--link",
        choices=("mavlink", "crazyflie", "alternate"),
        default="alternate",
        help="link of the missions; alternate: MAVLink, CRTP, ... (default)",
    )
    p.add_argument("--profile", default="arena", help="mission profile (default: arena)")
    p.add_argument("--density", default="low", help="pole density (default: low)")
    p.add_argument(
        "--selector",
        choices=("policy", "nearest"),
        default="policy",
        help="frontier selector (default: policy)",
    )
    p.add_argument(
        "--speedup",
        type=float,
        default=10.0,
        help="emulator speed-up, vehicle s per wall s (default: 10)",
    )
    p.add_argument(
        "--timeout", type=float, default=120.0, help="wall limit a mission, s (default: 120)"
    )
    p.add_argument(
        "--warmup", type=int, default=3, help="missions before the RSS baseline (default: 3)"
    )
    p.add_argument(
        "--max-growth",
        type=float,
        default=0.10,
        help="allowed RSS growth, a fraction (default: 0.10)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("runs/soak"), help="runs folder (default: runs/soak)"
    )
    p.add_argument("--json", type=Path, default=None, help="also write the report here")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the soak; exit status 0 when it passed, 1 when not, 2 on bad arguments."""
    args = _parser().parse_args(argv)
    if args.missions < 1 or not 1 <= args.warmup <= args.missions:
        print("error: --missions must be >= 1 and --warmup in 1..missions", file=sys.stderr)
        return 2
    root = logging.getLogger()
    root.setLevel(logging.INFO)  # as `flightstack sitl`: each run's mission.log keeps INFO
    start = resources(0.0)
    print(f"before: rss {start.rss_kib / 1024:.1f} MiB, threads {start.threads}/"
          f"{start.os_threads}, fds {start.fds}, sockets {start.sockets}, "
          f"children {start.children}")  # fmt: skip
    rows = []
    for i in range(args.missions):
        rows.append(fly_one(i, args.first_seed + i, args))
        print(_line(rows[-1]), flush=True)
    v = verdict(rows, args.warmup, args.max_growth)
    for line in _summary(v):
        print(line)
    if v["above_baseline"]:
        base = rows[args.warmup - 1]
        worst = max(rows, key=lambda r: r["threads"])
        print(f"threads at the baseline: {base['thread_names']}; at most: {worst['thread_names']}")
        print(f"log handlers at the baseline: {base['handler_names']}; "
              f"last: {rows[-1]['handler_names']}")  # fmt: skip
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"verdict": v, "rows": rows}, indent=1) + "\n")
    return 0 if v["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
