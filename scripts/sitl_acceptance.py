# ruff: noqa: T201 (a command-line script: it prints its table)
"""SITL acceptance: N seeds per link and selector, for one profile and density.

    python scripts/sitl_acceptance.py [--profile default] [--density medium] [--seeds 0-9]
        [--links mavlink crazyflie] [--selectors policy nearest] [--vehicle crazyflie]
        [--model PATH] [--speedup 10] [--env-draws 8]
        [--env-cache runs/env_reference_cache.json] [--out runs/acceptance]

Every (selector, link, seed) is one ``flightstack sitl`` run in its own process (so a crash
of one cannot hide in another). A row passes when the mission ended landed, with
termination reason ``complete``, at least 95 % of the reachable free area known, no
collision and at most 90 s of wall time. The path criterion is stated over the distribution
of a run's rows, per selector (issue 19): at least 95 % of the rows within 15 % of the
training env's planned path for the same world and selector, and the mean ratio within 5 %
of 1 (``path_criterion``). The flown path compared is ``exploration_path_m`` of the summary:
the odometer (0.1 m deadband, so hover jitter is not path) until exploration ended, since
the env's episode has no way home; ``path_length_m`` (with the way home) is in the table too.
The pooled figures per selector end the table, with the policy's flown mean path over
Nearest's when both flew.

The training env's path comes from ``training.env.FrontierSelectionEnv`` of the same
profile and density run with the same selector (skipped, and reported as such, when the
training extra is not installed), twice: with the profile's planner (``env m``) and with the
flown airframe's planner inflation (``veh m``: body + clearance, 0.55 m for ``generic``),
because a bigger airframe closes gaps between poles and plans longer paths in the env as
well. ``--compare`` picks the one the verdict uses (``profile`` by default, the issue's
wording); both ratios are printed and saved. Each env path is the median over
``--env-draws`` episodes of the same world and start that differ only in the lidar noise
(1 cm): that noise alone moves one episode's path by up to 15 % (default medium seeds 0-9,
six streams: 0.89-1.15x of the seed's own stream), so a single episode is a noisy
yardstick. The seed's own episode is kept as ``env_draw0_path_m`` with its ratio. Prints the
table, writes ``acceptance.json`` and exits 0 only if every row passes and the path
criterion holds for every selector.

The env episodes take about half of a run's time and depend only on the seed, the
profile, the density, the selector, the model file, the planner radius and the code the env
runs, so ``--env-cache`` keeps them in a JSON file keyed by all of these (the code as a
digest of the sources of ``training``, ``sim_hil`` and the flight stack's core, mapping,
exploration, planning, policy and mission packages): a change to any of them misses the cache.
``--env-cache ''`` turns it off.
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
ROWS_WITHIN_MIN = 0.95
"""Share of a run's rows (per selector) whose path lies within ``PATH_TOLERANCE``."""
MEAN_RATIO_TOLERANCE = 0.05
"""A run's mean path ratio (per selector) lies within this of 1."""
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
    profile: str = "default",
    density: str = "medium",
) -> float | None:
    """Total planned path of the training env's episode for ``seed`` with ``selector``, m.

    ``robot_radius_m`` replaces the profile planner's inflation radius (None keeps it);
    ``noise_draw`` picks the lidar-noise stream (0: the seed's own; same world and start).
    """
    try:
        import dataclasses

        import numpy as np

        from flightstack.policy.registry import make_selector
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
    config = EnvConfig.for_profile(profile)
    if robot_radius_m is not None:
        planner = dataclasses.replace(config.planner, robot_radius_m=robot_radius_m)
        config = dataclasses.replace(config, planner=planner)
    env = FrontierSelectionEnv(profile=profile, density=density, config=config)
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
    "flightstack/mission",
)
"""The code an env episode runs (relative to the repository root): the arena env stops at
the flight's stand-offs (``flightstack.mission.decision``)."""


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

    def __init__(
        self,
        path: Path | None,
        code: str,
        model: Path | None,
        profile: str = "default",
        density: str = "medium",
    ) -> None:
        self.path = path
        self._prefix = f"{code[:16]}/{_file_digest(model)[:16]}"
        if (profile, density) != ("default", "medium"):  # the keys of older caches stay valid
            self._prefix += f"/{profile}/{density}"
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
    world: tuple[str, str] = ("default", "medium"),
) -> dict[str, Any]:
    """The env's path for ``seed`` over ``draws`` lidar-noise streams, m.

    The seed fixes the world and the start; the lidar noise (1 cm) is the env's only other
    random input, and it alone moves an episode's path by up to 15 % (a near-tie between two
    frontiers flips, and the explorations part). The reference is the median over the
    streams; ``draw0`` is the seed's own stream (the single episode of ``--env-draws 1``).
    ``world`` is the (profile, density) the seed's world is drawn from.
    """
    cache = cache if cache is not None else EnvCache(None, "", None)  # stores nothing
    paths: list[float | None] = []
    for k in range(draws):
        key = cache.key(seed, selector, robot_radius_m, k)
        found, value = cache.get(key)
        if not found:
            value = env_path_m(seed, selector, model, robot_radius_m, k, *world)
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


