"""``warm_up`` compiles every numba signature a mission uses, so none loads in flight.

numba types a read-only and a writable array differently; a caller that passed the other
flag made ``_frontier_mask`` load a second cached signature mid-flight (tens of ms, the
largest of the decision-latency spikes). The check runs in a fresh interpreter: in this
process earlier tests have compiled signatures already and would hide a gap.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]

SCRIPT = textwrap.dedent(
    """
    import json, sys
    from numba.core.registry import CPUDispatcher

    from flightstack.core.clock import ManualClock
    from flightstack.mapping import MapperConfig
    from flightstack.mission import MissionConfig, MissionContext, MissionExecutive
    from flightstack.mission import RunLimits, run_mission
    from flightstack.mission.config import MapConfig, SelectionConfig
    from flightstack.mission.decision import warm_up
    from flightstack.transport.fake import FakeVehicle
    from flightstack.transport.fake_model import FakeConfig
    from flightstack.transport.fake_world import RoomWorld

    def signatures():
        found = {}
        for module in list(sys.modules.values()):
            if not getattr(module, "__name__", "").startswith("flightstack"):
                continue
            for value in vars(module).values():
                if isinstance(value, CPUDispatcher):
                    key = f"{value.py_func.__module__}.{value.py_func.__qualname__}"
                    found.setdefault(key, set()).update(str(s) for s in value.signatures)
        return found

    config = MissionConfig.for_profile(
        "default",
        map=MapConfig(side_m=4.0),
        mapper=MapperConfig(max_range_m=1.5),
        sensor_range_m=1.5,
        selection=SelectionConfig(selector="nearest", model_path=None),
        unknown_clearance_m=0.2,
        standoff_max_m=1.0,
    )
    clock = ManualClock()
    world = RoomWorld(-2.0, 2.0, -2.0, 2.0, poles=((0.6, 0.7, 0.12), (-0.7, -0.3, 0.12)))
    fake = FakeVehicle(clock, FakeConfig(start_x=-1.3, start_y=-1.3), world)
    fake.connect()
    ctx = MissionContext(config, fake)
    warm_up(config.frontier, config.planner)
    before = signatures()
    limits = RunLimits(period_s=0.05, wall_timeout_s=60)
    final = run_mission(MissionExecutive(ctx), fake.clock, limits)
    after = signatures()
    new = {k: sorted(v - before.get(k, set())) for k, v in after.items()}
    print(json.dumps({
        "final": final.value,
        "warm": sum(len(v) for v in before.values()),
        "new": {k: v for k, v in new.items() if v},
    }))
    """
)


def test_a_mission_after_warm_up_compiles_nothing_new() -> None:
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["final"] == "done"
    assert report["warm"] > 0
    assert report["new"] == {}, report["new"]
