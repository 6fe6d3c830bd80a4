"""Benchmark of the emulator: physics steps per second and achieved real-time factor.

``python -m sim_hil.bench [--duration 30] [--physics-rate 1000] [--vehicle crazyflie]
[--no-lidar] [--speedup 20] [--json]``

1. *Physics*: the compiled 6-DoF kernel alone (rigid body, motors, attitude/rate loops),
   stepped in the emulator's 2 ms chunks; reports physics steps per second.
2. *Full emulator, as fast as possible*: a world (default profile, medium density, seed 7),
   the autopilot flying a take-off and a slow square at 1 m, with every sensor on (mocap
   100 Hz, odometry, Multi-ranger 20 Hz, flow-deck down ranger and, unless ``--no-lidar``, the
   720-beam lidar at 10 Hz); reports the achieved real-time factor.
3. *Paced* (with ``--speedup N``): the same run paced at N times real time; reports whether
   the loop kept up (achieved factor and overruns).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import time
from typing import Any

import numpy as np

from flightstack.core.types import Pose
from sim_hil.autopilot import AutopilotKind
from sim_hil.dynamics import AttitudeCommand, Multirotor
from sim_hil.simulator import SimConfig, Simulator
from sim_hil.vehicle_params import VehicleParams
from sim_hil.vehicle_sensors import RangeSamplerConfig
from sim_hil.world import World, world_for_seed


def bench_physics(vehicle: VehicleParams, rate_hz: float, sim_s: float) -> dict[str, float]:
    """Step the bare physics for ``sim_s`` vehicle seconds in 2 ms chunks."""
    body = Multirotor(
        vehicle, physics_rate_hz=rate_hz, start=Pose(0.0, 0.0, 1.0), start_in_air=True
    )
    cmd = AttitudeCommand(0.02, -0.01, 0.0, 0.0, vehicle.weight_n, False, True)
    body.advance(cmd, 0.002)  # compile / load the cached machine code outside the timing
    n_chunks = round(sim_s / 0.002)
    t0 = time.perf_counter()
    for i in range(2, n_chunks + 2):
        body.advance(cmd, i * 0.002)
    wall = time.perf_counter() - t0
    steps = n_chunks * round(0.002 * rate_hz)
    return {"physics_steps": steps, "physics_wall_s": wall, "physics_steps_per_s": steps / wall}


_SQUARE_M = 0.5  # half side of the flown square, m


def _clear_start(world: World, radius_m: float) -> World:
    """The world with its start moved to the nearest spot where the square is clear of poles."""
    offsets = [(dx * _SQUARE_M, dy * _SQUARE_M) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    s = world.start
    for ring in range(40):
        for cx, cy in _ring(s.x, s.y, ring * 0.25):
            pts = [(cx + dx, cy + dy) for dx, dy in offsets]
            if min(world.distances_to_nearest_pole(pts)) > radius_m + 0.3:
                return dataclasses.replace(world, start=Pose(cx, cy, s.z, s.yaw))
    raise RuntimeError("no clear spot for the bench square")


def _ring(x: float, y: float, r: float) -> list[tuple[float, float]]:
    if r == 0.0:
        return [(x, y)]
    n = max(8, round(2.0 * math.pi * r / 0.25))
    return [(x + r * math.cos(2 * math.pi * k / n), y + r * math.sin(2 * math.pi * k / n))
            for k in range(n)]  # fmt: skip


def _mission_sim(args: argparse.Namespace) -> Simulator:
    vehicle = VehicleParams.for_name(args.vehicle)
    world = _clear_start(world_for_seed("default", "medium", 7), vehicle.radius_m)
    kind = AutopilotKind.CRAZYFLIE if args.vehicle == "crazyflie" else AutopilotKind.ARDUCOPTER
    cfg = SimConfig(
        autopilot=kind,
        vehicle=args.vehicle,
        physics_rate_hz=args.physics_rate,
        ranges=RangeSamplerConfig(lidar=not args.no_lidar),
    )
    sim = Simulator(world, cfg, np.random.default_rng(7))
    sim.step(0.5)
    ap = sim.autopilot
    if not ap.arm().accepted or not ap.takeoff(1.0, 2.0).accepted:
        raise RuntimeError("bench vehicle refused to arm/take off")
    return sim


def _fly_square(sim: Simulator, sim_s: float, speedup: float | None) -> dict[str, float]:
    """Fly a 1 m square with streamed position setpoints for ``sim_s`` seconds."""
    ap, start = sim.autopilot, sim.world.start
    h = _SQUARE_M
    corners = [(h, h), (-h, h), (-h, -h), (h, -h)]
    t_end = sim.time_s + sim_s
    wall, ticks, overruns = 0.0, 0, 0
    k = 0
    while sim.time_s < t_end - 1e-9:
        cx, cy = corners[k % 4]
        if ap.kind is AutopilotKind.CRAZYFLIE:
            ap.notify_setpoint_stop(0)
            ap.go_to(start.x + cx, start.y + cy, 1.0, None, 2.0)
        else:
            ap.set_position_target(start.x + cx, start.y + cy, 1.0)
        stats = sim.run(speedup=speedup, until_s=min(sim.time_s + 2.5, t_end))
        wall += stats.wall_time_s
        ticks += stats.ticks
        overruns += stats.overruns
        k += 1
    return {"sim_s": sim_s, "wall_s": wall, "rtf": sim_s / wall, "ticks": ticks,
            "overruns": overruns}  # fmt: skip


def run(args: argparse.Namespace) -> dict[str, Any]:
    """All benchmark figures as one dict (best of ``args.repeat`` runs, and the median)."""
    vehicle = VehicleParams.for_name(args.vehicle)
    out: dict[str, Any] = {"vehicle": vehicle.name, "physics_rate_hz": args.physics_rate,
                           "lidar": not args.no_lidar, "repeat": args.repeat}  # fmt: skip
    phys = [bench_physics(vehicle, args.physics_rate, args.duration) for _ in range(args.repeat)]
    out.update(max(phys, key=lambda r: r["physics_steps_per_s"]))
    out["physics_steps_per_s_median"] = statistics.median(r["physics_steps_per_s"] for r in phys)
    sim = _mission_sim(args)
    sim.step(2.5)
    fast = [_fly_square(sim, args.duration, None) for _ in range(args.repeat)]
    best = max(fast, key=lambda r: r["rtf"])
    out["real_time_factor"] = best["rtf"]
    out["real_time_factor_median"] = statistics.median(r["rtf"] for r in fast)
    out["full_sim_s"] = best["sim_s"]
    out["full_wall_s"] = best["wall_s"]
    out["crashed"] = sim.autopilot.crashed
    if args.speedup:
        paced = _fly_square(sim, min(args.duration, 10.0 * args.speedup), args.speedup)
        out["paced_speedup"] = args.speedup
        out["paced_real_time_factor"] = paced["rtf"]
        out["paced_overruns"] = paced["overruns"]
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    p = argparse.ArgumentParser(prog="python -m sim_hil.bench", description=__doc__.split("\n")[0])
    p.add_argument(
        "--duration",
        type=float,
        default=30.0,
        help="vehicle time per run, s (default: %(default)s)",
    )
    p.add_argument(
        "--physics-rate", type=float, default=1000.0, help="physics rate, Hz (default: %(default)s)"
    )
    p.add_argument(
        "--vehicle",
        choices=["crazyflie", "generic"],
        default="crazyflie",
        help="airframe parameters (default: %(default)s)",
    )
    p.add_argument("--no-lidar", action="store_true", help="leave the 360-degree lidar off")
    p.add_argument(
        "--speedup",
        type=float,
        default=20.0,
        help="also run paced at this many vehicle s per wall s, 0 = skip (default: %(default)s)",
    )
    p.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="runs per figure (best and median), a count (default: %(default)s)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    if args.repeat < 1:
        p.error("--repeat must be >= 1")
    out = run(args)
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f"physics ({out['vehicle']}, {args.physics_rate:.0f} Hz): "
        f"{out['physics_steps_per_s']:,.0f} steps/s best of {args.repeat} "
        f"(median {out['physics_steps_per_s_median']:,.0f}), "
        f"{out['physics_steps_per_s'] / args.physics_rate:,.0f}x real time for the physics alone"
    )
    print(
        f"full emulator, all sensors{'' if out['lidar'] else ' but the lidar'}: "
        f"real-time factor {out['real_time_factor']:.1f} best of {args.repeat} "
        f"(median {out['real_time_factor_median']:.1f}; "
        f"{out['full_sim_s']:.0f} s simulated in {out['full_wall_s']:.2f} s)"
    )
    if "paced_speedup" in out:
        ok = (
            "kept up"
            if out["paced_overruns"] == 0 and math.isfinite(out["paced_real_time_factor"])
            else "fell behind"
        )
        print(
            f"paced at {out['paced_speedup']:g}x: achieved {out['paced_real_time_factor']:.1f}x, "
            f"{out['paced_overruns']} overruns ({ok})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
