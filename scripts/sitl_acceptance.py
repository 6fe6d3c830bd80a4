# ruff: noqa: T201 (a command-line script: it prints its table)
"""SITL acceptance (issue 7, point 9): N seeds per link, default profile, medium density.

    python scripts/sitl_acceptance.py [--seeds 0-9] [--links mavlink crazyflie]
        [--vehicle crazyflie] [--selector policy] [--model models/frontier_policy.onnx]
        [--speedup 10] [--env-draws 8] [--env-cache runs/env_reference_cache.json]
        [--out runs/acceptance] [--ray ADDRESS]

Every (link, seed) is one ``flightstack sitl`` run in its own process (so a crash of one
cannot hide in another), on free loopback ports of its own; with ``--ray ADDRESS`` each is
one task of a Ray cluster, as is each env episode below (missions then run side by side:
their wall time, a verdict criterion, grows where they share cores).
A row passes when the mission ended landed, with termination reason
``complete``, at least 95 % of the reachable free area known, no collision, a flown path
within 15 % of the training env's planned path for the same seed and selector, and at most
90 s of wall time. The flown path compared is ``exploration_path_m`` of the summary: the
odometer (0.1 m deadband, so hover jitter is not path) until exploration ended, since the
env's episode has no way home; ``path_length_m`` (with the way home) is in the table too.
The training env's path comes from ``training.env.FrontierSelectionEnv``
run with the same selector (skipped, and reported as such, when the training extra is not
installed), twice: with the profile's planner (``env m``: 0.2 m inflation in ``default``)
and with the flown airframe's planner inflation (``veh m``: body + clearance, 0.55 m for
``generic``), because a bigger airframe closes gaps between poles and plans longer paths in
the env as well. ``--compare`` picks the one the verdict uses (``profile`` by default, the
issue's wording); both ratios are printed and saved. Each env path is the median over
``--env-draws`` episodes of the same world and start that differ only in the lidar noise
(1 cm): that noise alone moves one episode's path by up to 15 % (seeds 0-9, six streams:
0.89-1.15x of the seed's own stream), so a single episode is a noisy yardstick. The
seed's own episode is kept as ``env_draw0_path_m`` with its ratio. Prints the table, writes
``acceptance.json`` and exits 0 only if every row passes.

The env episodes take about half of a run's time and depend only on the seed, the
selector, the model file, the planner radius and the code the env runs, so
``--env-cache`` keeps them in a JSON file keyed by all of these (the code as a digest of
the sources of ``training``, ``sim_hil`` and the flight stack's core, mapping, exploration,
planning and policy packages): a change to any of them misses the cache. ``--env-cache ''``
turns it off.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

COVERAGE_MIN = 0.95
PATH_TOLERANCE = 0.15
WALL_MAX_S = 90.0


def parse_seeds(text: str) -> list[int]:
    """``0-9`` or ``1,4,7``."""
    if "-" in text:
        lo, hi = text.split("-", 1)
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(",") if s]


def env_path_m(
    seed: int,
    selector: str,
    model: Path | None,
    robot_radius_m: float | None = None,
    noise_draw: int = 0,
) -> float | None:
    """Total planned path of the training env's episode for ``seed`` with ``selector``, m.

    ``robot_radius_m`` replaces the profile planner's inflation radius (None keeps it);
    ``noise_draw`` picks the lidar-noise stream (0: the seed's own; same world and start).
    """
    try:
        import dataclasses

        import numpy as np

        from flightstack.exploration.selectors import make_selector
        from training.env import FrontierSelectionEnv
        from training.profiles import EnvConfig
    except ImportError:
        return None
    kwargs: dict[str, Any] = {}
    name = selector
    if selector == "policy":
        if model is None or not model.exists():
            name = "nearest"  # the flight falls back the same way
        else:
            kwargs["model_path"] = model
    sel = make_selector(name, **kwargs)
    config = EnvConfig.for_profile("default")
    if robot_radius_m is not None:
        planner = dataclasses.replace(config.planner, robot_radius_m=robot_radius_m)
        config = dataclasses.replace(config, planner=planner)
    env = FrontierSelectionEnv(profile="default", density="medium", config=config)
    env.reset(seed=seed, options={"noise_draw": noise_draw})
    rng = np.random.default_rng(seed)
    info: dict[str, Any] = {}
    for _ in range(env.config.max_steps):
        _obs, _r, terminated, truncated, info = env.run_selector(sel, rng)
        if terminated or truncated:
            break
    value = info.get("total_path_m")
    return float(value) if value is not None else None


ENV_SOURCES = (
    "training",
    "sim_hil",
    "flightstack/core",
    "flightstack/mapping",
    "flightstack/exploration",
    "flightstack/planning",
    "flightstack/policy",
)
"""The code an env episode runs (relative to the repository root)."""


def env_code_digest(root: Path) -> str:
    """SHA-256 over the paths and contents of the ``*.py`` files of ``ENV_SOURCES``."""
    h = hashlib.sha256()
    for folder in ENV_SOURCES:
        for path in sorted((root / folder).rglob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def _file_digest(path: Path | None) -> str:
    if path is None or not path.exists():
        return "none"
    return hashlib.sha256(path.read_bytes()).hexdigest()


class EnvCache:
    """Env paths already computed, in a JSON file (see the module docstring).

    Args:
        path: The cache file (created on the first store); None: no caching.
        code: ``env_code_digest`` of the tree the episodes run.
        model: The model file (its content is part of the key).
    """

    def __init__(self, path: Path | None, code: str, model: Path | None) -> None:
        self.path = path
        self._prefix = f"{code[:16]}/{_file_digest(model)[:16]}"
        self._data: dict[str, float | None] = {}
        if path is not None and path.exists():
            try:
                self._data = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError) as e:
                print(f"env cache {path} unreadable ({e}): starting afresh", file=sys.stderr)
        self.hits = 0

    def key(self, seed: int, selector: str, radius: float | None, draw: int) -> str:
        """The entry of one episode."""
        return f"{self._prefix}/{selector}/{seed}/{radius}/{draw}"

    def has(self, key: str) -> bool:
        """Whether the entry is there (not counted as a hit)."""
        return key in self._data

    def get(self, key: str) -> tuple[bool, float | None]:
        """(found, path m)."""
        if key in self._data:
            self.hits += 1
            return True, self._data[key]
        return False, None

    def put(self, key: str, value: float | None) -> None:
        """Store one episode's path (and write the file, if there is one)."""
        self._data[key] = value
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self._data, indent=0, sort_keys=True) + "\n")
        tmp.replace(self.path)


