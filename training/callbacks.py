"""Training callbacks: rolling checkpoints, validation on fixed seeds, throughput.

Files written into the run directory ``runs/NAME``:

* ``last.zip`` (+ ``last_vecnormalize.pkl`` when the env is wrapped in ``VecNormalize``):
  the full MaskablePPO checkpoint, overwritten atomically every ``every_steps``;
* ``last_weights_fp16.pt``: the policy weights alone in float16 (~8 MB for 4.14 M
  parameters), enough for ``--resume`` to restart (with a fresh optimizer) if ``last.zip``
  is missing; ``last_meta.json`` holds its step count;
* ``best.zip`` + ``best_eval.json``: the model with the best mean validation return so far.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import BaseCallback

from flightstack.core.errors import ConfigError

logger = logging.getLogger(__name__)

LAST_ZIP = "last.zip"
LAST_VECNORM = "last_vecnormalize.pkl"
LAST_FP16 = "last_weights_fp16.pt"
LAST_META = "last_meta.json"
BEST_ZIP = "best.zip"
BEST_EVAL = "best_eval.json"
SNAPSHOT_DIR = "snapshots"

#: Safety cap on one validation episode, decisions (the real env ends long before).
MAX_EPISODE_DECISIONS = 2_000


def write_json_atomic(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON through a temporary file and a rename."""
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def fp16_state(model: MaskablePPO) -> dict[str, torch.Tensor]:
    """The policy's state dict with floating-point tensors in float16, aliases kept shared.

    SB3 lists a shared features extractor under three names (``features_extractor``,
    ``pi_features_extractor``, ``vf_features_extractor``). Each storage is cast once, so the
    aliases stay one tensor in the saved file: ~8 MB for 4.14 M parameters, not ~25 MB.
    """
    cast: dict[int, torch.Tensor] = {}
    state: dict[str, torch.Tensor] = {}
    for key, value in model.policy.state_dict().items():
        if not value.is_floating_point():
            state[key] = value
            continue
        ptr = value.data_ptr()
        if ptr not in cast:
            cast[ptr] = value.half()
        state[key] = cast[ptr]
    return state


def save_fp16_weights(model: MaskablePPO, path: Path) -> None:
    """Save the policy's floating-point weights as float16 (atomically)."""
    state = fp16_state(model)
    tmp = path.with_name(path.name + ".partial")
    torch.save(state, tmp)
    os.replace(tmp, path)


def read_weights(path: Path) -> dict[str, torch.Tensor]:
    """Read a weights file (``save_fp16_weights``) as a name -> tensor mapping, on the CPU.

    Raises:
        ConfigError: Naming the file, when it is missing, damaged or holds something else.
    """
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # damaged input raises anything: struct.error, EOFError, pickle's
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError(f"{path}: not a readable weights file ({first})") from e
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise ConfigError(f"{path}: holds no name -> tensor mapping")
    return state


def weights_sidecar(weights: Path) -> Path:
    """The JSON beside fp16 weights that records their step count.

    ``last_weights_fp16.pt`` has ``last_meta.json``; a snapshot or an average ``X.pt`` has
    ``X.json``.
    """
    if weights.name == LAST_FP16:
        return weights.parent / LAST_META
    return weights.with_suffix(".json")


def weights_steps(weights: Path) -> int:
    """The step count of fp16 weights, from their sidecar (``weights_sidecar``).

    Raises:
        ConfigError: The sidecar is missing, unreadable or has no integer ``num_timesteps``.
    """
    sidecar = weights_sidecar(weights)
    try:
        data = json.loads(sidecar.read_text())
    except (OSError, ValueError) as e:
        raise ConfigError(f"{weights}: no {sidecar.name} beside it to give the step count") from e
    steps = data.get("num_timesteps") if isinstance(data, dict) else None
    if not isinstance(steps, int):
        raise ConfigError(f"{sidecar}: no integer num_timesteps")
    return steps


def load_fp16_weights(model: MaskablePPO, path: Path) -> None:
    """Load weights saved by ``save_fp16_weights`` into ``model.policy`` (cast back to fp32).

    Raises:
        ConfigError: The file is unreadable (``read_weights``) or its tensors do not fit.
    """
    state = read_weights(path)
    reference = model.policy.state_dict()
    try:
        model.policy.load_state_dict(
            {
                k: v.to(device=reference[k].device, dtype=reference[k].dtype)
                for k, v in state.items()
            }
        )
    except (KeyError, RuntimeError) as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError(f"{path} does not fit this network: {first}") from e