def env_world_file(seed: int, profile: str, density: str, folder: Path) -> Path | None:
    """The world and start the training env draws for ``seed``, as a world file to fly.

    The env redraws a world whose start offers no reachable frontier (up to
    ``EnvConfig.max_reset_attempts`` times): ``sim_hil world --seed`` writes the first draw
    only, so without this file such a seed would fly another world than its env reference
    (arena, high, seed 4: an enclosed start, "complete" at 10.8 % known after one spin,
    against the env's 18.2 m on the redrawn world). None without the training extra.
    """
    try:
        from training.env import FrontierSelectionEnv
    except ImportError:
        return None
    env = FrontierSelectionEnv(profile=profile, density=density)
    env.reset(seed=seed)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"env-world-{profile}-{density}-{seed}.json"
    env.world.save(path)
    return path


def run_one(link: str, seed: int, args: argparse.Namespace, selector: str) -> dict[str, Any]:
    """One SITL mission in a child process; its summary plus the wall time.

    It flies the env's world for the seed (``env_world_file``) where the training extra is
    installed, else the seed's first draw.
    """
    out = args.out / (f"{link}-{seed}" if len(args.selectors) == 1 else f"{selector}-{link}-{seed}")
    cmd = [sys.executable, "-m", "flightstack", "sitl", "--link", link, "--seed", str(seed),
           "--profile", args.profile, "--density", args.density, "--selector", selector,
           "--model", str(args.model), "--speedup", str(args.speedup), "--out", str(out),
           "--timeout", str(args.timeout)]  # fmt: skip
    if args.vehicle:
        cmd += ["--vehicle", args.vehicle]
    if args.flight_yaw:
        cmd += ["--flight-yaw", args.flight_yaw]
    world = env_world_file(seed, args.profile, args.density, args.out / "worlds")
    if world is not None:
        cmd += ["--world", str(world.resolve())]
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


def mission_task(job: tuple[str, int, argparse.Namespace, str]) -> dict[str, Any]:
    """One Ray task: ``run_one(link, seed, args, selector)`` (its own emulator and ports)."""
    return run_one(*job)


def env_task(job: tuple[int, str, Path | None, float | None, int, str, str]) -> float | None:
    """One Ray task: ``env_path_m(seed, selector, model, radius, draw, profile, density)``."""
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
    args: argparse.Namespace, radii: dict[str, float], cache: EnvCache
) -> dict[tuple[str, str, int], dict[str, Any]]:
    """Every mission and every env episode not in ``cache``, one Ray task each.

    The env paths go into ``cache`` (so ``env_reference`` finds them all); returns the
    missions' rows by (selector, link, seed).
    """
    from training.cluster import connect, ray_map

    me = _importable()
    # A worker's current directory is not ours: every path it is given is absolute.
    args = argparse.Namespace(**{**vars(args), "out": args.out.resolve(),
                                 "model": args.model.resolve()})  # fmt: skip
    seeds = parse_seeds(args.seeds)
    jobs: list[tuple[int, str, Path | None, float | None, int, str, str]] = []
    for selector in args.selectors:
        for seed in seeds:
            for radius in dict.fromkeys([None, *radii.values()]):
                for k in range(args.env_draws):
                    if not cache.has(cache.key(seed, selector, radius, k)):
                        jobs.append((seed, selector, args.model, radius, k, args.profile,
                                     args.density))  # fmt: skip
    missions = [
        (link, seed, args, selector)
        for selector in args.selectors
        for seed in seeds
        for link in args.links
    ]
    timeout = (args.timeout + 180) * max(len(missions), 1)
    with connect(args.ray):  # one connection (and one local Ray) for both maps
        paths = ray_map(me.env_task, jobs, args.ray, timeout, desc="env episodes")
        for job, path in zip(jobs, paths, strict=True):
            cache.put(cache.key(job[0], job[1], job[3], job[4]), path)
        cache.hits -= len(jobs)  # the table finds these in the cache: this run's, not a hit
        rows = ray_map(me.mission_task, missions, args.ray, timeout, desc="missions")
    return {(sel, link, seed): row for (link, seed, _a, sel), row in zip(missions, rows,
                                                                          strict=True)}  # fmt: skip