def env_reference(
    seed: int,
    selector: str,
    model: Path | None,
    draws: int,
    robot_radius_m: float | None = None,
    cache: EnvCache | None = None,
) -> dict[str, Any]:
    """The env's path for ``seed`` over ``draws`` lidar-noise streams, m.

    The seed fixes the world and the start; the lidar noise (1 cm) is the env's only other
    random input, and it alone moves an episode's path by up to 15 % (a near-tie between two
    frontiers flips, and the explorations part). The reference is the median over the
    streams; ``draw0`` is the seed's own stream (the single episode of ``--env-draws 1``).
    """
    cache = cache if cache is not None else EnvCache(None, "", None)  # stores nothing
    paths: list[float | None] = []
    for k in range(draws):
        key = cache.key(seed, selector, robot_radius_m, k)
        found, value = cache.get(key)
        if not found:
            value = env_path_m(seed, selector, model, robot_radius_m, k)
            if value is not None:
                cache.put(key, value)
        paths.append(value)
    got = [p for p in paths if p is not None]
    if not got:
        return {"median": None, "draw0": None, "min": None, "max": None, "paths": paths}
    return {
        "median": float(statistics.median(got)),
        "draw0": paths[0],
        "min": min(got),
        "max": max(got),
        "paths": paths,
    }


