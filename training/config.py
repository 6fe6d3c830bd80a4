"""Training configuration: ``PpoConfig`` (1:1 onto MaskablePPO's kwargs) and ``TrainConfig``.

``PpoConfig.for_profile``:

* ``paper``: Table 2 of the paper, verbatim (lr 3e-4 constant, n_steps 512, batch 64,
  5 epochs, gamma 0.99, GAE lambda 0.95, clip 0.2, no value clipping, normalised
  advantages, ent_coef 0.0, vf_coef 0.5, max_grad_norm 0.5).
* ``default`` and ``arena``: the same except ``ent_coef = 0.01``. With ent_coef 0 the
  categorical over up to 64 frontiers collapses early onto whatever the random init
  prefers (reference_spec Section 10.3 lists ent_coef 0 as a shortcut); a small entropy
  bonus keeps exploring alternatives during the first rollouts and costs nothing at
  deployment, where the argmax is used.

``n_steps`` is per environment, as in SB3: with N vectorised envs one rollout holds
``n_steps * N`` transitions and ``batch_size`` stays the minibatch size.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from flightstack.core.errors import ConfigError
from flightstack.core.profiles import DENSITIES, check_profile
from training.policies.extractor import check_variant

DENSITY_CHOICES: Final[tuple[str, ...]] = (*DENSITIES, "mixed")
ENV_KINDS: Final[tuple[str, ...]] = ("real", "toy")
DEVICES: Final[tuple[str, ...]] = ("cpu", "cuda")
PRECISIONS: Final[tuple[str, ...]] = ("auto", "fp32", "bf16")


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


@dataclass(frozen=True)
class PpoConfig:
    """MaskablePPO hyper-parameters; field names are the PPO keyword arguments.

    Attributes:
        learning_rate: Adam learning rate (constant).
        n_steps: Rollout length per environment, steps.
        batch_size: Minibatch size, transitions.
        n_epochs: Passes over each rollout.
        gamma: Discount factor.
        gae_lambda: GAE lambda.
        clip_range: PPO clip range.
        clip_range_vf: Value clip range; None disables value clipping.
        normalize_advantage: Normalise advantages per minibatch.
        ent_coef: Entropy bonus coefficient.
        vf_coef: Value loss coefficient.
        max_grad_norm: Gradient clipping norm.
        target_kl: Early-stop KL per epoch; None disables it.
    """

    learning_rate: float = 3e-4
    n_steps: int = 512
    batch_size: int = 64
    n_epochs: int = 5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    clip_range_vf: float | None = None
    normalize_advantage: bool = True
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None

    def __post_init__(self) -> None:
        """Validate ranges."""
        _require(self.learning_rate > 0.0, f"learning_rate must be > 0, got {self.learning_rate}")
        _require(self.n_steps >= 2, f"n_steps must be >= 2, got {self.n_steps}")
        _require(self.batch_size >= 2, f"batch_size must be >= 2, got {self.batch_size}")
        _require(self.n_epochs >= 1, f"n_epochs must be >= 1, got {self.n_epochs}")
        _require(0.0 < self.gamma <= 1.0, f"gamma must be in (0, 1], got {self.gamma}")
        _require(
            0.0 <= self.gae_lambda <= 1.0, f"gae_lambda must be in [0, 1], got {self.gae_lambda}"
        )
        _require(self.clip_range > 0.0, f"clip_range must be > 0, got {self.clip_range}")
        _require(
            self.clip_range_vf is None or self.clip_range_vf > 0.0,
            f"clip_range_vf must be None or > 0, got {self.clip_range_vf}",
        )
        _require(self.ent_coef >= 0.0, f"ent_coef must be >= 0, got {self.ent_coef}")
        _require(self.vf_coef >= 0.0, f"vf_coef must be >= 0, got {self.vf_coef}")
        _require(self.max_grad_norm > 0.0, f"max_grad_norm must be > 0, got {self.max_grad_norm}")
        _require(self.target_kl is None or self.target_kl > 0.0, "target_kl must be None or > 0")

    @classmethod
    def for_profile(cls, name: str) -> PpoConfig:
        """Table 2 for ``paper``; Table 2 with ``ent_coef = 0.01`` for ``default``/``arena``."""
        if check_profile(name) == "paper":
            return cls()
        return cls(ent_coef=0.01)

    def to_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``MaskablePPO(...)``."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TrainConfig:
    """One training run (the ``python -m training.train`` arguments).

    Attributes:
        out_dir: Run directory (checkpoints, logs, summaries).
        profile: ``paper``, ``default`` or ``arena`` (env and PPO settings).
        total_steps: Env steps to train for (all envs together).
        n_envs: Vectorised envs (``SubprocVecEnv`` when > 1).
        seed: Run seed; env world seeds derive from it inside ``training.seeds``' ranges.
        variant: ``attention`` (paper) or ``concat`` (ablation).
        device: ``cpu`` or ``cuda``.
        density: ``low``, ``medium``, ``high`` or ``mixed``.
        threads: torch intra-op threads (default: all cores).
        env_kind: ``real`` (FrontierSelection-v0) or ``toy`` (the stand-in env).
        toy_size: Map side of the toy env, cells.
        checkpoint_every: Steps between checkpoints.
        eval_every: Steps between validation runs (0 disables them).
        eval_episodes: Validation episodes per run (fixed validation seeds).
        resume: Continue from the run directory's last checkpoint.
        progress_bar: Show SB3's progress bar.
        precision: CNN precision in PPO updates: ``fp32``, ``bf16`` (autocast; rollouts,
            evaluation and export stay float32) or ``auto`` (bf16 where the device has
            native bf16 matmuls: AMX/AVX-512-BF16 CPUs, Ampere+ GPUs).
        ppo: The PPO hyper-parameters.
        init_from: A saved model (``best.zip``/``last.zip``) whose policy weights start
            this run (a fine-tune: fresh optimizer, step count from 0); None trains
            from scratch.
        init_temperature: Divide the starting weights' logits by this (>= 1; 1 = as
            saved): the scorer's output layer is scaled by ``1 / T``, which keeps every
            argmax (the greedy policy is unchanged) and raises the sampling entropy, so PPO
            explores around the starting policy. The shipped weights sample the arena's
            ~2.8 frontiers per decision at 0.06 nats; at T = 5, 0.41 nats (issue 19).
        lr_final: Learning rate at the last step, decayed linearly from
            ``ppo.learning_rate`` over the run; None keeps it constant (Table 2).
        augment_views: 0 for none, or 2, 4 or 8: each training observation is shown in a
            random view of that set (``training.augment``); validation is not augmented.
        eval_snapshots: Also save the fp16 weights at every validation run
            (``snapshots/eval_<steps>.pt``, about 8 MB each), so that the run can be
            re-selected afterwards on more validation worlds than the callback's.
    """

    out_dir: Path
    profile: str = "default"
    total_steps: int = 200_000
    n_envs: int = 1
    seed: int = 0
    variant: str = "attention"
    device: str = "cpu"
    density: str = "mixed"
    threads: int = dataclasses.field(default_factory=lambda: os.cpu_count() or 1)
    env_kind: str = "real"
    toy_size: int = 64
    checkpoint_every: int = 4096
    eval_every: int = 10_240
    eval_episodes: int = 10
    resume: bool = False
    progress_bar: bool = True
    precision: str = "auto"
    ppo: PpoConfig = dataclasses.field(default_factory=PpoConfig)
    init_from: Path | None = None
    init_temperature: float = 1.0
    lr_final: float | None = None
    augment_views: int = 0
    eval_snapshots: bool = False

    def __post_init__(self) -> None:
        """Validate the run settings."""
        _require(
            self.augment_views in (0, 2, 4, 8),
            f"augment_views must be 0, 2, 4 or 8, got {self.augment_views}",
        )
        check_profile(self.profile)
        check_variant(self.variant)
        _require(self.total_steps >= 1, f"total_steps must be >= 1, got {self.total_steps}")
        _require(1 <= self.n_envs <= 256, f"n_envs must be in [1, 256], got {self.n_envs}")
        _require(0 <= self.seed < 10_000, f"seed must be in [0, 10000), got {self.seed}")
        _require(self.device in DEVICES, f"device must be one of {DEVICES}, got {self.device!r}")
        _require(self.density in DENSITY_CHOICES, f"density must be one of {DENSITY_CHOICES}")
        _require(self.threads >= 1, f"threads must be >= 1, got {self.threads}")
        _require(self.env_kind in ENV_KINDS, f"env_kind must be one of {ENV_KINDS}")
        _require(self.checkpoint_every >= 1, "checkpoint_every must be >= 1")
        _require(self.eval_every >= 0, "eval_every must be >= 0")
        _require(self.eval_episodes >= 1, "eval_episodes must be >= 1")
        _require(self.precision in PRECISIONS, f"precision must be one of {PRECISIONS}")
        _require(
            self.lr_final is None or 0.0 <= self.lr_final <= self.ppo.learning_rate,
            f"lr_final must be in [0, learning_rate={self.ppo.learning_rate}], got {self.lr_final}",
        )
        _require(
            math.isfinite(self.init_temperature) and self.init_temperature >= 1.0,
            f"init_temperature must be >= 1, got {self.init_temperature}",
        )
        _require(
            self.init_temperature == 1.0 or self.init_from is not None,
            "init_temperature softens the weights of --init-from; it needs --init-from",
        )
        _require(
            not (self.resume and self.init_from is not None),
            "init_from starts a new run; it cannot be combined with resume",
        )
        rollout = self.ppo.n_steps * self.n_envs
        _require(
            self.ppo.batch_size <= rollout,
            f"batch_size {self.ppo.batch_size} exceeds the rollout ({rollout} transitions)",
        )

    @property
    def rollout_size(self) -> int:
        """Transitions per PPO update."""
        return self.ppo.n_steps * self.n_envs

    def to_json_dict(self) -> dict[str, Any]:
        """A JSON-serialisable view (paths as strings, floats kept finite)."""
        data = dataclasses.asdict(self)
        data["out_dir"] = str(self.out_dir)
        data["init_from"] = None if self.init_from is None else str(self.init_from)
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in data.items()
        }
