# ruff: noqa: T201 (a command-line script: it prints its table)
"""Fuzz every decoder of both sides in-process with hypothesis; report crashes and hangs.

Usage::

    python scripts/fuzz.py --decoder all --inputs 100000 [--seed 0] [--json fuzz.json]
    python scripts/fuzz.py --decoder mavlink-emulator --inputs 2000
    python scripts/fuzz.py --list

Each decoder (``scripts/fuzz_targets.py`` lists them) gets ``--inputs`` generated inputs, fed
straight to its decode function (no sockets). A crash is any exception other than the
decoder's documented error types (``FlightstackError`` and its subclasses), or one that the
decoder's own per-message boundary had to catch; a hang is an input that uses more than the
decoder's per-input limit of CPU time (``SIGPROF`` interrupts it: CPU time, so that a loaded
host that deschedules the fuzzer is not taken for a hang), or that blocks for 10x the limit
plus 5 s of wall time (faulthandler then ends the worker, which counts as a hang).
``--max-wall-s`` stops a decoder's run early, reporting the inputs it reached.
With several decoders each runs in its own worker process under an address-space limit
(``--memory-gib``), so a decoder that segfaults or allocates without bound is reported, not
fatal to the run.

Prints one line per decoder (inputs, crashes, hangs, wall seconds) and the first input of
each distinct crash; exits 1 when any decoder crashed or hung.
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import math
import resource
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fuzz_targets import TARGETS, Target
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import seed as hypothesis_seed


class Hang(BaseException):
    """Raised by SIGPROF inside a decoder that overran its per-input CPU-time limit."""


class OutOfTime(BaseException):
    """Ends a run at ``--max-wall-s``."""


@dataclass
class Report:
    """What one decoder did under fuzz."""

    decoder: str
    inputs: int = 0
    crashes: int = 0
    hangs: int = 0
    wall_s: float = 0.0
    rejected: int = 0
    slowest_s: float = 0.0
    stopped_early: bool = False
    samples: list[dict[str, str]] = field(default_factory=list)
    error: str = ""


def _signature(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if "/site-packages/" not in f.filename] or frames
    where = f"{Path(ours[-1].filename).name}:{ours[-1].lineno}" if ours else "?"
    cause = exc.__cause__
    inner = f" <- {type(cause).__name__}" if cause is not None else ""
    return f"{type(exc).__name__}{inner} at {where}"


def _on_alarm(_sig: int, _frame: Any) -> None:
    raise Hang


def fuzz(
    target: Target,
    inputs: int,
    seed: int,
    workdir: Path,
    progress_every: int = 0,
    max_wall_s: float = math.inf,
) -> Report:
    """Run ``inputs`` generated inputs through ``target`` in this process.

    With ``progress_every``, a ``progress ...`` line goes to stderr every that many inputs.
    """
    report = Report(target.name)
    state = target.setup(workdir)
    seen: dict[str, int] = {}
    signal.signal(signal.SIGPROF, _on_alarm)

    def record(kind: str, sig: str, value: Any, detail: str) -> None:
        seen[sig] = seen.get(sig, 0) + 1
        if seen[sig] == 1 and len(report.samples) < 10:
            sample = {"kind": kind, "signature": sig, "input": repr(value)[:400], "detail": detail}
            report.samples.append(sample)
            print(f"found {target.name} {json.dumps(sample)}", file=sys.stderr, flush=True)

    @hypothesis_seed(seed)
    @settings(
        max_examples=inputs,
        database=None,
        deadline=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(target.strategy)
    def one(value: Any) -> None:
        if time.perf_counter() - t0 > max_wall_s:
            raise OutOfTime
        report.inputs += 1
        if progress_every and report.inputs % progress_every == 0:
            wall = time.perf_counter() - t0
            line = (f"progress {target.name} inputs {report.inputs} crashes {report.crashes} "
                    f"hangs {report.hangs} wall {wall:.0f} s")  # fmt: skip
            print(line, file=sys.stderr, flush=True)
        faulthandler.dump_traceback_later(target.time_limit_s * 10 + 5, exit=True)
        signal.setitimer(signal.ITIMER_PROF, target.time_limit_s)
        start = time.perf_counter()
        try:
            target.run(state, value)
        except Hang:
            report.hangs += 1
            record("hang", f"hang > {target.time_limit_s} s", value, "")
        except target.allowed:
            report.rejected += 1
        except Exception as e:  # noqa: BLE001 - any other exception is the finding
            report.crashes += 1
            record("crash", _signature(e), value, f"{type(e).__name__}: {e}"[:300])
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0.0)
            faulthandler.cancel_dump_traceback_later()
            report.slowest_s = max(report.slowest_s, time.perf_counter() - start)

    t0 = time.perf_counter()
    try:
        one()
    except OutOfTime:
        report.stopped_early = True
    finally:
        report.wall_s = round(time.perf_counter() - t0, 2)
        report.slowest_s = round(report.slowest_s, 4)
        target.teardown(state)
    return report


def _limit_memory(gib: float) -> None:
    limit = int(gib * (1 << 30))
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def _worker(name: str, args: argparse.Namespace) -> Report:
    """Fuzz one decoder in a child process; a dead child is reported, not fatal."""
    cmd = [
        sys.executable,
        __file__,
        "--decoder",
        name,
        "--inputs",
        str(args.inputs),
        "--seed",
        str(args.seed),
        "--memory-gib",
        str(args.memory_gib),
        "--in-process",
        "--json",
        "-",
    ]
    start = time.perf_counter()
    cmd += ["--progress-every", str(args.progress_every), "--max-wall-s", str(args.max_wall_s)]
    # stderr passes through (progress lines, tracebacks); stdout carries the JSON report.
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=False)
    if proc.returncode in (0, 1) and proc.stdout.strip():
        data = json.loads(proc.stdout.strip().splitlines()[-1])[0]
        return Report(**data)
    wall = round(time.perf_counter() - start, 2)
    hung = proc.returncode == 1 and not proc.stdout.strip()  # faulthandler's exit: stuck
    tail = [f"see the worker's stderr above (exit {proc.returncode})"]
    return Report(
        name, crashes=0 if hung else 1, hangs=1 if hung else 0, wall_s=wall,
        error=f"worker ended with {proc.returncode}: {' | '.join(tail)}",
    )  # fmt: skip


def format_table(reports: list[Report]) -> str:
    """The per-decoder table."""
    lines = [
        f"{'decoder':18} {'inputs':>8} {'crashes':>8} {'hangs':>6} {'wall s':>8} {'slowest s':>10}"
    ]
    for r in reports:
        lines.append(
            f"{r.decoder:18} {r.inputs:8d} {r.crashes:8d} {r.hangs:6d} {r.wall_s:8.1f} "
            f"{r.slowest_s:10.4f}"
        )
        for s in r.samples:
            lines.append(
                f"    {s['kind']}: {s['signature']}: {s['detail']}\n      input {s['input']}"
            )
        if r.error:
            lines.append(f"    {r.error}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point; see the module docstring."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--decoder", action="append", help="a decoder name or 'all' (repeatable)")
    p.add_argument("--inputs", type=int, default=100_000, help="inputs per decoder")
    p.add_argument("--seed", type=int, default=0, help="hypothesis seed")
    p.add_argument("--json", help="write the reports as JSON to this file ('-': stdout)")
    p.add_argument("--memory-gib", type=float, default=4.0, help="address-space limit per worker")
    p.add_argument("--in-process", action="store_true", help="no worker processes")
    p.add_argument("--list", action="store_true", help="list the decoders and exit")
    p.add_argument("--progress-every", type=int, default=0, help="progress line every N inputs")
    p.add_argument("--max-wall-s", type=float, default=math.inf, help="stop a decoder after this")
    args = p.parse_args(argv)
    if args.list:
        for t in TARGETS.values():
            print(f"{t.name:18} {t.what}")
        return 0
    names = args.decoder or ["all"]
    if "all" in names:
        names = list(TARGETS)
    unknown = [n for n in names if n not in TARGETS]
    if unknown:
        p.error(f"unknown decoder(s) {unknown}; --list shows them")
    reports = []
    for name in names:
        if args.in_process:
            _limit_memory(args.memory_gib)
            with tempfile.TemporaryDirectory(prefix="fuzz-") as tmp:
                target = TARGETS[name]
                reports.append(
                    fuzz(
                        target,
                        args.inputs,
                        args.seed,
                        Path(tmp),
                        args.progress_every,
                        args.max_wall_s,
                    )
                )
        else:
            reports.append(_worker(name, args))
        if args.json != "-":
            print(format_table(reports[-1:]), flush=True)
    if args.json == "-":
        print(json.dumps([asdict(r) for r in reports]))
    else:
        if len(reports) > 1:
            print("\n" + format_table(reports))
        if args.json:
            Path(args.json).write_text(json.dumps([asdict(r) for r in reports], indent=1))
    return 1 if any(r.crashes or r.hangs for r in reports) else 0


if __name__ == "__main__":
    sys.exit(main())
