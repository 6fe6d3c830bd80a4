# ruff: noqa: T201 (a command-line script: it prints its table)
r"""How well variants of the training env predict flights already flown, row by row.

    python scripts/env_agreement.py runs/A/acceptance.json [runs/B/acceptance.json ...] \
        [--variant base] [--variant flown:path_measure=flown] \
        [--variant beams:route_beams=4,route_turn_rad=1.7408] [--draws 3]

For every (world, selector) that the acceptance runs flew, it runs the env's episode of the
same profile, density and seed under each variant (``EnvConfig`` fields overridden; the
median over ``--draws`` lidar-noise streams, as ``sitl_acceptance.py`` takes it) and prints,
per variant and selector, how many flown rows lie within 15 % of that env path, the rms of
ln(flown / env), the mean ratio and the env's mean decisions. Flights are not re-flown: the
question is which env would have called them right. Where the runs flew a world more than once
(two links, two runs) it also prints how often two flights of one world lie within 15 % of
each other: a floor that no deterministic env path can beat.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from sitl_acceptance import PATH_TOLERANCE, path_ok  # a sibling script, not a package

Key = tuple[str, str, int, str]  # profile, density, seed, selector


def parse_variant(text: str) -> tuple[str, dict[str, Any]]:
    """``NAME:field=value,field=value`` (values as JSON, else strings); ``base`` alone."""
    name, _, rest = text.partition(":")
    overrides: dict[str, Any] = {}
    for item in filter(None, rest.split(",")):
        field, sep, raw = item.partition("=")
        if not sep:
            raise SystemExit(f"--variant {text!r}: {item!r} is not field=value")
        try:
            overrides[field] = json.loads(raw)
        except json.JSONDecodeError:
            overrides[field] = raw
    return name, overrides


def env_episode(
    key: Key,
    model: Path,
    overrides: dict[str, Any],
    draw: int,
    record: list[dict[str, Any]] | None = None,
) -> tuple[float, int]:
    """(total path m, decisions) of the env's episode for one flown row's world and selector.

    ``record``, when given, receives each decision as a flight log's ``/decision`` message
    holds it (``env_decision``), so that an env episode can be laid next to a flight.
    """
    from flightstack.policy.registry import make_selector
    from training.env import FrontierSelectionEnv
    from training.profiles import EnvConfig

    profile, density, seed, selector = key
    kwargs = {"model_path": model} if selector == "policy" else {}
    sel = make_selector(selector, **kwargs)
    config = EnvConfig.for_profile(profile, **overrides)
    env = FrontierSelectionEnv(profile=profile, density=density, config=config)
    env.reset(seed=seed, options={"noise_draw": draw})
    rng = np.random.default_rng(seed)  # as sitl_acceptance.env_path_m
    info: dict[str, Any] = {}
    for _ in range(config.max_steps):
        # env.run_selector(sel, rng), with the context kept for the record
        ctx = env.selection_context(rng)
        index = sel.select(ctx)
        if record is not None:
            record.append(env_decision(ctx, index))
        _obs, _r, terminated, truncated, info = env.step_selection(index)
        if terminated or truncated:
            break
    return float(info["total_path_m"]), int(env.episode.steps)


def env_decision(ctx: Any, index: int) -> dict[str, Any]:
    """One env decision (a ``SelectionContext`` and the index chosen) as a ``/decision``."""
    from flightstack.app.schemas import pack_states

    spec = ctx.spec
    goal = ctx.frontiers[index].goal_xy
    return {
        "goal_xy": [float(goal[0]), float(goal[1])],
        "spec": {"origin_x": spec.origin_x, "origin_y": spec.origin_y,
                 "resolution_m": spec.resolution_m, "rows": spec.rows, "cols": spec.cols},
        "states": pack_states(ctx.states),
        "pose": {"x": float(ctx.pose.x), "y": float(ctx.pose.y)},
        "frontiers": [{"goal_xy": list(f.goal_xy)} for f in ctx.frontiers],
    }  # fmt: skip


def row_key(row: dict[str, Any]) -> Key:
    """The (profile, density, seed, selector) of an acceptance row or a mission summary."""
    return (str(row["profile"]), str(row["density"]), int(row["seed"]), str(row["selector"]))


def paths_agree(a_m: float, b_m: float) -> bool:
    """Two flights' paths agree when the longer is at most 15 % longer than the shorter."""
    return max(a_m, b_m) / min(a_m, b_m) - 1.0 <= PATH_TOLERANCE


def figures(rows: list[dict[str, Any]], env: dict[Key, tuple[float, float]]) -> str:
    """One selector's agreement figures against one variant's env paths."""
    logs = [math.log(r["exploration_path_m"] / env[row_key(r)][0]) for r in rows]
    within = sum(path_ok(math.exp(x)) for x in logs)
    rms = math.sqrt(statistics.fmean(x * x for x in logs))
    mean = statistics.fmean(math.exp(x) for x in logs)
    steps = statistics.fmean(env[row_key(r)][1] for r in rows)
    return f"{within}/{len(rows)} within, rms {rms:.3f}, mean {mean:.3f}, env decisions {steps:.1f}"


def pair_agreement(rows: list[dict[str, Any]]) -> tuple[int, int]:
    """(pairs within 15 % of each other, pairs) over the flights of each world and selector.

    Neither flight is the reference, so the longer may be at most 15 % longer than the shorter.
    """
    by: dict[Key, list[float]] = {}
    for r in rows:
        by.setdefault(row_key(r), []).append(float(r["exploration_path_m"]))
    pairs = [(a, b) for paths in by.values() for a, b in itertools.combinations(paths, 2)]
    return sum(paths_agree(a, b) for a, b in pairs), len(pairs)


def main(argv: list[str] | None = None) -> int:
    """Print the agreement table."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("acceptance", type=Path, nargs="+", help="acceptance.json of a run")
    p.add_argument("--variant", action="append", default=None, help="NAME:field=value,...")
    p.add_argument("--draws", type=int, default=1, help="lidar-noise streams per episode")
    p.add_argument("--model", type=Path, default=Path("models/frontier_policy.onnx"))
    args = p.parse_args(argv)
    rows = [
        r
        for path in args.acceptance
        for r in json.loads(path.read_text())
        if r.get("exploration_path_m") and r.get("termination_reason") == "complete"
    ]
    if not rows:
        raise SystemExit("no complete row with an exploration path in these runs")
    keys = sorted({row_key(r) for r in rows})
    selectors = sorted({k[3] for k in keys})
    print(f"{len(rows)} complete rows over {len(keys)} (world, selector) pairs")
    for sel in selectors:
        within, pairs = pair_agreement([r for r in rows if r["selector"] == sel])
        if pairs:
            print(f"{sel}: two flights of one world within 15 % of each other: {within}/{pairs}")
    for text in args.variant or ["base"]:
        name, overrides = parse_variant(text)
        env: dict[Key, tuple[float, float]] = {}
        for k in keys:
            runs = [env_episode(k, args.model, overrides, d) for d in range(args.draws)]
            env[k] = (statistics.median(a for a, _ in runs), statistics.fmean(b for _, b in runs))
        parts = [
            f"{sel}: {figures([r for r in rows if r['selector'] == sel], env)}" for sel in selectors
        ]
        print(f"{name:>12}  " + " | ".join(parts), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