def verdict(row: dict[str, Any], path: bool = True) -> list[str]:
    """What fails in a row (empty when it passes); ``path=False`` leaves out the path ratio.

    The acceptance of a run judges the path over its rows (``path_criterion``); the per-row
    path verdict is the executive's older rule, still printed by ``acceptance_table``.
    """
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
    if path and ratio is not None and not path_ok(ratio):
        fails.append(f"path {ratio:.2f}x env")
    if (row.get("wall_time_s") or 1e9) > WALL_MAX_S:
        fails.append(f"wall {row.get('wall_time_s')} s")
    return fails


def env_self_agreement(rows: list[dict[str, Any]]) -> tuple[int, int]:
    """How many of the env's own noise draws lie within ``PATH_TOLERANCE`` of their median.

    The yardstick of the path criterion measured on itself: each seed's env episodes (the
    ``env_paths_m`` of its rows, counted once per seed and selector) against their median. A
    flight can agree with the env no better than the env agrees with itself.

    Returns:
        (draws within the tolerance, draws counted).
    """
    seen: dict[tuple[str, int], list[float]] = {}
    for r in rows:
        paths = [p for p in r.get("env_paths_m") or [] if p is not None]
        if paths and r.get("seed") is not None:
            name = str(r.get("selector_requested", r.get("selector")))
            seen.setdefault((name, int(r["seed"])), paths)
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


