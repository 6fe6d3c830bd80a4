"""The run summary (``summary.json``): what a mission achieved and how fast it decided."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flightstack.app.coverage import TrueWorld
from flightstack.app.recorder import FlightRecorder
from flightstack.mission import MissionExecutive, MissionState
from flightstack.transport.vehicle import FlightPhase


def latency_table(recorder: FlightRecorder) -> dict[str, dict[str, float]]:
    """p50 / p99 / max of each decision stage, ms (``cpu_ms``: see ``DecisionRecord``)."""
    timings = recorder.memory.timings
    out: dict[str, dict[str, float]] = {}
    for stage in ("map_ms", "frontiers_ms", "select_ms", "plan_ms", "total_ms", "cpu_ms"):
        values = np.array([getattr(t, stage) for t in timings], dtype=np.float64)
        if values.size == 0:
            continue
        out[stage] = {
            "p50": round(float(np.percentile(values, 50)), 3),
            "p99": round(float(np.percentile(values, 99)), 3),
            "max": round(float(values.max()), 3),
        }
    return out


def landed(executive: MissionExecutive) -> bool:
    """True when the mission is over and the vehicle last reported being on the ground."""
    if executive.state is not MissionState.DONE:
        return False
    state = executive.ctx.tel.state
    if state is not None:
        return state.phase is FlightPhase.ON_GROUND or not state.armed
    pose = executive.ctx.tel.vehicle_pose
    return pose is not None and pose.z < 0.1


def collisions(ground_truth: dict[str, Any] | None) -> int | None:
    """Number of collisions the emulator recorded (None without a ground truth)."""
    if ground_truth is None:
        return None
    hits = ground_truth.get("collisions", [])
    return len(hits) if isinstance(hits, list) else None


def _clean(value: float) -> float | None:
    return round(value, 4) if math.isfinite(value) else None


def build_summary(
    options: dict[str, Any],
    executive: MissionExecutive,
    recorder: FlightRecorder,
    world: TrueWorld | None,
    ground_truth: dict[str, Any] | None,
    wall_s: float,
) -> dict[str, Any]:
    """The summary of one run (coverage is filled in by the caller that knows the world)."""
    ctx = executive.ctx
    gt_summary = (ground_truth or {}).get("summary", {})
    return {
        **options,
        "coverage": None,
        "known_fraction": _clean(ctx.grid.known_fraction()),
        "path_length_m": _clean(ctx.distance_m),
        "path_length_raw_m": _clean(ctx.distance_raw_m),
        "exploration_path_m": (
            None if ctx.exploration_distance_m is None else _clean(ctx.exploration_distance_m)
        ),
        "flight_time_s": _clean(ctx.flight_time_s),
        "wall_time_s": _clean(wall_s),
        "termination_reason": ctx.termination_reason or ctx.failure or executive.state.value,
        "collisions": collisions(ground_truth),
        "crashed": (ground_truth or {}).get("crashed"),
        "landed": landed(executive),
        "final_state": executive.state.value,
        "failure": ctx.failure,
        "decisions": ctx.decisions,
        "scans_fused": ctx.scans_fused,
        "fill_rays_fused": ctx.fill_rays_fused,
        "settle_s": _clean(ctx.settle_s_total),
        "settle_timeouts": ctx.settle_timeouts,
        "selector_used": ctx.selector.name,
        "selector_note": ctx.selector.load_note or ctx.selector.policy_failure,
        "selectors": dict(recorder.memory.selectors),
        "latency_ms": latency_table(recorder),
        "ticks": {
            "count": recorder.ticks.ticks,
            "max_tick_ms": round(recorder.ticks.max_tick_s * 1e3, 1),
            "max_gap_ms": round(recorder.ticks.max_gap_s * 1e3, 1),
            "slow": len(recorder.ticks.slow),
            "p50_tick_ms": round(recorder.ticks.percentile_ms(50.0), 2),
            "p99_tick_ms": round(recorder.ticks.percentile_ms(99.0), 2),
            "p99_interval_ms": round(recorder.ticks.percentile_ms(99.0, vehicle=True), 1),
            "max_interval_ms": round(recorder.ticks.percentile_ms(100.0, vehicle=True), 1),
        },
        "ground_truth_distance_m": gt_summary.get("distance_m"),
        "states": [s[2] for s in recorder.memory.states],
        "warnings": recorder.memory.warnings[-20:],
        "world_poles": None if world is None else len(world.poles_xy),
    }
