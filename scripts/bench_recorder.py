"""Flight recorder cost and log size: one deterministic mission, two source trees, one ratio.

    python scripts/bench_recorder.py --base /path/to/old/tree [--repeats 3]

Flies the same in-process mission (``FakeVehicle`` in a 6 m room with four poles, the
``nearest`` selector, a manual clock: the same seed gives the same flight, tick for tick)
once per tree and repeat (after one warm-up flight), each in its own interpreter with that
tree first on ``sys.path``, and prints per tree: ticks, log size, the recorder's time per tick
(every observer call plus ``close()``, with the recorder in the foreground so encoding,
compression and I/O all count) and the ratio new/old. ``--tree PATH`` runs one side and prints
its JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def _one(out: Path) -> dict[str, Any]:
    """Fly the mission with the importable tree's recorder; measured figures."""
    from flightstack.app.recorder import FlightRecorder
    from flightstack.core.clock import ManualClock
    from flightstack.mapping import MapperConfig
    from flightstack.mission import (
        MissionConfig,
        MissionContext,
        MissionExecutive,
        RunLimits,
        run_mission,
    )
    from flightstack.mission.config import MapConfig, SelectionConfig
    from flightstack.transport.fake import FakeVehicle
    from flightstack.transport.fake_model import FakeConfig
    from flightstack.transport.fake_world import RoomWorld

    poles = ((0.6, 0.7, 0.12), (-0.7, -0.3, 0.12), (1.5, -1.2, 0.15), (-1.6, 1.4, 0.15))
    world = RoomWorld(-3.0, 3.0, -3.0, 3.0, poles=poles)
    cfg = MissionConfig.for_profile(
        "default", map=MapConfig(side_m=6.0), mapper=MapperConfig(max_range_m=1.5),
        sensor_range_m=1.5, selection=SelectionConfig(selector="nearest", model_path=None),
    )  # fmt: skip
    clock = ManualClock()
    fake = FakeVehicle(clock, FakeConfig(start_x=-2.3, start_y=-2.3), world)
    fake.connect()
    recorder = FlightRecorder(out, cfg.map_snapshot_period_s)
    spent = [0.0]

    class Timed:
        """Forwards every observer call to the recorder and times it (wall, s)."""

        def __getattr__(self, name: str) -> Any:
            method = getattr(recorder, name)

            def call(*a: Any, **k: Any) -> Any:
                t0 = time.perf_counter()
                try:
                    return method(*a, **k)
                finally:
                    spent[0] += time.perf_counter() - t0

            return call

    timed = Timed()
    timed.write_config(cfg)
    executive = MissionExecutive(MissionContext(cfg, fake, observer=timed))  # type: ignore[arg-type]
    on_tick = timed.on_tick if hasattr(recorder, "on_tick") else None
    run_mission(executive, fake.clock, RunLimits(wall_timeout_s=600), on_tick, stats=recorder.ticks)
    timed.write_summary(executive.ctx.now_s, {"done": True})
    timed.close()
    ticks = recorder.ticks.ticks
    return {"ticks": ticks, "decisions": executive.ctx.decisions, "log_bytes": out.stat().st_size,
            "recorder_s": spent[0], "us_per_tick": spent[0] / max(1, ticks) * 1e6,
            "flight_s": executive.ctx.now_s}  # fmt: skip


def _run_tree(tree: Path) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, __file__, "--tree", str(tree)], env=env, cwd=tree,
                         capture_output=True, text=True, timeout=900, check=True)  # fmt: skip
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> int:
    """Entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, help="the old source tree (a git archive of main)")
    ap.add_argument("--new", type=Path, default=Path(__file__).resolve().parents[1])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tree", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.tree is not None:
        with tempfile.TemporaryDirectory() as d:
            _one(Path(d) / "warm.mcap")  # JIT compilation and first-call costs stay out
            print(json.dumps(_one(Path(d) / "flight.mcap")))
        return 0
    if args.base is None:
        ap.error("--base TREE is needed")
    rows: dict[str, list[dict[str, Any]]] = {"old": [], "new": []}
    for _ in range(args.repeats):  # interleaved: a load spike hits both sides alike
        rows["old"].append(_run_tree(args.base))
        rows["new"].append(_run_tree(args.new))
    best = {k: min(v, key=lambda r: r["us_per_tick"]) for k, v in rows.items()}
    for k, r in best.items():
        print(f"{k}: {r['ticks']} ticks, {r['decisions']} decisions, flight {r['flight_s']:.1f} s, "
              f"log {r['log_bytes'] / 1e6:.3f} MB, recorder {r['us_per_tick']:.1f} us/tick "
              f"(each run: {[round(x['us_per_tick'], 1) for x in rows[k]]})")  # fmt: skip
    o, n = best["old"], best["new"]
    print(
        f"ratio new/old: log size {n['log_bytes'] / o['log_bytes']:.2f}, "
        f"recorder cost per tick {n['us_per_tick'] / o['us_per_tick']:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