def save_checkpoint(model: MaskablePPO, run_dir: Path) -> None:
    """Overwrite the run's rolling checkpoint (full zip, VecNormalize stats, fp16 weights)."""
    tmp = run_dir / "last.partial.zip"
    model.save(tmp)
    os.replace(tmp, run_dir / LAST_ZIP)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        vec_normalize.save(str(run_dir / LAST_VECNORM))
    save_fp16_weights(model, run_dir / LAST_FP16)
    write_json_atomic(run_dir / LAST_META, {"num_timesteps": int(model.num_timesteps)})


class CheckpointCallback(BaseCallback):
    """Save the rolling checkpoint every ``every_steps`` env steps and at the end.

    (At the end only when the last one is older: the same state is not saved twice.)

    Args:
        run_dir: The run directory.
        every_steps: Env steps (all envs together) between checkpoints.
        on_save: Called with the step count after each checkpoint is complete on disk (a
            sweep reports it to Ray Tune); None: nothing.
    """

    def __init__(
        self, run_dir: Path, every_steps: int, on_save: Callable[[int], None] | None = None
    ) -> None:
        super().__init__()
        self.run_dir = run_dir
        self.every_steps = every_steps
        self.on_save = on_save
        self._last_saved = 0

    def _on_training_start(self) -> None:
        self._last_saved = self.num_timesteps

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last_saved >= self.every_steps:
            self._save()
        return True

    def _on_training_end(self) -> None:
        if self.num_timesteps != self._last_saved or self.num_timesteps == 0:
            self._save()

    def _save(self) -> None:
        save_checkpoint(self._model, self.run_dir)
        self._last_saved = self.num_timesteps
        if self.on_save is not None:
            self.on_save(int(self.num_timesteps))

    @property
    def _model(self) -> MaskablePPO:
        if not isinstance(self.model, MaskablePPO):
            raise TypeError("CheckpointCallback needs a MaskablePPO model")
        return self.model


@dataclass(frozen=True)
class EvalSummary:
    """Result of one validation run (deterministic policy, fixed seeds).

    Attributes:
        num_timesteps: Training steps when it ran.
        seeds: The validation seeds, one episode each.
        returns: Episode returns, in seed order.
        lengths: Episode lengths, decisions.
        mean_return: Mean of ``returns``.
        std_return: Sample standard deviation of ``returns`` (0 for one episode).
        mean_length: Mean of ``lengths``.
        path_m: Episode path lengths, m (the env's ``total_path_m``; NaN if it has none).
        mean_path_m: Mean of ``path_m`` (None when unknown).
        wall_s: Time the run took, s.
    """

    num_timesteps: int
    seeds: tuple[int, ...]
    returns: tuple[float, ...]
    lengths: tuple[int, ...]
    mean_return: float
    std_return: float
    mean_length: float
    path_m: tuple[float, ...]
    mean_path_m: float | None
    wall_s: float

    def to_json_dict(self) -> dict[str, Any]:
        """JSON-ready dict (NaN path lengths become null)."""
        data = asdict(self)
        data["path_m"] = [None if math.isnan(p) else p for p in self.path_m]
        return data


def run_episode(model: MaskablePPO, env: gym.Env[Any, Any], seed: int) -> tuple[float, int, float]:
    """One deterministic episode; returns (return, decisions, path length in m or NaN)."""
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    action_masks = env.get_wrapper_attr("action_masks")
    while steps < MAX_EPISODE_DECISIONS:
        action, _ = model.predict(obs, deterministic=True, action_masks=action_masks())
        obs, reward, terminated, truncated, info = env.step(int(action))
        total += float(reward)
        steps += 1
        if terminated or truncated:
            break
    return total, steps, float(info.get("total_path_m", math.nan))


def evaluate(
    model: MaskablePPO, env_for_seed: Callable[[int], gym.Env[Any, Any]], seeds: Sequence[int]
) -> EvalSummary:
    """Run one deterministic episode per seed.

    Args:
        model: The model to evaluate.
        env_for_seed: Returns the (reused) env to run seed ``s`` in.
        seeds: Validation seeds.

    Returns:
        The summary.
    """
    start = time.perf_counter()
    results = [run_episode(model, env_for_seed(s), s) for s in seeds]
    returns = np.array([r for r, _, _ in results], dtype=np.float64)
    lengths = [n for _, n, _ in results]
    paths = np.array([p for _, _, p in results], dtype=np.float64)
    std = float(returns.std(ddof=1)) if len(returns) > 1 else 0.0
    return EvalSummary(
        num_timesteps=int(model.num_timesteps),
        seeds=tuple(int(s) for s in seeds),
        returns=tuple(float(r) for r in returns),
        lengths=tuple(lengths),
        mean_return=float(returns.mean()),
        std_return=std,
        mean_length=float(np.mean(lengths)),
        path_m=tuple(float(p) if np.isfinite(p) else math.nan for p in paths),
        mean_path_m=float(paths.mean()) if np.isfinite(paths).all() else None,
        wall_s=time.perf_counter() - start,
    )


