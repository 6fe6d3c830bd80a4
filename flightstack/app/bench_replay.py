"""Decision latency from a flight log's decisions, replayed on one core with nothing else running.

``flightstack bench-mission`` times the decisions as they happen in SITL: there the mission
thread shares its core with the link's and the recorder's threads (busier at a 10x speed-up
than on a real vehicle), and on a shared VM the host adds its own stalls. This module answers
the other question, what the decision itself costs: it rebuilds every logged decision's map,
pose and configuration and runs the same steps the mission runs (survey: flight masks,
frontiers, reachability; selection with the flight's selector; plan: stand-off, A*, shortcut)
``repeats`` times each, timing wall and thread CPU time.

The per-decision blacklist and the oscillation guard's history are not replayed (empty
blacklist, no guard): they are bookkeeping next to the three steps.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightstack.app.config import mission_from_table
from flightstack.app.replay import logged_grid, read_log
from flightstack.core.errors import InvalidInput, NoPathFound
from flightstack.core.types import Pose
from flightstack.mapping import OccupancyGrid
from flightstack.mission.blacklist import FrontierBlacklist
from flightstack.mission.config import MissionConfig
from flightstack.mission.context import geofence_for, mission_survey
from flightstack.mission.decision import plan_path, warm_up
from flightstack.mission.selection import GoalSelector, run_selector

STAGES = ("frontiers_ms", "select_ms", "plan_ms", "total_ms", "cpu_ms")


@dataclass(frozen=True)
class ReplayTiming:
    """One replayed decision, ms (``cpu_ms``: the thread's CPU time over ``total_ms``)."""

    frontiers_ms: float
    select_ms: float
    plan_ms: float
    total_ms: float
    cpu_ms: float


def _one(
    grid: OccupancyGrid, pose: Pose, t_s: float, mission: MissionConfig, chooser: GoalSelector
) -> ReplayTiming | None:
    blacklist = FrontierBlacklist(
        mission.selection.blacklist_radius_m,
        mission.selection.blacklist_retry_s,
        mission.selection.blacklist_max_attempts,
    )
    fence = geofence_for(mission, grid.spec)[1]
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    s = mission_survey(mission, grid, pose, blacklist, t_s, fence)
    if not s.frontiers:
        return None
    t1 = time.perf_counter()
    index, _scores, _note = run_selector(
        chooser.primary, chooser.context(s), chooser.flight_distance(s)
    )
    t2 = time.perf_counter()
    with contextlib.suppress(NoPathFound):  # a failed plan costs its search all the same
        plan_path(s, s.frontiers[index].goal_xy, mission.planner, mission.standoff_max_m)
    t3 = time.perf_counter()
    return ReplayTiming(s.frontiers_ms, (t2 - t1) * 1e3, (t3 - t2) * 1e3, (t3 - wall0) * 1e3,
                        (time.thread_time() - cpu0) * 1e3)  # fmt: skip


def replay_latency(log: Path, repeats: int = 5, model: Path | None = None) -> list[ReplayTiming]:
    """Every decision of ``log`` replayed ``repeats`` times (module docstring).

    Args:
        log: A flight log (``flight.mcap``) with ``/config`` and ``/decision`` channels.
        repeats: Runs of each decision.
        model: The policy model; the logged configuration's when None.

    Returns:
        One timing per run (decisions without a candidate left out).

    Raises:
        InvalidInput: No decision in the log, or ``repeats`` < 1.
        ConfigError: Unreadable log or configuration.
    """
    if repeats < 1:
        raise InvalidInput(f"repeats must be >= 1, got {repeats}")
    config, decisions = read_log(log)
    if not decisions:
        raise InvalidInput(f"{log} holds no decision to replay")
    mission = mission_from_table(config)
    if model is not None:
        mission = _with_model(mission, model)
    rng = np.random.default_rng(mission.selection.seed)
    chooser = GoalSelector(mission.selection, mission.observation, mission.planner,
                           mission.sensor_range_m, rng,
                           standoff_max_m=mission.standoff_max_m)  # fmt: skip
    warm_up(mission.frontier, mission.planner)
    grid, pose = logged_grid(decisions[0], mission)
    _one(grid, pose, float(decisions[0]["t"]), mission, chooser)  # untimed: first-call costs
    out: list[ReplayTiming] = []
    for d in decisions:
        grid, pose = logged_grid(d, mission)
        for _ in range(repeats):
            timing = _one(grid, pose, float(d["t"]), mission, chooser)
            if timing is not None:
                out.append(timing)
    return out


def _with_model(mission: MissionConfig, model: Path) -> MissionConfig:
    selection = dataclasses.replace(mission.selection, selector="policy", model_path=model)
    return dataclasses.replace(mission, selection=selection)


def percentiles(timings: list[ReplayTiming]) -> dict[str, dict[str, float]]:
    """p50 / p99 / max of each stage, ms."""
    out: dict[str, dict[str, float]] = {}
    for stage in STAGES:
        values = np.array([getattr(t, stage) for t in timings], dtype=np.float64)
        if values.size:
            out[stage] = {
                "p50": round(float(np.percentile(values, 50)), 3),
                "p99": round(float(np.percentile(values, 99)), 3),
                "max": round(float(values.max()), 3),
            }
    return out


def host_jitter_ms(iterations: int = 400) -> dict[str, float]:
    """The same fixed NumPy work (about 4 ms) ``iterations`` times: what the host adds.

    Returns:
        p50, p99 and max wall time of one iteration, ms, and their ratio p99 / p50.
    """
    rng = np.random.default_rng(0)
    a, b = rng.random((200, 200)), rng.random((200, 200))

    def work() -> None:
        x = a
        for _ in range(12):
            x = np.tanh(x @ b * 0.01)

    for _ in range(10):
        work()
    walls = []
    for _ in range(iterations):
        t0 = time.perf_counter()
        work()
        walls.append((time.perf_counter() - t0) * 1e3)
    v = np.array(walls)
    p50, p99 = float(np.percentile(v, 50)), float(np.percentile(v, 99))
    return {"p50": round(p50, 3), "p99": round(p99, 3), "max": round(float(v.max()), 3),
            "p99_over_p50": round(p99 / p50, 2) if p50 > 0 else math.nan}  # fmt: skip
