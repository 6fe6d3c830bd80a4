"""The evaluator's tasks: one selector on one seeded episode, and the worker that runs it.

These live in their own importable module (not in ``training.evaluate``, which runs as
``__main__`` under ``python -m``) so that a process-pool or Ray worker finds the task
function, its cached env and the task and outcome classes by name: a function pickled from
``__main__`` cannot be found on a Ray worker (``Can't get attribute '_env' on <module
'__main__'>``).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from flightstack.core.profiles import DENSITIES
from flightstack.exploration.observation import DEFAULT_VIEWS
from flightstack.exploration.selectors import DetourRule
from flightstack.policy.registry import make_selector
from training.env import FrontierSelectionEnv
from training.eval_stats import EpisodeRow
from training.omniscient_runner import run_omniscient
from training.profiles import EnvConfig

_EVAL_START, _EVAL_SIZE = 0, 100_000
_STRIDE: Final[int] = 7_919  # a prime coprime to _EVAL_SIZE: episodes of a density never collide


def episode_seed(base_seed: int, density: str, episode: int) -> int:
    """The world seed of episode ``episode`` of ``density``: same for every method."""
    offset = int(np.random.SeedSequence([base_seed, DENSITIES.index(density)]).generate_state(1)[0])
    return _EVAL_START + (offset + episode * _STRIDE) % _EVAL_SIZE


@dataclass(frozen=True)
class EvalTask:
    """One method on one seeded episode."""

    method: str
    density: str
    episode: int
    seed: int
    profile: str
    max_steps: int | None = None
    model_path: str | None = None
    policy_views: int = DEFAULT_VIEWS
    record_trajectory: bool = False
    arena_side_m: float | None = None


@dataclass(frozen=True)
class EpisodeOutcome:
    """The result of one task: its CSV row, coverage curve and (maybe) its trajectory."""

    row: EpisodeRow
    curve: tuple[list[float], list[float]]
    trajectory: list[tuple[float, float]] | None = None
    world: dict[str, Any] | None = None


@functools.lru_cache(maxsize=4)
def _env(
    profile: str, max_steps: int | None, arena_side_m: float | None = None
) -> FrontierSelectionEnv:
    """The cached env of a profile; ``arena_side_m`` rescales its forest at equal density."""
    config = None
    if arena_side_m is not None:
        base = EnvConfig.for_profile(profile)
        config = dataclasses.replace(base, world=base.world.scaled(arena_side_m))
    return FrontierSelectionEnv(profile=profile, max_steps=max_steps, config=config)


def run_episode(env: FrontierSelectionEnv, task: EvalTask) -> EpisodeOutcome:
    """Run ``task.method`` for one episode on ``env`` (reset with ``task.seed``)."""
    kwargs: dict[str, Any] = {}
    if task.method == "policy":
        # The paper's method is the plain argmax; the other profiles defer long detours as
        # the flight does.
        detour = DetourRule.for_profile(task.profile)
        kwargs = {"model_path": task.model_path, "views": task.policy_views, "detour": detour}
    rng = np.random.default_rng([task.seed, 2])
    start = time.perf_counter()
    env.reset(seed=task.seed, options={"density": task.density})
    if task.method == "omniscient":
        terminated, truncated = run_omniscient(env, rng)
    else:
        selector = make_selector(task.method, **kwargs)
        terminated, truncated = not env.has_reachable_frontier, False
        while not (terminated or truncated):
            _, _, terminated, truncated, _ = env.run_selector(selector, rng)
    ep = env.episode
    row = EpisodeRow(
        method=task.method,
        density=task.density,
        episode=task.episode,
        seed=task.seed,
        n_poles=ep.world.n_poles,
        path_length_m=ep.path_m,
        steps=ep.steps,
        failed_steps=ep.failed_steps,
        known_fraction=ep.coverage[-1][1],
        terminated=terminated,
        truncated=truncated,
        wall_s=time.perf_counter() - start,
    )
    curve = ([c[0] for c in ep.coverage], [c[1] for c in ep.coverage])
    if not task.record_trajectory:
        return EpisodeOutcome(row, curve)
    world = {
        "poles": ep.world.poles_xy.tolist(),
        "pole_radius_m": ep.world.pole_radius_m,
        "arena_side_m": ep.world.arena_side_m,
        "start": [ep.world.start.x, ep.world.start.y],
    }
    return EpisodeOutcome(row, curve, list(ep.trajectory), world)


def run_task(task: EvalTask) -> EpisodeOutcome:
    """Worker entry point: one task on this process's cached env."""
    return run_episode(_env(task.profile, task.max_steps, task.arena_side_m), task)


def make_tasks(
    methods: Sequence[str],
    densities: Sequence[str],
    episodes: int,
    base_seed: int,
    profile: str,
    **extra: Any,
) -> list[EvalTask]:
    """Every (density, episode, method) task, episode-major so partial runs stay paired."""
    return [
        EvalTask(m, d, k, episode_seed(base_seed, d, k), profile, record_trajectory=k == 0, **extra)
        for d in densities
        for k in range(episodes)
        for m in methods
    ]
