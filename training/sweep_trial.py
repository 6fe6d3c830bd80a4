"""One trial of a training sweep: ``training.train.train`` inside a Ray Tune trial.

The trainable lives here, not in ``training.sweep`` (which runs as ``__main__``), so that a
Tune trial on any node imports it by name. Each trial trains in its own run directory
(``<sweep>/runs/<trial id>``: the usual ``last.zip``, ``best.zip``, validation and logs)
and reports every rolling checkpoint to Tune with the files a resume needs. When the trial's
node dies, Tune starts it again elsewhere (``FailureConfig.max_failures``) with the last
reported checkpoint, which is copied back into the run directory before ``train`` resumes;
so is a trial of a sweep resumed as a whole (``Tuner.restore``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Final

from ray import tune

from flightstack.core.errors import ConfigError
from training import callbacks as cb
from training.config import PpoConfig, TrainConfig
from training.train import resume_step, train

#: ``TrainConfig`` fields a sweep may set (the rest belong to the sweep itself).
TRAIN_KEYS: Final[frozenset[str]] = frozenset(f.name for f in dataclasses.fields(TrainConfig)) - {
    "out_dir",
    "resume",
    "progress_bar",
    "ppo",
}
#: ``PpoConfig`` fields a sweep may set.
PPO_KEYS: Final[frozenset[str]] = frozenset(f.name for f in dataclasses.fields(PpoConfig))
#: Files of a run directory that make up a Tune checkpoint (what ``--resume`` reads, and the
#: best model so far).
CHECKPOINT_FILES: Final[tuple[str, ...]] = (
    cb.LAST_ZIP,
    cb.LAST_VECNORM,
    cb.LAST_FP16,
    cb.LAST_META,
    cb.BEST_ZIP,
    cb.BEST_EVAL,
)
#: In the run directory: the step counts each restart of the trial resumed from.
RESTARTS_FILE: Final[str] = "sweep_restarts.json"


def train_config(params: Mapping[str, Any], run_dir: Path, resume: bool) -> TrainConfig:
    """The ``TrainConfig`` of one trial's parameters (``TrainConfig``/``PpoConfig`` names).

    ``init_from`` ``""`` means from scratch; a resumed trial drops it (its weights come
    from the checkpoint).

    Raises:
        ConfigError: An unknown parameter, or a value ``TrainConfig``/``PpoConfig`` refuses.
    """
    unknown = sorted(set(params) - TRAIN_KEYS - PPO_KEYS)
    if unknown:
        raise ConfigError(f"unknown sweep parameter(s) {unknown}; expected training settings")
    train_kw = {k: v for k, v in params.items() if k in TRAIN_KEYS}
    profile = str(train_kw.get("profile", "default"))
    ppo_kw = {k: v for k, v in params.items() if k in PPO_KEYS}
    try:
        ppo = dataclasses.replace(PpoConfig.for_profile(profile), **ppo_kw)
    except TypeError as e:
        raise ConfigError(f"sweep: bad PPO setting ({e})") from e
    init = train_kw.pop("init_from", None)
    init_from = None if resume or not init else Path(str(init))
    try:
        return TrainConfig(
            out_dir=run_dir,
            resume=resume,
            progress_bar=False,
            ppo=ppo,
            init_from=init_from,
            **train_kw,
        )
    except TypeError as e:
        raise ConfigError(f"sweep: bad training setting ({e})") from e


def _restore(checkpoint: tune.Checkpoint, run_dir: Path) -> int:
    """Copy a reported checkpoint's files into ``run_dir``; returns its step count."""
    run_dir.mkdir(parents=True, exist_ok=True)
    with checkpoint.as_directory() as folder:
        for name in CHECKPOINT_FILES:
            src = Path(folder) / name
            if src.exists():
                shutil.copyfile(src, run_dir / (name + ".partial"))
                os.replace(run_dir / (name + ".partial"), run_dir / name)
    steps = resume_step(run_dir)
    log = run_dir / RESTARTS_FILE
    restarts = json.loads(log.read_text()) if log.exists() else []
    cb.write_json_atomic(log, [*restarts, steps])
    return steps


def restarts(run_dir: Path) -> list[int]:
    """The step counts the trial's restarts resumed from (empty: it never restarted)."""
    log = run_dir / RESTARTS_FILE
    return list(json.loads(log.read_text())) if log.exists() else []


def progress_metrics(run_dir: Path, steps: int) -> dict[str, Any]:
    """What a report says: steps, restarts and the best validation so far."""
    metrics: dict[str, Any] = {"steps": steps, "restarts": len(restarts(run_dir))}
    best = run_dir / cb.BEST_EVAL
    if best.exists():
        data = json.loads(best.read_text())
        metrics["best_return"] = float(data["mean_return"])
        metrics["best_path_m"] = data.get("mean_path_m")
        metrics["best_at_steps"] = int(data["num_timesteps"])
    return metrics


def report_checkpoint(run_dir: Path, steps: int, extra: Mapping[str, Any] | None = None) -> None:
    """Report the run directory's checkpoint files (hard links, no copy) and its metrics."""
    with tempfile.TemporaryDirectory(dir=run_dir, prefix=".tune_") as folder:
        for name in CHECKPOINT_FILES:
            if (run_dir / name).exists():
                os.link(run_dir / name, Path(folder) / name)
        metrics = {**progress_metrics(run_dir, steps), **(extra or {})}
        tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(folder))


def run_trial(params: dict[str, Any], sweep_dir: str) -> None:
    """The Tune trainable: train one parameter set, resuming from Tune's checkpoint if any."""
    run_dir = Path(sweep_dir) / "runs" / tune.get_context().get_trial_id()
    checkpoint = tune.get_checkpoint()
    resume = checkpoint is not None
    if checkpoint is not None:
        _restore(checkpoint, run_dir)
    cfg = train_config(params, run_dir, resume)
    summary = train(cfg, on_checkpoint=lambda steps: report_checkpoint(run_dir, steps))
    last = summary.get("last_validation") or {}
    final = {
        "finished": True,
        "last_return": last.get("mean_return"),
        "last_path_m": last.get("mean_path_m"),
        "steps_per_s": summary.get("steps_per_s"),
    }
    report_checkpoint(run_dir, resume_step(run_dir), final)