def run_one(link: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """One SITL mission in a child process; its summary plus the wall time."""
    out = args.out / f"{link}-{seed}"
    cmd = [sys.executable, "-m", "flightstack", "sitl", "--link", link, "--seed", str(seed),
           "--profile", "default", "--density", "medium", "--selector", args.selector,
           "--model", str(args.model), "--speedup", str(args.speedup), "--out", str(out),
           "--timeout", str(args.timeout)]  # fmt: skip
    if args.vehicle:
        cmd += ["--vehicle", args.vehicle]
    if args.flight_yaw:
        cmd += ["--flight-yaw", args.flight_yaw]
    t0 = time.monotonic()
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout + 120)
        status = done.returncode
    except subprocess.TimeoutExpired:
        status = -1
    wall = time.monotonic() - t0
    try:
        summary: dict[str, Any] = json.loads((out / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        summary = {"termination_reason": f"no summary (exit {status})"}
    summary["process_wall_s"] = wall
    summary["exit_status"] = status
    return summary


def mission_task(job: tuple[str, int, argparse.Namespace]) -> dict[str, Any]:
    """One Ray task: ``run_one(link, seed, args)`` (its own emulator on its own free ports)."""
    return run_one(*job)


def env_task(job: tuple[int, str, Path | None, float | None, int]) -> float | None:
    """One Ray task: ``env_path_m(seed, selector, model, radius, draw)``."""
    return env_path_m(*job)


def _importable() -> Any:
    """This script as the module ``sitl_acceptance`` (a Ray worker imports it by that name).

    Run as ``__main__``, its functions could not be found on a worker; the cluster's
    ``PYTHONPATH`` holds the scripts folder (``training.cluster.runtime_env``).
    """
    import importlib

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    return importlib.import_module("sitl_acceptance")


def run_on_ray(
    args: argparse.Namespace, seeds: list[int], radii: dict[str, float], cache: EnvCache
) -> dict[tuple[str, int], dict[str, Any]]:
    """Every mission and every env episode not in ``cache``, one Ray task each.

    The env paths go into ``cache`` (so ``env_reference`` finds them all); returns the
    missions' rows by (link, seed).
    """
    from training.cluster import connect, ray_map

    me = _importable()
    # A worker's current directory is not ours: every path it is given is absolute.
    args = argparse.Namespace(**{**vars(args), "out": args.out.resolve(),
                                 "model": args.model.resolve()})  # fmt: skip
    jobs: list[tuple[int, str, Path | None, float | None, int]] = []
    for seed in seeds:
        for radius in dict.fromkeys([None, *radii.values()]):
            for k in range(args.env_draws):
                if not cache.has(cache.key(seed, args.selector, radius, k)):
                    jobs.append((seed, args.selector, args.model, radius, k))
    missions = [(link, seed, args) for seed in seeds for link in args.links]
    timeout = (args.timeout + 180) * max(len(missions), 1)
    with connect(args.ray):  # one connection (and one local Ray) for both maps
        paths = ray_map(me.env_task, jobs, args.ray, timeout, desc="env episodes")
        for (seed, selector, _m, radius, k), path in zip(jobs, paths, strict=True):
            cache.put(cache.key(seed, selector, radius, k), path)
        cache.hits -= len(jobs)  # the table finds these in the cache: this run's, not a hit
        rows = ray_map(me.mission_task, missions, args.ray, timeout, desc="missions")
    return {(link, seed): row for (link, seed, _a), row in zip(missions, rows, strict=True)}


def verdict(row: dict[str, Any]) -> list[str]:
    """What fails in a row (empty when it passes)."""
    fails = []
    if not row.get("landed"):
        fails.append("not landed")
    if row.get("termination_reason") != "complete":
        fails.append(f"reason {row.get('termination_reason')!r}")
    if (row.get("coverage") or 0.0) < COVERAGE_MIN:
        fails.append(f"coverage {row.get('coverage') or 0.0:.1%}")
    if row.get("collisions") != 0:
        fails.append(f"collisions {row.get('collisions')}")
    ratio = row.get("path_ratio")
    if ratio is not None and not path_ok(ratio):
        fails.append(f"path {ratio:.2f}x env")
    if (row.get("wall_time_s") or 1e9) > WALL_MAX_S:
        fails.append(f"wall {row.get('wall_time_s')} s")
    return fails


def env_self_agreement(rows: list[dict[str, Any]]) -> tuple[int, int]:
    """How many of the env's own noise draws lie within ``PATH_TOLERANCE`` of their median.

    The yardstick of the path criterion measured on itself: each seed's env episodes (the
    ``env_paths_m`` of its rows, counted once per seed) against the median they make. A
    flight can agree with the env no better than the env agrees with itself.

    Returns:
        (draws within the tolerance, draws counted).
    """
    seen: dict[int, list[float]] = {}
    for r in rows:
        paths = [p for p in r.get("env_paths_m") or [] if p is not None]
        if paths and r.get("seed") is not None:
            seen.setdefault(int(r["seed"]), paths)
    within = total = 0
    for paths in seen.values():
        median = statistics.median(paths)
        within += sum(path_ok(p / median) for p in paths)
        total += len(paths)
    return within, total


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def path_ok(ratio: float | None) -> bool:
    """True when a path ratio exists and lies within ``PATH_TOLERANCE`` of 1."""
    return ratio is not None and abs(ratio - 1.0) <= PATH_TOLERANCE


def main() -> int:
    """Run the table; 0 only when every row passes."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="0-9")
    p.add_argument("--links", nargs="+", default=["mavlink", "crazyflie"])
    p.add_argument("--vehicle", default="crazyflie",
                   help="emulated airframe on both links: crazyflie (the policy's size), "
                        "generic (a 0.30 m quad), '' = each link's default")  # fmt: skip
    p.add_argument("--selector", default="policy")
    p.add_argument("--flight-yaw", default="", help="path, keep or sweep ('' = the profile's)")
    p.add_argument("--model", type=Path, default=Path("models/frontier_policy.onnx"))
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument("--timeout", type=float, default=150.0)
    p.add_argument("--out", type=Path, default=Path("runs/acceptance"))
    p.add_argument("--compare", choices=("profile", "vehicle"), default="profile",
                   help="the env path of the verdict: profile or airframe planner")  # fmt: skip
    p.add_argument("--env-draws", type=int, default=8,
                   help="lidar-noise streams of the env path (median); 1: one episode")  # fmt: skip
    p.add_argument("--env-cache", default="runs/env_reference_cache.json",
                   help="file of env paths already computed ('' = none)")  # fmt: skip
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="one Ray task per mission and per env episode: 'local', 'auto' or "
                        "the head's HOST:PORT (training.cluster); default: none, one "
                        "mission after the other")  # fmt: skip
    args = p.parse_args()
    if args.env_draws < 1:
        p.error("--env-draws must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    header = (f"{'link':<10}{'seed':>5}  {'landed':<7}{'reason':<26}{'cover':>7}"
              f"{'coll':>5}{'total m':>8}{'expl m':>8}{'env m':>8}{'env range':>14}{'ratio':>7}"
              f"{'veh m':>8}{'ratio':>7}{'wall s':>8}  verdict")  # fmt: skip
    print(header)
    from flightstack.app.sitl import SitlOptions, planner_radius_m

    root = Path(__file__).resolve().parent.parent
    cache = EnvCache(Path(args.env_cache) if args.env_cache else None,
                     env_code_digest(root), args.model)  # fmt: skip
    veh_env: dict[tuple[int, float], dict[str, Any]] = {}
    seeds = parse_seeds(args.seeds)
    radii = {link: planner_radius_m("default", SitlOptions(link=link, vehicle=args.vehicle
                                                           or None).airframe)
             for link in args.links}  # fmt: skip
    missions = run_on_ray(args, seeds, radii, cache) if args.ray else {}
    for seed in seeds:
        env = env_reference(seed, args.selector, args.model, args.env_draws, cache=cache)
        env_m = env["median"]
        for link in args.links:
            radius = radii[link]
            if (seed, radius) not in veh_env:
                veh_env[seed, radius] = env_reference(
                    seed, args.selector, args.model, args.env_draws, radius, cache
                )
            veh_m = veh_env[seed, radius]["median"]
            row = missions[link, seed] if args.ray else run_one(link, seed, args)
            row["env_path_m"] = env_m
            row["env_paths_m"] = env["paths"]
            row["env_draw0_path_m"] = env["draw0"]
            row["vehicle_env_path_m"] = veh_m
            row["vehicle_env_paths_m"] = veh_env[seed, radius]["paths"]
            row["vehicle_planner_radius_m"] = radius
            # The env's episode ends at its last goal: compare the path flown until the
            # mission decided exploration was over (the way home is not in the env's path).
            flown = row.get("exploration_path_m") or row.get("path_length_m")
            row["profile_path_ratio"] = flown / env_m if flown and env_m else None
            row["vehicle_path_ratio"] = flown / veh_m if flown and veh_m else None
            draw0 = env["draw0"]
            row["draw0_path_ratio"] = flown / draw0 if flown and draw0 else None
            row["path_ratio"] = row[f"{args.compare}_path_ratio"]
            fails = verdict(row)
            row["pass"] = not fails
            rows.append(row)
            ratio = _fmt(row["profile_path_ratio"], ".2f")
            veh_ratio = _fmt(row["vehicle_path_ratio"], ".2f")
            env_txt, veh_txt = _fmt(env_m, ".1f"), _fmt(veh_m, ".1f")
            spread = "-" if env["min"] is None else f"{env['min']:.1f}-{env['max']:.1f}"
            reason = str(row.get("termination_reason"))[:25]
            result = "PASS" if not fails else "; ".join(fails)
            print(f"{link:<10}{seed:>5}  {bool(row.get('landed'))!s:<7}{reason:<26}"
                  f"{(row.get('coverage') or 0):>7.1%}{row.get('collisions')!s:>5}"
                  f"{(row.get('path_length_m') or 0):>8.1f}{(flown or 0):>8.1f}"
                  f"{env_txt:>8}{spread:>14}{ratio:>7}{veh_txt:>8}{veh_ratio:>7}"
                  f"{(row.get('wall_time_s') or 0):>8.1f}  {result}", flush=True)  # fmt: skip
    passed = sum(r["pass"] for r in rows)
    if cache.path is not None:
        print(f"env episodes from the cache {cache.path}: {cache.hits}")
    print(f"{passed}/{len(rows)} rows pass (path compared with the {args.compare} env)")
    for kind in ("profile", "vehicle", "draw0"):
        ok = sum(path_ok(r.get(f"{kind}_path_ratio")) for r in rows)
        print(f"path within {PATH_TOLERANCE:.0%} of the {kind} env: {ok}/{len(rows)}")
    within, total = env_self_agreement(rows)
    print(f"the env's own draws within {PATH_TOLERANCE:.0%} of their median: {within}/{total}")
    (args.out / "acceptance.json").write_text(json.dumps(rows, indent=2, default=str) + "\n")
    return 0 if passed == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