def path_criterion(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The path criterion over a run's rows of one selector (issue 19, point 1).

    Holds when at least ``ROWS_WITHIN_MIN`` of the rows lie within ``PATH_TOLERANCE`` of the
    env path and the mean ratio lies within ``MEAN_RATIO_TOLERANCE`` of 1. Rows without a
    ratio (no env reference, no flight) count as outside.

    Returns:
        ``rows``, ``within``, ``mean_ratio`` (None without ratios), ``min_ratio``,
        ``max_ratio`` and ``holds``.
    """
    ratios = [r["path_ratio"] for r in rows if r.get("path_ratio") is not None]
    within = sum(path_ok(x) for x in ratios)
    mean = statistics.fmean(ratios) if ratios else None
    holds = (
        bool(rows)
        and within >= ROWS_WITHIN_MIN * len(rows)
        and mean is not None
        and abs(mean - 1.0) <= MEAN_RATIO_TOLERANCE
    )
    return {
        "rows": len(rows),
        "within": within,
        "mean_ratio": mean,
        "min_ratio": min(ratios) if ratios else None,
        "max_ratio": max(ratios) if ratios else None,
        "holds": holds,
    }


def pooled(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per selector: the path criterion and the flight figures of its rows."""
    out: dict[str, dict[str, Any]] = {}
    for name in dict.fromkeys(r.get("selector_requested", r.get("selector")) for r in rows):
        mine = [r for r in rows if r.get("selector_requested", r.get("selector")) == name]
        flown = [float(r.get("exploration_path_m") or 0.0) for r in mine]
        env = [float(r["env_path_m"]) for r in mine if r.get("env_path_m")]
        fig = path_criterion(mine)
        fig.update(
            selector=name,
            rows_pass=sum(not verdict(r, path=False) for r in mine),
            flown_mean_m=statistics.fmean(flown) if flown else None,
            env_mean_m=statistics.fmean(env) if env else None,
            coverage_min=min((r.get("coverage") or 0.0) for r in mine),
            collisions=sum(int(r.get("collisions") or 0) for r in mine),
            decisions_mean=statistics.fmean(int(r.get("decisions") or 0) for r in mine),
        )
        out[str(name)] = fig
    return out


def format_pooled(figures: dict[str, dict[str, Any]]) -> list[str]:
    """The pooled lines: one per selector, then policy over Nearest when both flew."""
    lines = []
    for name, f in figures.items():
        mean = _fmt(f["mean_ratio"], ".3f")
        span = f"{_fmt(f['min_ratio'], '.2f')}-{_fmt(f['max_ratio'], '.2f')}"
        lines.append(
            f"{name}: rows pass {f['rows_pass']}/{f['rows']}; path within "
            f"{PATH_TOLERANCE:.0%} {f['within']}/{f['rows']} (need {ROWS_WITHIN_MIN:.0%}), "
            f"mean ratio {mean} ({span}; need 1 +- {MEAN_RATIO_TOLERANCE:.2f}): "
            f"criterion {'holds' if f['holds'] else 'FAILS'}; flown mean "
            f"{_fmt(f['flown_mean_m'], '.2f')} m, env mean {_fmt(f['env_mean_m'], '.2f')} m, "
            f"coverage >= {f['coverage_min']:.1%}, collisions {f['collisions']}, "
            f"decisions {f['decisions_mean']:.1f}"
        )
    pol, near = figures.get("policy"), figures.get("nearest")
    if pol and near and pol["flown_mean_m"] and near["flown_mean_m"]:
        flown = pol["flown_mean_m"] / near["flown_mean_m"]
        env = (pol["env_mean_m"] or 0.0) / (near["env_mean_m"] or float("inf"))
        lines.append(f"policy / nearest: flown {flown:.3f}, env {env:.3f}")
    return lines


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument(
        "--profile",
        default="default",
        choices=("paper", "default", "arena"),
        help="profile of the worlds, the env and the mission (default: %(default)s)",
    )
    p.add_argument(
        "--density",
        default="medium",
        choices=("low", "medium", "high"),
        help="pole density of the worlds (default: %(default)s)",
    )
    p.add_argument(
        "--seeds", default="0-9", help="world seeds, 0-9 or 1,4,7 (default: %(default)s)"
    )
    p.add_argument(
        "--links",
        nargs="+",
        default=["mavlink", "crazyflie"],
        help="links to fly (default: mavlink crazyflie)",
    )
    p.add_argument(
        "--vehicle",
        default="crazyflie",
        help="emulated airframe on both links: crazyflie (the policy's size), "
        "generic (a 0.30 m quad), '' = each link's default",
    )
    p.add_argument(
        "--selectors",
        "--selector",
        nargs="+",
        default=["policy"],
        help="selectors to fly, each judged on its own (default: policy)",
    )
    p.add_argument("--flight-yaw", default="", help="path, keep or sweep ('' = the profile's)")
    p.add_argument(
        "--model",
        type=Path,
        default=None,
        help="ONNX model of the policy (default: the profile's shipped model)",
    )
    p.add_argument(
        "--speedup",
        type=float,
        default=10.0,
        help="emulator speed-up over real time (default: %(default)s)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=150.0,
        help="wall-clock limit of one mission, s (default: %(default)s)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/acceptance"),
        help="run folder (default: %(default)s)",
    )
    p.add_argument(
        "--compare",
        choices=("profile", "vehicle"),
        default="profile",
        help="the env path of the verdict: profile or airframe planner",
    )
    p.add_argument(
        "--env-draws",
        type=int,
        default=8,
        help="lidar-noise streams of the env path (median); 1: one episode",
    )
    p.add_argument("--env-cache", default="runs/env_reference_cache.json",
                   help="file of env paths already computed ('' = none)")  # fmt: skip
    p.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="one Ray task per mission and per env episode: 'local', 'auto' or the head's "
        "HOST:PORT (training.cluster); missions then run side by side, so their wall time "
        "grows where they share cores (default: none, one mission after the other)",
    )
    return p


HEADER = (f"{'selector':<9}{'link':<10}{'seed':>5}  {'landed':<7}{'reason':<18}{'cover':>7}"
          f"{'coll':>5}{'total m':>8}{'expl m':>8}{'env m':>8}{'env range':>14}{'ratio':>7}"
          f"{'veh m':>8}{'ratio':>7}{'dec':>5}{'wall s':>8}  verdict")  # fmt: skip


