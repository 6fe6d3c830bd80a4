r"""Rollout distillation: one step of policy improvement on top of PPO, learned back into the net.

PPO's fine-tunes stopped improving the shipped policy (their checkpoints stay within about
1.5 m of each other on 100 validation worlds, ``models/MODEL_CARD.md``). This module adds an
expert-iteration step, in two commands:

``collect``: a *rollout teacher* plays training worlds. At every decision it takes the
policy's ``k`` most likely frontiers, and for each one copies the env, steps to it and
finishes the episode greedily with the same policy; it then goes to the candidate whose
episode ended with the shortest total path. The env is deterministic once seeded (its sensor
noise generator is copied with it), so each candidate's figure is exactly the episode it would
lead to, and the teacher is never worse than the greedy policy on the same world. The
teacher sees the true world through its rollouts, so it is a *training-time* expert only:
the flight runtime never runs it. Each decision is recorded: the observation, the valid
mask, the candidates and their episode path lengths (one ``.npz`` per episode).
With ``--sampled-worlds M`` the rollouts run instead in M worlds drawn at each decision to
agree with the map (``sample_consistent_world``), so the teacher knows no more than the
policy could; its cost estimates are then noisy, and it needs many worlds (model card).

``fit``: fine-tune the actor of the starting checkpoint on those records with a soft
cross-entropy: the target spreads over the candidates as ``softmax(-(cost - min) / tau)``
(``tau`` in metres; equal outcomes share the weight, a 1 m worse one gets ``e^-1/tau`` of
it) and gives nothing to the other valid frontiers. Validation on fixed validation worlds
(``training.seeds.VALIDATION``) after every epoch keeps the best checkpoint as ``best.zip``
with a ``run_config.json``, so ``training.export`` exports it as it does a PPO run.

Seeds: ``collect`` takes its worlds from ``training.seeds.TRAINING``; validation and the
final evaluation seeds never overlap it.

Measured (``models/MODEL_CARD.md``, "Fine-tuning"): on 538 training worlds the true-world
teacher flew 0.871x the greedy policy's path, but the fitted actor learned almost none of
its deviations (validation within 1 m of the starting model), so it is not behind the
shipped model.

    python -m training.distill collect --model models/frontier_policy.onnx \
        --first-seed 1500000 --episodes 800 --workers 2 --out runs/distill_data
    python -m training.distill fit --data runs/distill_data \
        --init-from checkpoints/shipped/weights_fp16.pt --out runs/distill
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import multiprocessing
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from flightstack.core.errors import ConfigError, PolicyError
from flightstack.core.profiles import PROFILES
from flightstack.core.types import GridSpec
from flightstack.exploration.observation import ObservationSpec
from flightstack.mapping import CellState
from sim_hil.world import World, WorldProfile
from training.seeds import TRAINING, validation_seeds

FloatArray = npt.NDArray[np.float64]

#: Safety cap on decisions in one episode or rollout (the env ends far earlier, ~40).
MAX_DECISIONS = 300


def say(message: str) -> None:
    """CLI output (this module's ``main`` is a command-line entry point)."""
    print(message, flush=True)  # noqa: T201


# ----------------------------------------------------------------------------- teacher


class OnnxScorer:
    """The exported policy's masked logits for one env observation (the flight runtime's loader).

    Args:
        model_path: An ONNX file written by ``training.export``.
        obs_spec: The env's observation spec; the model must have been trained for it.

    Raises:
        PolicyError: Missing or damaged file, or not a frontier-policy model.
        PolicySpecMismatch: The model was trained for another observation spec.
    """

    def __init__(self, model_path: Path, obs_spec: ObservationSpec | None = None) -> None:
        from flightstack.policy import OnnxPolicyModel  # onnxruntime: only the teacher needs it

        self._model = OnnxPolicyModel(model_path, threads=1)
        self._model.check_spec(obs_spec if obs_spec is not None else ObservationSpec())

    def logits(self, obs: dict[str, Any], mask: npt.NDArray[np.bool_]) -> FloatArray:
        """(K,) float64 logits, ``-inf`` where ``mask`` is False."""
        valid = mask.astype(bool)
        out, _value = self._model.run(obs["map"][None], obs["frontiers"][None], valid[None])
        logits = np.asarray(out[0], dtype=np.float64)
        logits[~valid] = -np.inf
        return logits


def candidates(logits: FloatArray, k: int) -> list[int]:
    """The ``k`` valid slots with the highest logits, best first."""
    order = np.argsort(-logits, kind="stable")
    return [int(a) for a in order if np.isfinite(logits[a])][:k]


def finish_greedy(env: Any, obs: dict[str, Any], scorer: OnnxScorer) -> float:
    """Play ``env`` to its end with the greedy policy; the episode's total path, m."""
    masks = env.get_wrapper_attr("action_masks")
    info: dict[str, Any] = {}
    for _ in range(MAX_DECISIONS):
        obs, _r, terminated, truncated, info = env.step(int(np.argmax(scorer.logits(obs, masks()))))
        if terminated or truncated:
            break
    return float(info.get("total_path_m", math.inf))


def candidate_costs(
    env: Any, slots: Sequence[int], scorer: OnnxScorer, worlds: Sequence[World] | None = None
) -> list[float]:
    """For each slot: the total path of the episode that goes there, then plays greedily, m.

    Args:
        env: The env at the decision (copied, never stepped).
        slots: Candidate slots.
        scorer: The greedy policy of the rollouts.
        worlds: None: roll out in the env's own (true) world. Else the rollouts of every
            candidate run in each of these worlds and its cost is their mean (the same
            worlds for every candidate, so the comparison is paired).
    """
    costs = []
    for slot in slots:
        runs = []
        for world in worlds if worlds is not None else [None]:
            branch = copy.deepcopy(env)  # world, map, pose and the sensor-noise generator
            if world is not None:
                ep = branch.unwrapped.episode
                ep.world, ep.true_occupied = world, None
            obs, _r, terminated, truncated, info = branch.step(slot)
            done = terminated or truncated
            runs.append(float(info["total_path_m"]) if done else finish_greedy(branch, obs, scorer))
        costs.append(float(np.mean(runs)))
    return costs


def sample_consistent_world(
    world: World, states: npt.NDArray[np.int8], spec: GridSpec, profile: WorldProfile,
    rng: np.random.Generator,
) -> World:  # fmt: skip
    """A forest that agrees with the map: the seen poles kept, the unseen ones redrawn.

    A pole counts as seen when a known occupied cell lies within its radius plus 1.5 cells of
    its centre. The others are replaced by as many poles drawn uniformly where the map allows
    one: the centre on an unknown cell, the disc clear of every known free cell, inside the
    profile's edge margin and at least its spacing from every other pole (rejection
    sampling; a pole that finds no place after ``profile.max_attempts`` tries is dropped).

    Args:
        world: The true world (its pole count, radius and start are kept).
        states: (rows, cols) int8 ``CellState`` map of the episode.
        spec: The map's geometry.
        profile: The world generator's profile (edge margin, spacing).
        rng: The draw's generator.

    Returns:
        The sampled world.
    """
    from scipy import ndimage

    res, radius = spec.resolution_m, world.pole_radius_m
    occupied = states == CellState.OCCUPIED
    free = states == CellState.FREE
    poles = world.poles_xy
    rows, cols = spec.world_to_cell(poles[:, 0], poles[:, 1])
    rows = np.clip(rows, 0, spec.rows - 1)
    cols = np.clip(cols, 0, spec.cols - 1)
    to_occupied = ndimage.distance_transform_edt(~occupied) * res
    seen = to_occupied[rows, cols] <= radius + 1.5 * res
    kept = [tuple(p) for p in poles[seen]]
    to_free = ndimage.distance_transform_edt(~free) * res
    allowed = (states == CellState.UNKNOWN) & (to_free > radius)
    limit = world.half_side_m - profile.pole_edge_margin_m
    spacing_sq = profile.min_pole_spacing_m**2
    placed = list(kept)
    for _ in range(int((~seen).sum())):
        for _attempt in range(profile.max_attempts):
            x, y = rng.uniform(-limit, limit, size=2)
            r, c = spec.world_to_cell(x, y)
            if not (0 <= int(r) < spec.rows and 0 <= int(c) < spec.cols and allowed[r, c]):
                continue
            if spacing_sq > 0 and any(
                (x - px) ** 2 + (y - py) ** 2 < spacing_sq for px, py in placed
            ):
                continue
            placed.append((float(x), float(y)))
            break
    xy = np.asarray(placed, dtype=np.float64).reshape(-1, 2)
    return dataclasses.replace(world, poles_xy=xy, seed=None)


@dataclass(frozen=True)
class EpisodeRecord:
    """One teacher episode.

    Attributes:
        seed: The env seed.
        maps, frontiers, masks: The observations at each decision (N, C, S, S) uint8,
            (N, K, F) float32, (N, K) bool.
        candidates: (N, k) int64 slots tried, best-logit first, -1 padding.
        costs: (N, k) float64 total episode path of each candidate, m (NaN padding).
        actions: (N,) int64 the slot the teacher took (the cheapest candidate).
        greedy_path_m: The greedy policy's path on this world (the first decision's first
            candidate), m.
        teacher_path_m: The teacher's path, m.
    """

    seed: int
    maps: npt.NDArray[np.uint8]
    frontiers: npt.NDArray[np.float32]
    masks: npt.NDArray[np.bool_]
    candidates: npt.NDArray[np.int64]
    costs: FloatArray
    actions: npt.NDArray[np.int64]
    greedy_path_m: float
    teacher_path_m: float

    def save(self, directory: Path) -> Path:
        """Write ``ep_<seed>.npz`` (compressed) in ``directory``."""
        path = directory / f"ep_{self.seed}.npz"
        tmp = directory / f"ep_{self.seed}.partial.npz"
        np.savez_compressed(
            tmp, map=self.maps, frontiers=self.frontiers, mask=self.masks,
            cand=self.candidates, cost=self.costs, action=self.actions,
            greedy_path=self.greedy_path_m, teacher_path=self.teacher_path_m,
        )  # fmt: skip
        os.replace(tmp, path)
        return path


def teacher_episode(
    env: Any, seed: int, scorer: OnnxScorer, k: int, sampled_worlds: int = 0
) -> EpisodeRecord:
    """Play world ``seed`` with the rollout teacher (see the module docstring).

    Args:
        env: A ``FrontierSelectionEnv`` (reset here).
        seed: The world seed.
        scorer: The policy (candidates and greedy rollouts).
        k: Candidates per decision.
        sampled_worlds: 0: roll out in the true world. M > 0: in M worlds drawn at each
            decision to agree with the map (``sample_consistent_world``), so the teacher knows
            no more than the map shows; their generator derives from ``seed``.
    """
    obs, _info = env.reset(seed=seed)
    masks = env.get_wrapper_attr("action_masks")
    rows: dict[str, list[Any]] = {n: [] for n in ("map", "fr", "mask", "cand", "cost", "act")}
    # In the true world the first candidate's rollout is the greedy episode itself (the
    # policy's own first choice, then greedy, on a copy with the same noise generator); in
    # sampled worlds it is not, so the greedy episode is played on its own.
    greedy = finish_greedy(copy.deepcopy(env), obs, scorer) if sampled_worlds > 0 else math.nan
    inner = env.unwrapped
    rng = np.random.default_rng([seed, 7])
    info: dict[str, Any] = {}
    for step in range(MAX_DECISIONS):
        mask = masks()
        slots = candidates(scorer.logits(obs, mask), k)
        worlds = None
        if sampled_worlds > 0:
            ep = inner.episode
            worlds = [
                sample_consistent_world(
                    ep.world, ep.grid.states(), ep.grid.spec, inner.config.world, rng
                )
                for _ in range(sampled_worlds)
            ]
        costs = candidate_costs(env, slots, scorer, worlds)
        if step == 0 and worlds is None:
            greedy = costs[0]
        best = slots[int(np.argmin(costs))]
        pad = k - len(slots)
        for name, value in (("map", obs["map"]), ("fr", obs["frontiers"]), ("mask", mask),
                            ("cand", slots + [-1] * pad), ("cost", costs + [math.nan] * pad),
                            ("act", best)):  # fmt: skip
            rows[name].append(value)
        obs, _r, terminated, truncated, info = env.step(best)
        if terminated or truncated:
            break
    return EpisodeRecord(
        seed=seed,
        maps=np.stack(rows["map"]).astype(np.uint8),
        frontiers=np.stack(rows["fr"]).astype(np.float32),
        masks=np.stack(rows["mask"]).astype(bool),
        candidates=np.asarray(rows["cand"], dtype=np.int64),
        costs=np.asarray(rows["cost"], dtype=np.float64),
        actions=np.asarray(rows["act"], dtype=np.int64),
        greedy_path_m=float(greedy),
        teacher_path_m=float(info.get("total_path_m", math.nan)),
    )


_WORKER: dict[str, Any] = {}


def _worker_init(model_path: str, profile: str, density: str) -> None:
    from training.train import make_env, obs_spec_of

    env = make_env("real", profile, density)
    _WORKER["env"] = env
    _WORKER["scorer"] = OnnxScorer(Path(model_path), obs_spec_of(env))


def _worker_episode(job: tuple[int, int, int, str]) -> tuple[int, float, float, int]:
    seed, k, sampled, out = job
    rec = teacher_episode(_WORKER["env"], seed, _WORKER["scorer"], k, sampled)
    rec.save(Path(out))
    return seed, rec.greedy_path_m, rec.teacher_path_m, int(rec.actions.shape[0])


def collect(
    model: Path, first_seed: int, episodes: int, out: Path, k: int = 4, workers: int = 2,
    profile: str = "default", density: str = "mixed", sampled_worlds: int = 0,
) -> dict[str, Any]:  # fmt: skip
    """Record ``episodes`` teacher episodes on training worlds ``first_seed``.. into ``out``.

    Episodes already in ``out`` are skipped, so an interrupted collection resumes.

    Raises:
        ConfigError: Seeds outside ``training.seeds.TRAINING`` or a bad ``k``/count.
    """
    last = first_seed + episodes - 1
    if episodes < 1 or first_seed not in TRAINING or last not in TRAINING:
        raise ConfigError(f"collect seeds {first_seed}..{last} must lie in {TRAINING}")
    if k < 1:
        raise ConfigError(f"--k must be >= 1, got {k}")
    from training.train import make_env, obs_spec_of

    # Load the model here first: a bad file must fail once, clearly, not in every worker.
    OnnxScorer(model, obs_spec_of(make_env("real", profile, density)))
    out.mkdir(parents=True, exist_ok=True)
    todo = [s for s in range(first_seed, last + 1) if not (out / f"ep_{s}.npz").exists()]
    start = time.perf_counter()
    greedy, teacher, decisions = [], [], 0
    ctx = multiprocessing.get_context("spawn")
    init = (str(model), profile, density)
    with ctx.Pool(workers, initializer=_worker_init, initargs=init) as pool:
        for i, (seed, g, t, n) in enumerate(
            pool.imap_unordered(_worker_episode, [(s, k, sampled_worlds, str(out)) for s in todo]),
            1,
        ):
            greedy.append(g)
            teacher.append(t)
            decisions += n
            say(
                f"[{i}/{len(todo)}] seed {seed}: greedy {g:.2f} m, teacher {t:.2f} m, {n} decisions"
            )
    summary = {
        "episodes": len(todo),
        "decisions": decisions,
        "mean_greedy_path_m": float(np.mean(greedy)) if greedy else None,
        "mean_teacher_path_m": float(np.mean(teacher)) if teacher else None,
        "wall_s": time.perf_counter() - start,
        "model": str(model), "k": k, "first_seed": first_seed, "profile": profile,
        "density": density, "sampled_worlds": sampled_worlds,
    }  # fmt: skip
    (out / "collect_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


# ----------------------------------------------------------------------------- targets


def soft_targets(
    cand: npt.NDArray[np.int64], cost: FloatArray, slots: int, tau_m: float
) -> npt.NDArray[np.float32]:
    """(N, slots) target distributions: ``softmax(-(cost - min) / tau)`` over the candidates.

    Args:
        cand: (N, k) candidate slots, -1 padding.
        cost: (N, k) their episode paths, m, NaN padding.
        slots: K, the observation's frontier slots.
        tau_m: Temperature, m (> 0).

    Raises:
        ConfigError: ``tau_m`` not positive, or a row with no candidate.
    """
    if not tau_m > 0:
        raise ConfigError(f"tau must be > 0 m, got {tau_m}")
    valid = cand >= 0
    if not valid.any(axis=1).all():
        raise ConfigError("a recorded decision has no candidate")
    c = np.where(valid, cost, np.inf)
    w = np.exp(-(c - c.min(axis=1, keepdims=True)) / tau_m)
    w /= w.sum(axis=1, keepdims=True)
    out = np.zeros((cand.shape[0], slots), dtype=np.float32)
    rows = np.repeat(np.arange(cand.shape[0])[:, None], cand.shape[1], axis=1)
    np.add.at(out, (rows[valid], cand[valid]), w[valid].astype(np.float32))
    return out


def cost_spread(cost: FloatArray) -> FloatArray:
    """(N,) worst minus best candidate path per decision, m (0 with a single candidate)."""
    finite = np.isfinite(cost)
    hi = np.where(finite, cost, -np.inf).max(axis=1)
    lo = np.where(finite, cost, np.inf).min(axis=1)
    return np.where(finite.any(axis=1), hi - lo, 0.0)


def sample_weights(spread: FloatArray, mode: str, cap: float = 10.0) -> FloatArray:
    """Per-decision loss weights: ``none`` all 1; ``spread`` the spread over its mean (<= cap).

    Weighting by the spread spends the fit on the decisions whose outcome depends on the
    choice (a decision whose candidates all lead to the same path teaches nothing).

    Raises:
        ConfigError: Unknown mode.
    """
    if mode == "none":
        return np.ones_like(spread)
    if mode != "spread":
        raise ConfigError(f"weighting must be 'none' or 'spread', got {mode!r}")
    mean = float(spread.mean()) if spread.size else 0.0
    if mean <= 0.0:
        return np.ones_like(spread)
    return np.minimum(spread / mean, cap)


@dataclass
class Dataset:
    """All recorded decisions, in memory (uint8 maps: ~200 kB a decision at 200x200).

    ``targets`` are the soft targets, ``actions`` the teacher's slots, ``overruled`` where
    the teacher left the policy's first choice, ``episode`` each decision's episode index,
    ``spread`` the worst minus the best candidate's path, m (how much the choice mattered).
    """

    maps: npt.NDArray[np.uint8]
    frontiers: npt.NDArray[np.float32]
    masks: npt.NDArray[np.bool_]
    targets: npt.NDArray[np.float32]
    actions: npt.NDArray[np.int64]
    overruled: npt.NDArray[np.bool_]
    episode: npt.NDArray[np.int64]
    spread: FloatArray
    episodes: int

    def __len__(self) -> int:
        return int(self.maps.shape[0])

    def take(self, rows: npt.NDArray[np.int64], episodes: int) -> Dataset:
        """The decisions ``rows`` (from ``episodes`` episodes)."""
        return Dataset(
            maps=self.maps[rows], frontiers=self.frontiers[rows], masks=self.masks[rows],
            targets=self.targets[rows], actions=self.actions[rows],
            overruled=self.overruled[rows], episode=self.episode[rows],
            spread=self.spread[rows], episodes=episodes,
        )  # fmt: skip


def load_dataset(directory: Path, tau_m: float, limit: int | None = None) -> Dataset:
    """Read every ``ep_*.npz`` of ``directory`` (sorted by seed; the first ``limit``).

    Raises:
        ConfigError: No episode there.
    """
    files = sorted(directory.glob("ep_*.npz"), key=lambda p: int(p.stem.split("_")[1]))
    files = [f for f in files if ".partial" not in f.name][:limit]
    if not files:
        raise ConfigError(f"no teacher episodes (ep_*.npz) in {directory}")
    names = ("map", "frontiers", "mask", "target", "action", "overruled", "episode", "spread")
    parts: dict[str, list[Any]] = {n: [] for n in names}
    for i, f in enumerate(files):
        with np.load(f) as z:
            slots = z["mask"].shape[1]
            parts["map"].append(z["map"])
            parts["frontiers"].append(z["frontiers"])
            parts["mask"].append(z["mask"])
            parts["target"].append(soft_targets(z["cand"], z["cost"], slots, tau_m))
            parts["action"].append(z["action"])
            # the teacher left the policy's own first choice (candidate 0)
            parts["overruled"].append(z["action"] != z["cand"][:, 0])
            parts["episode"].append(np.full(z["action"].shape[0], i))
            parts["spread"].append(cost_spread(z["cost"]))
    return Dataset(
        maps=np.concatenate(parts["map"]),
        frontiers=np.concatenate(parts["frontiers"]),
        masks=np.concatenate(parts["mask"]),
        targets=np.concatenate(parts["target"]),
        actions=np.concatenate(parts["action"]).astype(np.int64),
        overruled=np.concatenate(parts["overruled"]).astype(bool),
        episode=np.concatenate(parts["episode"]).astype(np.int64),
        spread=np.concatenate(parts["spread"]).astype(np.float64),
        episodes=len(files),
    )


def split_holdout(data: Dataset, holdout_episodes: int) -> tuple[Dataset, Dataset | None]:
    """(training part, held-out part): the last ``holdout_episodes`` episodes are held out.

    Raises:
        ConfigError: Holding out would leave nothing to train on.
    """
    if holdout_episodes <= 0:
        return data, None
    if holdout_episodes >= data.episodes:
        raise ConfigError(
            f"--holdout-episodes {holdout_episodes} leaves no training episode of {data.episodes}"
        )
    held = data.episode >= data.episodes - holdout_episodes
    train_rows, held_rows = np.nonzero(~held)[0], np.nonzero(held)[0]
    return (
        data.take(train_rows, data.episodes - holdout_episodes),
        data.take(held_rows, holdout_episodes),
    )


def agreement(policy: Any, data: Dataset, batch_size: int = 64) -> dict[str, float]:
    """How the policy's argmax and loss compare with the teacher on ``data``.

    Returns:
        ``loss`` (soft cross-entropy), ``agree`` (argmax = the teacher's action, fraction)
        and ``agree_overruled`` (the same on the decisions where the teacher did not take
        the policy's first choice; 0 for the policy the teacher played with).
    """
    import torch

    hits, losses = [], []
    with torch.no_grad():
        for i in range(0, len(data), batch_size):
            sl = slice(i, i + batch_size)
            logits, _ = policy.logits_and_value(
                torch.as_tensor(data.maps[sl]), torch.as_tensor(data.frontiers[sl]),
                torch.as_tensor(data.masks[sl]),
            )  # fmt: skip
            target = torch.as_tensor(data.targets[sl])
            losses.append(float(soft_cross_entropy(logits, target)) * logits.shape[0])
            hits.append(logits.argmax(dim=-1).numpy() == data.actions[sl])
    hit = np.concatenate(hits)
    over = data.overruled
    return {
        "loss": float(np.sum(losses) / len(data)),
        "agree": float(hit.mean()),
        "agree_overruled": float(hit[over].mean()) if over.any() else math.nan,
    }


# ----------------------------------------------------------------------------- fit


@dataclass(frozen=True)
class FitConfig:
    """One distillation fine-tune.

    Attributes:
        data: Directory of teacher episodes.
        out_dir: Run directory (``best.zip``, ``last.zip``, ``run_config.json``, logs).
        init_from: Starting weights (SB3 zip or fp16 ``.pt``).
        epochs: Passes over the data.
        batch_size: Decisions per gradient step.
        learning_rate: Adam learning rate, decayed by a cosine to 10 % over the run.
        tau_m: Soft-target temperature, m.
        weighting: Per-decision loss weights (``sample_weights``): ``none`` or ``spread``.
        eval_episodes: Validation worlds after each epoch (and before the first).
        seed: Shuffling and initialisation seed.
        threads: torch intra-op threads.
        limit_episodes: Use only the first N episodes of ``data`` (None: all).
        max_grad_norm: Gradient clipping, as PPO's.
        holdout_episodes: The last N episodes are not trained on; the teacher agreement is
            measured on them after every epoch.
        profile: The env profile of the model and of the validation worlds (the one the
            episodes were collected in).
    """

    data: Path
    out_dir: Path
    init_from: Path
    epochs: int = 3
    batch_size: int = 64
    learning_rate: float = 1e-4
    tau_m: float = 1.0
    weighting: str = "none"
    eval_episodes: int = 100
    seed: int = 0
    threads: int = dataclasses.field(default_factory=lambda: os.cpu_count() or 1)
    limit_episodes: int | None = None
    max_grad_norm: float = 0.5
    holdout_episodes: int = 0
    profile: str = "default"

    def to_json_dict(self) -> dict[str, Any]:
        """JSON-ready fields (paths as strings)."""
        return {
            k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(self).items()
        }


def _batches(n: int, size: int, rng: np.random.Generator) -> Iterator[npt.NDArray[np.int64]]:
    order = rng.permutation(n)
    for i in range(0, n, size):
        yield order[i : i + size]


def soft_cross_entropy(logits: Any, targets: Any, weights: Any = None) -> Any:
    """Mean over the batch of ``-w * sum(target * log_softmax(logits))`` (masked logits -inf).

    Slots with target 0 contribute nothing even where the logit is ``-inf``; ``weights``
    (B,) default to 1.
    """
    import torch

    logp = torch.log_softmax(logits, dim=-1)
    logp = torch.where(targets > 0, logp, torch.zeros_like(logp))
    per_sample = -(targets * logp).sum(dim=-1)
    if weights is not None:
        per_sample = per_sample * weights
    return per_sample.mean()


def _model_for(cfg: FitConfig) -> Any:
    """A MaskablePPO with the frontier policy (``cfg.profile``) and ``init_from`` loaded."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from training.config import TrainConfig
    from training.train import load_initial_weights, make_env, new_model, write_run_config

    tcfg = TrainConfig(out_dir=cfg.out_dir, n_envs=1, seed=cfg.seed, threads=cfg.threads,
                       init_from=cfg.init_from, total_steps=1, eval_every=0,
                       profile=cfg.profile)  # fmt: skip
    venv = DummyVecEnv([lambda: make_env("real", tcfg.profile, tcfg.density)])
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    import torch

    model = new_model(tcfg, venv, torch.device("cpu"))
    load_initial_weights(model, cfg.init_from)
    model.num_timesteps = _steps_behind(cfg.init_from, model)
    write_run_config(tcfg, model)
    return model


def _steps_behind(init_from: Path, model: Any) -> int:
    """PPO env steps behind the starting weights.

    A zip's own count, else the count in the ``meta.json`` or ``last_meta.json`` beside fp16
    weights (the model's own, 0, when there is none).
    """
    if init_from.suffix != ".pt":
        from stable_baselines3.common.save_util import load_from_zip_file

        data, _, _ = load_from_zip_file(init_from, device="cpu", load_data=True)
        return int((data or {}).get("num_timesteps", 0))
    from training import callbacks as cb

    for name in ("meta.json", cb.LAST_META):
        meta = init_from.parent / name
        if meta.is_file():
            return int(json.loads(meta.read_text()).get("num_timesteps", 0))
    return int(model.num_timesteps)


def fit(cfg: FitConfig) -> dict[str, Any]:
    """Fine-tune the actor on the teacher's records; keep the best validated checkpoint.

    Returns:
        The run summary (also written as ``summary.json``).
    """
    import torch

    from training import callbacks as cb

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    data, held = split_holdout(load_dataset(cfg.data, cfg.tau_m, cfg.limit_episodes),
                               cfg.holdout_episodes)  # fmt: skip
    extra = "" if held is None else f", {len(held)} held out ({held.episodes} episodes)"
    say(f"{len(data)} decisions from {data.episodes} teacher episodes{extra}")
    model = _model_for(cfg)
    base_steps = int(model.num_timesteps)
    policy = model.policy
    params = [p for p in policy.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=cfg.learning_rate, eps=1e-5)
    total = cfg.epochs * math.ceil(len(data) / cfg.batch_size)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda i: 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(i, total) / total))
    )
    rng = np.random.default_rng(cfg.seed)
    weights = sample_weights(data.spread, cfg.weighting).astype(np.float32)
    history: list[dict[str, Any]] = []
    start = time.perf_counter()
    from training.train import make_env

    validation_env = make_env("real", cfg.profile, "mixed")  # one env, reset per seed
    seeds = validation_seeds(cfg.eval_episodes)

    def validate(epoch: int, loss: float | None) -> float:
        policy.set_training_mode(False)
        s = cb.evaluate(model, lambda _s: validation_env, seeds)
        row: dict[str, Any] = {"epoch": epoch, "train_loss": loss, "mean_path_m": s.mean_path_m,
               "wall_s": time.perf_counter() - start}  # fmt: skip
        if held is not None:
            row["holdout"] = agreement(policy, held)
        history.append(row)
        say(json.dumps(row))
        return float(s.mean_path_m if s.mean_path_m is not None else math.inf)

    best = validate(0, None)
    best_epoch = 0
    model.save(cfg.out_dir / cb.BEST_ZIP)
    for epoch in range(1, cfg.epochs + 1):
        policy.set_training_mode(True)
        losses = []
        for idx in _batches(len(data), cfg.batch_size, rng):
            grid = torch.as_tensor(data.maps[idx])
            fr = torch.as_tensor(data.frontiers[idx])
            mask = torch.as_tensor(data.masks[idx])
            target = torch.as_tensor(data.targets[idx])
            logits, _value = policy.logits_and_value(grid, fr, mask)
            loss = soft_cross_entropy(logits, target, torch.as_tensor(weights[idx]))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            optimizer.step()
            schedule.step()
            losses.append(float(loss.detach()))
        path = validate(epoch, float(np.mean(losses)))
        model.save(cfg.out_dir / cb.LAST_ZIP)
        if path < best:
            best, best_epoch = path, epoch
            model.save(cfg.out_dir / cb.BEST_ZIP)
    summary = {
        "config": cfg.to_json_dict(), "decisions": len(data), "episodes": data.episodes,
        "base_num_timesteps": base_steps, "history": history, "best_epoch": best_epoch,
        "best_mean_path_m": best, "wall_s": time.perf_counter() - start,
    }  # fmt: skip
    cb.write_json_atomic(cfg.out_dir / "summary.json", summary)
    best_eval = {"mean_path_m": best, "episodes": cfg.eval_episodes, "epoch": best_epoch,
                 "num_timesteps": base_steps, "distilled_from": str(cfg.data)}  # fmt: skip
    cb.write_json_atomic(cfg.out_dir / cb.BEST_EVAL, best_eval)
    _note_distill(cfg, data)
    return summary


def _note_distill(cfg: FitConfig, data: Dataset) -> None:
    """Add the distillation's settings to ``run_config.json`` (they go into the ONNX metadata)."""
    path = cfg.out_dir / "run_config.json"
    record = json.loads(path.read_text())
    collected = cfg.data / "collect_summary.json"
    record["train"]["distill"] = {
        **cfg.to_json_dict(),
        "decisions": len(data),
        "episodes": data.episodes,
        "collect": json.loads(collected.read_text()) if collected.is_file() else None,
    }
    path.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")


# ----------------------------------------------------------------------------- CLI


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m training.distill", description=__doc__.split("\n")[0]
    )
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect", help="record rollout-teacher episodes on training worlds")
    c.add_argument(
        "--model",
        type=Path,
        default=Path("models/frontier_policy.onnx"),
        help="ONNX policy the teacher rolls out (default: %(default)s)",
    )
    c.add_argument(
        "--first-seed",
        type=int,
        default=1_500_000,
        help="first training-world seed (default: %(default)s)",
    )
    c.add_argument(
        "--episodes",
        type=int,
        default=800,
        help="episodes (worlds) to record (default: %(default)s)",
    )
    c.add_argument(
        "--k", type=int, default=4, help="candidates tried per decision (default: %(default)s)"
    )
    c.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="worker processes (default: %(default)s)",
    )
    worlds_help = (
        "0: roll out in the true world; M: in M worlds that agree with the map "
        "(default: %(default)s)"
    )
    c.add_argument("--sampled-worlds", type=int, default=0, help=worlds_help)
    c.add_argument(
        "--profile",
        choices=PROFILES,
        default="default",
        help="env profile of the worlds (default: %(default)s)",
    )
    c.add_argument(
        "--out", type=Path, required=True, help="output directory (one .npz per episode)"
    )
    f = sub.add_parser("fit", help="fine-tune the actor on recorded teacher episodes")
    f.add_argument("--data", type=Path, required=True, help="directory that collect wrote")
    f.add_argument(
        "--init-from", type=Path, required=True, help="starting weights (SB3 .zip or fp16 .pt)"
    )
    f.add_argument(
        "--out", type=Path, required=True, help="run directory (best.zip, last.zip, logs)"
    )
    f.add_argument(
        "--epochs", type=int, default=3, help="passes over the data (default: %(default)s)"
    )
    f.add_argument(
        "--batch-size",
        type=int,
        default=64,
        help="decisions per gradient step (default: %(default)s)",
    )
    f.add_argument(
        "--lr",
        type=float,
        default=1e-4,
        help="Adam learning rate, cosine-decayed to 10 %% (default: %(default)s)",
    )
    f.add_argument(
        "--tau", type=float, default=1.0, help="soft-target temperature, m (default: %(default)s)"
    )
    f.add_argument(
        "--weighting",
        choices=("none", "spread"),
        default="none",
        help="per-decision loss weights (default: %(default)s)",
    )
    f.add_argument(
        "--eval-episodes",
        type=int,
        default=100,
        help="validation worlds per epoch (default: %(default)s)",
    )
    f.add_argument(
        "--limit-episodes",
        type=int,
        default=None,
        help="train on the first N episodes only (default: all)",
    )
    f.add_argument(
        "--holdout-episodes",
        type=int,
        default=0,
        help="last N episodes held out of training (default: %(default)s)",
    )
    f.add_argument(
        "--seed",
        type=int,
        default=0,
        help="shuffling and initialisation seed (default: %(default)s)",
    )
    f.add_argument(
        "--profile",
        choices=PROFILES,
        default="default",
        help="env profile of the model and validation (default: %(default)s)",
    )
    f.add_argument(
        "--threads",
        type=int,
        default=os.cpu_count() or 1,
        help="torch threads (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    try:
        if args.command == "collect":
            s = collect(args.model, args.first_seed, args.episodes, args.out, args.k, args.workers,
                        profile=args.profile, sampled_worlds=args.sampled_worlds)  # fmt: skip
            say(json.dumps(s))
        else:
            cfg = FitConfig(data=args.data, out_dir=args.out, init_from=args.init_from,
                            epochs=args.epochs, batch_size=args.batch_size,
                            learning_rate=args.lr, tau_m=args.tau, weighting=args.weighting,
                            eval_episodes=args.eval_episodes, seed=args.seed,
                            threads=args.threads, limit_episodes=args.limit_episodes,
                            holdout_episodes=args.holdout_episodes,
                            profile=args.profile)  # fmt: skip
            s = fit(cfg)
            say(f"best epoch {s['best_epoch']}: {s['best_mean_path_m']:.2f} m; wrote {args.out}")
    except (ConfigError, PolicyError) as e:
        say(f"distill failed: {e}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
