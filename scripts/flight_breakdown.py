# ruff: noqa: T201 (a command-line script: it prints its table)
"""Where a flight's metres go, against the training env's episode of the same world.

    python scripts/flight_breakdown.py runs/ACCEPTANCE_RUN [--env-draw 0]

For every mission of an acceptance run (``scripts/sitl_acceptance.py``'s folders) it reads
the flight log's decisions and the mission log, replays the training env's episode of the
same profile, density, seed and selector, and prints per row and pooled per selector:

* ``dec`` / ``env dec``: decisions flown, steps of the env's episode;
* ``plan m``: the sum of the planned legs (A* to the stand-off, the env's measure) and
  ``odo m``: the odometer until exploration ended, whose ratio shows what flying adds to
  planning (overshoot, hover drift) or takes off it (arrival tolerance, line-of-sight cuts);
* ``leg m`` / ``env leg m``: the mean planned leg;
* ``blk``: frontiers blacklisted as "still there after a scan", ``repl``: replans on a
  blocked path, ``home m``: the way home (not in the env's path).

It computes nothing the run did not record, except the env episode it replays.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np


def flight_figures(folder: Path) -> dict[str, Any]:
    """The breakdown of one mission's folder (its summary, flight log and mission log)."""
    from flightstack.app.replay import read_log

    summary = json.loads((folder / "summary.json").read_text())
    _config, decisions = read_log(folder / "flight.mcap")
    legs = [float(d.get("path_length_m") or 0.0) for d in decisions]
    log = (folder / "mission.log").read_text(errors="replace")
    home = re.search(r"returning home: ([0-9.]+) m", log)
    return {
        "selector": summary.get("selector"),
        "profile": summary.get("profile"),
        "density": summary.get("density"),
        "seed": summary.get("seed"),
        "link": summary.get("link"),
        "decisions": len(decisions),
        "plan_m": sum(legs),
        "leg_m": statistics.fmean(legs) if legs else 0.0,
        "odometer_m": float(summary.get("exploration_path_m") or 0.0),
        "blacklisted": log.count("stays after a scan there"),
        "replans": len(re.findall(r"replan #\d+", log)),
        "home_m": float(home.group(1)) if home else 0.0,
    }


def env_figures(
    profile: str, density: str, seed: int, selector: str, model: Path, draw: int
) -> dict[str, Any]:
    """Steps, path and mean leg of the training env's episode of the same world."""
    from flightstack.policy.registry import make_selector
    from training.env import FrontierSelectionEnv

    kwargs: dict[str, Any] = {"model_path": model} if selector == "policy" else {}
    sel = make_selector(selector, **kwargs)
    env = FrontierSelectionEnv(profile=profile, density=density)
    env.reset(seed=seed, options={"noise_draw": draw})
    rng = np.random.default_rng(seed)
    legs: list[float] = []
    info: dict[str, Any] = {}
    for _ in range(env.config.max_steps):
        _obs, _r, terminated, truncated, info = env.run_selector(sel, rng)
        legs.append(float(info.get("path_length_m") or 0.0))
        if terminated or truncated:
            break
    return {
        "env_steps": len(legs),
        "env_path_m": float(info.get("total_path_m") or 0.0),
        "env_leg_m": statistics.fmean(legs) if legs else 0.0,
    }


def main() -> int:
    """Print the breakdown; 0 when at least one mission was read."""
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("run", type=Path, help="an acceptance run folder")
    p.add_argument("--env-draw", type=int, default=0,
                   help="lidar-noise stream of the env episode (default: %(default)s)")  # fmt: skip
    p.add_argument("--model", type=Path, default=Path("models/frontier_policy.onnx"),
                   help="the policy's model (default: %(default)s)")  # fmt: skip
    args = p.parse_args()
    rows = []
    folders = sorted(f for f in args.run.iterdir() if (f / "summary.json").exists())
    print(f"{'selector':<9}{'link':<10}{'seed':>5}{'dec':>5}{'env dec':>8}{'plan m':>8}"
          f"{'odo m':>8}{'odo/plan':>9}{'env m':>8}{'leg m':>7}{'env leg':>8}{'blk':>5}"
          f"{'repl':>5}{'home m':>7}")  # fmt: skip
    for folder in folders:
        try:
            row = flight_figures(folder)
        except (OSError, ValueError, KeyError) as e:
            print(f"{folder}: unreadable ({e})", file=sys.stderr)
            continue
        model = args.model
        row.update(env_figures(row["profile"], row["density"], int(row["seed"]),
                               row["selector"], model, args.env_draw))  # fmt: skip
        rows.append(row)
        print(f"{row['selector']:<9}{row['link']:<10}{row['seed']:>5}{row['decisions']:>5}"
              f"{row['env_steps']:>8}{row['plan_m']:>8.1f}{row['odometer_m']:>8.1f}"
              f"{row['odometer_m'] / max(row['plan_m'], 1e-9):>9.2f}{row['env_path_m']:>8.1f}"
              f"{row['leg_m']:>7.2f}{row['env_leg_m']:>8.2f}{row['blacklisted']:>5}"
              f"{row['replans']:>5}{row['home_m']:>7.1f}", flush=True)  # fmt: skip
    for name in dict.fromkeys(r["selector"] for r in rows):
        mine = [r for r in rows if r["selector"] == name]

        def mean(key: str, rows_: list[dict[str, Any]] = mine) -> float:
            return statistics.fmean(float(r[key]) for r in rows_)

        print(f"{name}: {len(mine)} flights; decisions {mean('decisions'):.1f} against the "
              f"env's {mean('env_steps'):.1f} steps; planned {mean('plan_m'):.2f} m, odometer "
              f"{mean('odometer_m'):.2f} m ({mean('odometer_m') / mean('plan_m'):.3f}x "
              f"planned), env {mean('env_path_m'):.2f} m; mean leg {mean('leg_m'):.2f} m "
              f"against {mean('env_leg_m'):.2f} m; blacklisted {mean('blacklisted'):.1f}, "
              f"replans {mean('replans'):.1f}, way home {mean('home_m'):.2f} m")  # fmt: skip
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