def _print_row(row: dict[str, Any], env: dict[str, Any]) -> None:
    flown = row.get("exploration_path_m") or row.get("path_length_m")
    ratio = _fmt(row["profile_path_ratio"], ".2f")
    veh_ratio = _fmt(row["vehicle_path_ratio"], ".2f")
    env_txt, veh_txt = _fmt(row["env_path_m"], ".1f"), _fmt(row["vehicle_env_path_m"], ".1f")
    spread = "-" if env["min"] is None else f"{env['min']:.1f}-{env['max']:.1f}"
    reason = str(row.get("termination_reason"))[:17]
    fails = verdict(row, path=False)
    result = "PASS" if not fails else "; ".join(fails)
    if not path_ok(row.get("path_ratio")):
        result += " (path outside 15 %)"
    print(f"{row['selector_requested']:<9}{row['link']:<10}{row['seed']:>5}  "
          f"{bool(row.get('landed'))!s:<7}{reason:<18}"
          f"{(row.get('coverage') or 0):>7.1%}{row.get('collisions')!s:>5}"
          f"{(row.get('path_length_m') or 0):>8.1f}{(flown or 0):>8.1f}"
          f"{env_txt:>8}{spread:>14}{ratio:>7}{veh_txt:>8}{veh_ratio:>7}"
          f"{row.get('decisions') or 0:>5}{(row.get('wall_time_s') or 0):>8.1f}  {result}",
          flush=True)  # fmt: skip


def _fill_ratios(
    row: dict[str, Any], env: dict[str, Any], veh: dict[str, Any], compare: str
) -> None:
    """Put the env references and the flown / env ratios into a mission's row."""
    env_m, veh_m, draw0 = env["median"], veh["median"], env["draw0"]
    row["env_path_m"] = env_m
    row["env_paths_m"] = env["paths"]
    row["env_draw0_path_m"] = draw0
    row["vehicle_env_path_m"] = veh_m
    row["vehicle_env_paths_m"] = veh["paths"]
    # The env's episode ends at its last goal: compare the path flown until the mission
    # decided exploration was over (the way home is not in the env's path).
    flown = row.get("exploration_path_m") or row.get("path_length_m")
    row["profile_path_ratio"] = flown / env_m if flown and env_m else None
    row["vehicle_path_ratio"] = flown / veh_m if flown and veh_m else None
    row["draw0_path_ratio"] = flown / draw0 if flown and draw0 else None
    row["path_ratio"] = row[f"{compare}_path_ratio"]


def default_model(profile: str) -> Path:
    """The shipped model a profile's missions fly (``flightstack.app.sitl``'s choice)."""
    from flightstack.mission.config import shipped_model

    return shipped_model(profile)


def main() -> int:
    """Run the table; 0 only when every row passes and each selector's criterion holds."""
    args = _parser().parse_args()
    if args.env_draws < 1:
        _parser().error("--env-draws must be >= 1")
    if args.model is None:
        args.model = default_model(args.profile)
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"profile {args.profile}, density {args.density}, model {args.model}")
    print(HEADER)
    from flightstack.app.sitl import SitlOptions, planner_radius_m

    root = Path(__file__).resolve().parent.parent
    world = (args.profile, args.density)
    cache = EnvCache(Path(args.env_cache) if args.env_cache else None,
                     env_code_digest(root), args.model, *world)  # fmt: skip
    refs: dict[tuple[str, int, float | None], dict[str, Any]] = {}

    def ref(selector: str, seed: int, radius: float | None) -> dict[str, Any]:
        if (selector, seed, radius) not in refs:
            refs[selector, seed, radius] = env_reference(
                seed, selector, args.model, args.env_draws, radius, cache, world
            )
        return refs[selector, seed, radius]

    radii = {link: planner_radius_m(args.profile, SitlOptions(
        link=link, vehicle=args.vehicle or None).airframe) for link in args.links}  # fmt: skip
    missions = run_on_ray(args, radii, cache) if args.ray else {}
    rows = []
    for selector in args.selectors:
        for seed in parse_seeds(args.seeds):
            for link in args.links:
                radius = radii[link]
                if args.ray:
                    row = missions[selector, link, seed]
                else:
                    row = run_one(link, seed, args, selector)
                row.update(link=link, seed=seed, selector_requested=selector)
                row["vehicle_planner_radius_m"] = radius
                env = ref(selector, seed, None)
                _fill_ratios(row, env, ref(selector, seed, radius), args.compare)
                row["pass"] = not verdict(row, path=False)
                rows.append(row)
                _print_row(row, env)
    if cache.path is not None:
        print(f"env episodes from the cache {cache.path}: {cache.hits}")
    within, total = env_self_agreement(rows)
    print(f"the env's own draws within {PATH_TOLERANCE:.0%} of their median: {within}/{total}")
    figures = pooled(rows)
    for line in format_pooled(figures):
        print(line)
    (args.out / "acceptance.json").write_text(json.dumps(rows, indent=2, default=str) + "\n")
    (args.out / "pooled.json").write_text(json.dumps(figures, indent=2) + "\n")
    ok = all(r["pass"] for r in rows) and all(f["holds"] for f in figures.values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
