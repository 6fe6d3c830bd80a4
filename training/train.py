"""Train the frontier policy with sb3-contrib MaskablePPO.

Usage::

    python -m training.train --profile default --steps 200000 --envs 2 --seed 0
        --out runs/NAME [--resume] [--policy attention|concat] [--device cpu|cuda]
        [--density low|medium|high|mixed] [--threads T] [--env real|toy]
        [--precision auto|fp32|bf16] [--init-from ZIP] [--lr LR] [--lr-final LR] [--gamma G]

A fine-tune starts from another run's weights (``--init-from runs/main/best.zip``) with a
fresh optimizer, usually with a lower, linearly decaying learning rate (``--lr 1e-4
--lr-final 1e-5``); its provenance records the source model.

Writes into ``--out``: ``run_config.json`` (provenance), TensorBoard and CSV logs under
``logs/``, the rolling checkpoint and fp16 weights, ``best.zip`` + ``best_eval.json`` (see
``training.callbacks``) and ``summary.json`` with the measured throughput (env steps per
second, PPO updates included) and the extrapolated wall time of 200k steps.

Envs: ``SubprocVecEnv`` for ``--envs`` > 1 (``DummyVecEnv`` for one: a worker process
would only add IPC), wrapped in ``VecMonitor``. Every training episode is reset with a seed
from ``training.seeds.TRAINING``; validation uses the fixed ``VALIDATION`` seeds.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import json
import math
import os
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor

from flightstack.core.errors import ConfigError
from flightstack.exploration.observation import ObservationSpec
from training import callbacks as cb
from training.augment import SymmetryAugmentWrapper
from training.config import DENSITY_CHOICES, PpoConfig, TrainConfig
from training.policies.policy import FrontierPolicy, parameter_table
from training.policies.toy_env import NearestFrontierToyEnv
from training.seeds import TrainingSeedWrapper, validation_seeds

#: The paper's training budget, for the extrapolated wall time.
REFERENCE_STEPS = 200_000


def say(message: str) -> None:
    """CLI output (this module's ``main`` is a command-line entry point)."""
    print(message, flush=True)  # noqa: T201


def resolve_device(name: str) -> torch.device:
    """``cpu`` or ``cuda``, refusing ``cuda`` where torch cannot see a GPU.

    Raises:
        ConfigError: ``cuda`` requested but unavailable.
    """
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError(
            "--device cuda requested but torch.cuda.is_available() is False "
            f"(torch {torch.__version__}, CUDA build {torch.version.cuda}); use --device cpu"
        )
    return torch.device(name)


def use_bf16(precision: str, device: torch.device) -> bool:
    """Resolve ``--precision``: ``auto`` is bf16 where the device computes it natively."""
    if precision != "auto":
        return precision == "bf16"
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    mkldnn = bool(torch.backends.mkldnn.is_available())  # type: ignore[no-untyped-call]
    return mkldnn and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def make_env(kind: str, profile: str, density: str, toy_size: int = 200) -> gym.Env[Any, Any]:
    """One frontier-selection env: ``FrontierSelection-v0`` (``real``) or the stand-in (``toy``).

    Args:
        kind: ``real`` or ``toy``.
        profile: Env profile (``real`` only).
        density: ``low``, ``medium``, ``high`` or ``mixed`` (per episode; ``real`` only).
        toy_size: Map side of the toy env, cells.

    Returns:
        The env (not seeded; seed it through ``reset``).
    """
    if kind == "toy":
        return NearestFrontierToyEnv(size=toy_size)
    from training.env import FrontierSelectionEnv  # heavy; only when asked for

    return FrontierSelectionEnv(profile=profile, density=density)


def obs_spec_of(env: gym.Env[Any, Any]) -> ObservationSpec:
    """The ``ObservationSpec`` an env encodes with (``config.observation`` or ``obs_spec``).

    Raises:
        ConfigError: The env exposes no spec.
    """
    inner = env.unwrapped
    config = getattr(inner, "config", None)
    for candidate in (getattr(config, "observation", None), getattr(inner, "obs_spec", None)):
        if isinstance(candidate, ObservationSpec):
            return candidate
    raise ConfigError(f"{type(inner).__name__} exposes no ObservationSpec")


def git_revision(timeout_s: float = 5.0) -> str:
    """``git rev-parse HEAD`` of the source tree (+ ``-dirty``), or ``unknown``."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=True,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("-dirty" if status else "")


def _training_env(cfg: TrainConfig, index: int, epoch: int) -> gym.Env[Any, Any]:
    env: gym.Env[Any, Any] = make_env(cfg.env_kind, cfg.profile, cfg.density, cfg.toy_size)
    env = TrainingSeedWrapper(env, cfg.seed, index, epoch)
    if cfg.augment_views:
        # Its own stream, distinct per env and epoch so a resumed run draws new views.
        env = SymmetryAugmentWrapper(env, cfg.augment_views, seed=(cfg.seed, index, epoch))
    return env


def build_vec_env(cfg: TrainConfig, epoch: int) -> VecEnv:
    """The vectorised, monitored training envs."""
    fns: list[Callable[[], gym.Env[Any, Any]]] = [
        functools.partial(_training_env, cfg, i, epoch) for i in range(cfg.n_envs)
    ]
    venv: VecEnv = SubprocVecEnv(fns) if cfg.n_envs > 1 else DummyVecEnv(fns)
    return VecMonitor(venv, filename=str(cfg.out_dir / "monitor.csv"))


class ValidationEnv:
    """The in-process validation env, built on first use.

    With ``mixed`` the env draws each validation seed's density from the seed itself, so
    every validation run sees the same worlds.
    """

    def __init__(self, cfg: TrainConfig) -> None:
        self._cfg = cfg
        self.seeds = validation_seeds(cfg.eval_episodes)
        self._env: gym.Env[Any, Any] | None = None

    def for_seed(self, _seed: int) -> gym.Env[Any, Any]:
        """The env to run a validation seed in."""
        if self._env is None:
            cfg = self._cfg
            self._env = make_env(cfg.env_kind, cfg.profile, cfg.density, cfg.toy_size)
        return self._env

    def close(self) -> None:
        """Close the env if it was built."""
        if self._env is not None:
            self._env.close()


def ppo_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """``MaskablePPO`` keyword arguments: Table 2's, with the learning-rate schedule.

    SB3 calls a schedule with the remaining progress (1 at the first step, 0 at
    ``total_steps``; a resumed run keeps its place because ``learn`` continues the count).
    """
    kwargs = cfg.ppo.to_kwargs()
    if cfg.lr_final is not None:
        kwargs["learning_rate"] = LinearSchedule(cfg.ppo.learning_rate, cfg.lr_final, 1.0)
    return kwargs


def new_model(cfg: TrainConfig, venv: VecEnv, device: torch.device) -> MaskablePPO:
    """A fresh MaskablePPO with the frontier policy and the run's PPO settings."""
    return MaskablePPO(
        FrontierPolicy,
        venv,
        policy_kwargs={"variant": cfg.variant, "bf16_training": use_bf16(cfg.precision, device)},
        seed=cfg.seed,
        device=device,
        verbose=0,
        **ppo_kwargs(cfg),
    )


def soften_logits(model: MaskablePPO, temperature: float) -> None:
    """Divide the actor's logits by ``temperature``: scale the scorer's output layer.

    The logits are that layer's affine output, so scaling its weight and bias by
    ``1 / temperature`` divides every logit and keeps each argmax.
    """
    policy = model.policy
    if not isinstance(policy, FrontierPolicy):
        raise ConfigError(f"--init-temperature needs a FrontierPolicy, not {type(policy).__name__}")
    out = policy.scorer_net.scorer.out
    with torch.no_grad():
        out.weight.div_(temperature)
        out.bias.div_(temperature)
    say(f"initial logits divided by {temperature:g} (same argmax, higher sampling entropy)")


def load_initial_weights(model: MaskablePPO, path: Path) -> None:
    """Copy the policy weights of a saved model into ``model`` (the optimizer stays fresh).

    ``path`` is an SB3 zip (``best.zip``, ``last.zip``) or a run's fp16 weights (``.pt``).

    Raises:
        ConfigError: The file is missing, is not an SB3 zip, or holds another network.
    """
    if not path.is_file():
        raise ConfigError(f"--init-from: {path} does not exist")
    if path.suffix == ".pt":  # the fp16 weights a run commits (``callbacks.save_fp16_weights``)
        try:
            cb.load_fp16_weights(model, path)
        except ConfigError as e:
            raise ConfigError(f"--init-from: {e}") from e
        say(f"initial weights from {path} (fp16, fresh optimizer state)")
        return
    try:
        _, params, _ = load_from_zip_file(path, device=model.device, load_data=False)
    except (OSError, ValueError, RuntimeError, KeyError) as e:
        raise ConfigError(f"--init-from: {path} is not a readable SB3 model ({e})") from e
    state: Any = (params or {}).get("policy")
    if not isinstance(state, dict):
        raise ConfigError(f"--init-from: {path} holds no policy weights")
    try:
        model.policy.load_state_dict(state)
    except RuntimeError as e:
        first = str(e).splitlines()[0]
        raise ConfigError(f"--init-from: {path} does not fit this policy: {first}") from e
    say(f"initial weights from {path} (fresh optimizer state)")


def resume_step(run_dir: Path) -> int:
    """Step count of the run's last checkpoint (0 when there is none)."""
    meta = run_dir / cb.LAST_META
    return int(json.loads(meta.read_text())["num_timesteps"]) if meta.exists() else 0


def load_for_resume(cfg: TrainConfig, venv: VecEnv, device: torch.device) -> MaskablePPO:
    """Continue from ``last.zip``, or from the fp16 weights (fresh optimizer) without it.

    Raises:
        ConfigError: Nothing to resume from in the run directory.
    """
    last = cfg.out_dir / cb.LAST_ZIP
    if last.exists():
        # A resumed run keeps the saved learning rate unless ``--lr-final`` asks for a
        # decay: then the schedule replaces it, placed by the step count over the whole
        # run (a run resumed half-way starts at the schedule's midpoint).
        custom = (
            {"learning_rate": ppo_kwargs(cfg)["learning_rate"]}
            if cfg.lr_final is not None
            else None
        )
        model = MaskablePPO.load(last, env=venv, device=device, custom_objects=custom)
        say(f"resuming from {last} at {model.num_timesteps} steps")
        return model
    weights = cfg.out_dir / cb.LAST_FP16
    if not weights.exists():
        raise ConfigError(f"--resume: neither {last} nor {weights} exists")
    model = new_model(cfg, venv, device)
    cb.load_fp16_weights(model, weights)
    model.num_timesteps = resume_step(cfg.out_dir)
    say(f"resuming from {weights} (fresh optimizer state) at {model.num_timesteps} steps")
    return model


def write_run_config(cfg: TrainConfig, model: MaskablePPO) -> None:
    """``run_config.json``: everything ``training.export`` writes into the ONNX metadata."""
    probe = make_env(cfg.env_kind, cfg.profile, cfg.density, cfg.toy_size)
    spec = obs_spec_of(probe)
    record = {
        "train": cfg.to_json_dict(),
        "ppo": cfg.ppo.to_kwargs(),
        "env": {
            "kind": cfg.env_kind,
            "profile": cfg.profile,
            "density": cfg.density,
            "class": type(probe.unwrapped).__name__,
        },
        "obs_spec": json.loads(spec.to_json()),
        "obs_spec_fingerprint": spec.fingerprint(),
        "policy": {
            "class": f"{FrontierPolicy.__module__}.{FrontierPolicy.__qualname__}",
            "variant": cfg.variant,
            "parameters": parameter_table(model.policy)[-1][1],
        },
        "git_revision": git_revision(),
        "versions": {"torch": torch.__version__},
    }
    probe.close()
    cb.write_json_atomic(cfg.out_dir / "run_config.json", record)


def _summary(
    cfg: TrainConfig,
    model: MaskablePPO,
    meter: cb.ThroughputCallback,
    validation: cb.ValidationCallback | None,
) -> dict[str, Any]:
    eval_s = validation.eval_wall_s if validation is not None else 0.0
    figures = meter.figures(exclude_s=eval_s)
    rate = figures["steps_per_s"]
    return {
        **figures,
        "validation_wall_s": eval_s,
        "extrapolated_200k_h": REFERENCE_STEPS / rate / 3600.0 if rate > 0 else math.inf,
        "n_envs": cfg.n_envs,
        "threads": cfg.threads,
        "device": cfg.device,
        "bf16_training": bool(getattr(model.policy, "bf16_training", False)),
        "env_kind": cfg.env_kind,
        "variant": cfg.variant,
        "best_validation_return": validation.best_return if validation is not None else None,
        "last_validation": validation.last.to_json_dict()
        if validation and validation.last
        else None,
    }


def _learn(
    cfg: TrainConfig,
    model: MaskablePPO,
    validation_env: ValidationEnv,
    on_checkpoint: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    write_run_config(cfg, model)
    for name, count in parameter_table(model.policy):
        say(f"  {name:<40s} {count:>10,d}")
    meter = cb.ThroughputCallback()
    checkpoints = cb.CheckpointCallback(cfg.out_dir, cfg.checkpoint_every, on_checkpoint)
    callbacks: list[Any] = [meter, checkpoints]
    validation = None
    if cfg.eval_every > 0:
        validation = cb.ValidationCallback(
            cfg.out_dir,
            validation_env.for_seed,
            validation_env.seeds,
            cfg.eval_every,
            snapshot_dir=cfg.out_dir / cb.SNAPSHOT_DIR if cfg.eval_snapshots else None,
        )
        callbacks.append(validation)
    try:
        model.learn(
            max(cfg.total_steps - model.num_timesteps, 0),
            callback=CallbackList(callbacks),
            reset_num_timesteps=not cfg.resume,
            progress_bar=cfg.progress_bar,
        )
    except KeyboardInterrupt:
        # Ctrl-C: keep everything learnt since the last rolling checkpoint (up to
        # checkpoint_every steps) and say how to go on; no final validation.
        cb.save_checkpoint(model, cfg.out_dir)
        say(f"interrupted at {model.num_timesteps} steps: checkpoint saved in {cfg.out_dir}")
        return {**_summary(cfg, model, meter, validation), "interrupted": True}
    if validation is not None and (
        validation.last is None or validation.last.num_timesteps != model.num_timesteps
    ):
        validation.run_validation()
    return {**_summary(cfg, model, meter, validation), "interrupted": False}


def _close_quietly(venv: VecEnv) -> None:
    """Close the envs; a Ctrl-C reaches the workers too, and a dead worker's pipe is closed."""
    with contextlib.suppress(BrokenPipeError, EOFError, ConnectionResetError):
        venv.close()


def train(cfg: TrainConfig, on_checkpoint: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Run (or resume) one training run and return its summary (also in ``summary.json``).

    Args:
        cfg: The run settings.
        on_checkpoint: Called with the step count after each rolling checkpoint (the last
            one included) is complete in ``cfg.out_dir``; ``training.sweep`` reports it to
            Ray Tune.

    Returns:
        The summary: steps, wall time, steps per second (updates included), validation.

    Raises:
        ConfigError: Bad device, or ``resume`` without a checkpoint in the run directory.
    """
    device = resolve_device(cfg.device)
    torch.set_num_threads(cfg.threads)
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    if cfg.resume and not any((cfg.out_dir / n).exists() for n in (cb.LAST_ZIP, cb.LAST_FP16)):
        raise ConfigError(f"--resume: no {cb.LAST_ZIP} or {cb.LAST_FP16} in {cfg.out_dir}")
    venv = build_vec_env(cfg, resume_step(cfg.out_dir) if cfg.resume else 0)
    validation_env = ValidationEnv(cfg)
    try:
        model = load_for_resume(cfg, venv, device) if cfg.resume else new_model(cfg, venv, device)
        if cfg.init_from is not None:
            load_initial_weights(model, cfg.init_from)
            if cfg.init_temperature != 1.0:
                soften_logits(model, cfg.init_temperature)
        model.set_logger(configure(str(cfg.out_dir / "logs"), ["csv", "tensorboard"]))
        try:
            summary = _learn(cfg, model, validation_env, on_checkpoint)
        finally:
            model.logger.close()
    finally:
        _close_quietly(venv)
        validation_env.close()
    cb.write_json_atomic(cfg.out_dir / "summary.json", summary)
    return summary


def parse_args(argv: Sequence[str] | None = None) -> TrainConfig:
    """Parse the command line into a ``TrainConfig``."""
    parser = argparse.ArgumentParser(
        prog="python -m training.train", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--profile",
        default="default",
        choices=("paper", "default", "arena"),
        help="world and sensor profile (default: %(default)s)",
    )
    parser.add_argument(
        "--steps", type=int, default=200_000, help="total env steps (default: %(default)s)"
    )
    parser.add_argument(
        "--envs", type=int, default=1, help="vectorised envs (default: %(default)s)"
    )
    parser.add_argument("--seed", type=int, default=0, help="training seed (default: %(default)s)")
    parser.add_argument("--out", type=Path, required=True, help="run directory, e.g. runs/NAME")
    parser.add_argument(
        "--resume", action="store_true", help="continue from the run directory's last checkpoint"
    )
    parser.add_argument(
        "--policy",
        default="attention",
        choices=("attention", "concat"),
        help="policy network (default: %(default)s)",
    )
    parser.add_argument(
        "--device",
        default="cpu",
        choices=("cpu", "cuda"),
        help="torch device (default: %(default)s)",
    )
    parser.add_argument(
        "--density",
        default="mixed",
        choices=DENSITY_CHOICES,
        help="training forest density; mixed draws one per episode (default: %(default)s)",
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=os.cpu_count() or 1,
        help="torch threads (default: %(default)s)",
    )
    parser.add_argument(
        "--env",
        default="real",
        choices=("real", "toy"),
        help="toy: stand-in env (default: %(default)s)",
    )
    parser.add_argument(
        "--toy-size",
        type=int,
        default=200,
        help="map side of the toy env, cells (default: %(default)s)",
    )
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=4096,
        help="env steps between checkpoints (default: %(default)s)",
    )
    parser.add_argument(
        "--eval-every",
        type=int,
        default=10_240,
        help="env steps between validation runs, 0 = none (default: %(default)s)",
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=10,
        help="validation episodes per run (default: %(default)s)",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.add_argument(
        "--precision",
        default="auto",
        choices=("auto", "fp32", "bf16"),
        help="CNN precision in PPO updates (default: %(default)s)",
    )
    parser.add_argument(
        "--init-from",
        type=Path,
        default=None,
        help="fine-tune: start from this model's weights (default: a new model)",
    )
    parser.add_argument(
        "--init-temperature",
        type=float,
        default=1.0,
        help="divide the --init-from weights' logits by this, >= 1: same greedy policy, more "
        "exploration (default: %(default)s)",
    )
    parser.add_argument("--lr", type=float, default=None, help="learning rate (default: Table 2)")
    parser.add_argument(
        "--lr-final",
        type=float,
        default=None,
        help="decay the learning rate linearly to this (default: constant)",
    )
    parser.add_argument(
        "--gamma", type=float, default=None, help="discount factor (default: Table 2's 0.99)"
    )
    parser.add_argument(
        "--augment-views",
        type=int,
        default=0,
        help="show each training observation in a random symmetric view of this set (2, 4, 8), "
        "0 = off (default: %(default)s)",
    )
    parser.add_argument(
        "--eval-snapshots",
        action="store_true",
        help="also save the fp16 weights at every validation run (snapshots/eval_<steps>.pt)",
    )
    args = parser.parse_args(argv)
    ppo = PpoConfig.for_profile(args.profile)
    if args.lr is not None:
        ppo = dataclasses.replace(ppo, learning_rate=args.lr)
    if args.gamma is not None:
        ppo = dataclasses.replace(ppo, gamma=args.gamma)
    return TrainConfig(
        out_dir=args.out,
        profile=args.profile,
        total_steps=args.steps,
        n_envs=args.envs,
        seed=args.seed,
        variant=args.policy,
        device=args.device,
        density=args.density,
        threads=args.threads,
        env_kind=args.env,
        toy_size=args.toy_size,
        checkpoint_every=args.checkpoint_every,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        resume=args.resume,
        progress_bar=not args.no_progress,
        precision=args.precision,
        ppo=ppo,
        init_from=args.init_from,
        init_temperature=args.init_temperature,
        lr_final=args.lr_final,
        augment_views=args.augment_views,
        eval_snapshots=args.eval_snapshots,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    start = time.perf_counter()
    try:
        cfg = parse_args(argv)
        summary = train(cfg)
    except ConfigError as e:
        say(f"training.train: {e}")
        return 2
    say(
        f"{int(summary['steps'])} steps in {summary['wall_s']:.1f} s: "
        f"{summary['steps_per_s']:.2f} env steps/s including PPO updates "
        f"({summary['steps_per_s_excluding_validation']:.2f} without validation); "
        f"200k steps would take {summary['extrapolated_200k_h']:.2f} h"
    )
    say(f"summary: {cfg.out_dir / 'summary.json'} (total {time.perf_counter() - start:.1f} s)")
    if summary.get("interrupted"):
        say(f"resume with: python -m training.train ... --out {cfg.out_dir} --resume")
        return 130  # the shell's code for a run stopped by SIGINT
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