class ValidationCallback(BaseCallback):
    """Evaluate on the validation seeds every ``every_steps``; keep the best model.

    Args:
        run_dir: The run directory (``best.zip``, ``best_eval.json``).
        env_for_seed: Returns the env to run a validation seed in (built lazily, reused).
        seeds: The validation seeds (``training.seeds.validation_seeds``).
        every_steps: Env steps between validation runs.
        snapshot_dir: When given, the fp16 weights of every validated model are saved there
            as ``eval_<steps>.pt`` (with its summary beside it as ``eval_<steps>.json``).
    """

    def __init__(
        self,
        run_dir: Path,
        env_for_seed: Callable[[int], gym.Env[Any, Any]],
        seeds: Sequence[int],
        every_steps: int,
        snapshot_dir: Path | None = None,
    ) -> None:
        super().__init__()
        self.run_dir = run_dir
        self.snapshot_dir = snapshot_dir
        self.env_for_seed = env_for_seed
        self.seeds = tuple(seeds)
        self.every_steps = every_steps
        self.best_return = -math.inf
        self.last: EvalSummary | None = None
        self.eval_wall_s = 0.0
        self._next_at = every_steps
        best = run_dir / BEST_EVAL
        if best.exists():
            self.best_return = float(json.loads(best.read_text())["mean_return"])

    def _on_training_start(self) -> None:
        self._next_at = (self.num_timesteps // self.every_steps + 1) * self.every_steps

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next_at:
            self._next_at += self.every_steps
            self.run_validation()
        return True

    def run_validation(self) -> EvalSummary:
        """Evaluate now, log to TensorBoard, save ``best.zip`` on improvement."""
        if not isinstance(self.model, MaskablePPO):
            raise TypeError("ValidationCallback needs a MaskablePPO model")
        summary = evaluate(self.model, self.env_for_seed, self.seeds)
        self.eval_wall_s += summary.wall_s
        self.last = summary
        self.logger.record("eval/mean_return", summary.mean_return)
        self.logger.record("eval/std_return", summary.std_return)
        self.logger.record("eval/mean_length", summary.mean_length)
        if summary.mean_path_m is not None:
            self.logger.record("eval/mean_path_m", summary.mean_path_m)
        if self.snapshot_dir is not None:
            self.snapshot_dir.mkdir(parents=True, exist_ok=True)
            stem = f"eval_{summary.num_timesteps:08d}"
            save_fp16_weights(self.model, self.snapshot_dir / f"{stem}.pt")
            write_json_atomic(self.snapshot_dir / f"{stem}.json", summary.to_json_dict())
        if summary.mean_return > self.best_return:
            self.best_return = summary.mean_return
            tmp = self.run_dir / "best.partial.zip"
            self.model.save(tmp)
            os.replace(tmp, self.run_dir / BEST_ZIP)
            write_json_atomic(self.run_dir / BEST_EVAL, summary.to_json_dict())
            logger.info(
                "new best validation return %.4f at %d steps",
                summary.mean_return,
                summary.num_timesteps,
            )
        return summary


class ThroughputCallback(BaseCallback):
    """Measure env steps per second over ``learn()``, updates included.

    ``steps_per_s`` counts everything between training start and end (rollouts, PPO
    updates, checkpoints, validation); ``exclude_s`` lets the caller subtract time spent in
    validation for the ``steps_per_s_train`` figure.
    """

    def __init__(self) -> None:
        super().__init__()
        self.start_steps = 0
        self.start_s = 0.0
        self.end_s = 0.0

    def _on_training_start(self) -> None:
        self.start_steps = self.num_timesteps
        self.start_s = time.perf_counter()

    def _on_rollout_end(self) -> None:
        elapsed = time.perf_counter() - self.start_s
        if elapsed > 0.0:
            self.logger.record(
                "time/steps_per_s_total", (self.num_timesteps - self.start_steps) / elapsed
            )

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self.end_s = time.perf_counter()

    def figures(self, exclude_s: float = 0.0) -> dict[str, float]:
        """Steps, wall time and rates of the ``learn()`` call (up to now if interrupted)."""
        steps = self.num_timesteps - self.start_steps
        end_s = self.end_s if self.end_s > 0.0 else time.perf_counter()
        wall = max(end_s - self.start_s, 1e-9)
        train_wall = max(wall - exclude_s, 1e-9)
        return {
            "steps": float(steps),
            "wall_s": wall,
            "steps_per_s": steps / wall,
            "steps_per_s_excluding_validation": steps / train_wall,
        }
