"""``FrontierPolicy``: the cross-attention frontier scorer as a MaskablePPO policy.

Plugged into sb3-contrib's ``MaskableActorCriticPolicy`` only through its documented seams
(no SB3 class is copied or forked):

* ``features_extractor_class`` = ``FrontierFeaturesExtractor`` (the shared CNN, map encoder
  and frontier embedding), ``share_features_extractor=True`` as the paper shares them;
* ``_build_mlp_extractor`` builds ``AttentionHeads`` / ``ConcatHeads``;
* ``_build`` replaces ``action_net`` by ``PackedScorer`` after ``super()._build`` (and
  rebuilds the optimizer, which ``super()._build`` created before the replacement);
* ``normalize_images=False``: the network divides the 0..255 map by 255 itself, so the same
  module runs on SB3's float tensors and on the exported graph's raw uint8 map.

Masking: the scorer already puts padded slots at ``-inf``; ``MaskablePPO`` also applies the
env's ``action_masks()`` (equal to ``obs["mask"]``), which replaces them by a large finite
negative, so a sampled action is never a padded frontier.

Initialisation (``ortho_init=True``, SB3's convention): orthogonal, gain sqrt(2) for layers
followed by a ReLU, 1 for the attention projections and ``value_net``, 0.01 for the
scorer's last layer, zero biases.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from flightstack.core.errors import ConfigError
from training.policies.extractor import (
    FRONTIERS_KEY,
    MAP_KEY,
    MASK_KEY,
    FrontierEncoding,
    FrontierFeaturesExtractor,
    PolicyVariant,
    check_variant,
    frontier_space_dims,
)
from training.policies.heads import AttentionHeads, ConcatHeads, PackedScorer
from training.policies.layers import RELU_GAIN, orthogonal_init

#: Keyword arguments our constructor owns; SB3's own ones it overrides are listed here too.
_FORCED = ("features_extractor_class", "features_extractor_kwargs", "normalize_images")


class FrontierPolicy(MaskableActorCriticPolicy):
    """Actor-critic policy that scores a padded, masked set of frontiers.

    Args:
        observation_space: Dict {"map": (C, S, S) uint8, "frontiers": (K, F) float32,
            "mask": (K,) uint8}.
        action_space: ``Discrete(K)``.
        lr_schedule: Learning-rate schedule (SB3).
        variant: ``attention`` (paper) or ``concat`` (ablation).
        embed_dim: Embedding width n (64).
        num_heads: Attention heads (4).
        cnn_dim: CNN feature width (256).
        ortho_init: Orthogonal initialisation (see the module docstring).
        bf16_training: bfloat16 autocast for the CNN in PPO updates (``MapCnn``).
        **kwargs: Passed to ``MaskableActorCriticPolicy`` (optimizer settings...); the
            default optimizer is Adam with eps 1e-5 (SB3's PPO default), fused kernel.
    """

    def __init__(
        self,
        observation_space: spaces.Space[Any],
        action_space: spaces.Space[Any],
        lr_schedule: Schedule,
        variant: str = "attention",
        embed_dim: int = 64,
        num_heads: int = 4,
        cnn_dim: int = 256,
        ortho_init: bool = True,
        bf16_training: bool = False,
        **kwargs: Any,
    ) -> None:
        _, _, slots, _ = frontier_space_dims(observation_space)
        if not isinstance(action_space, spaces.Discrete) or int(action_space.n) != slots:
            raise ConfigError(f"action space must be Discrete({slots}), got {action_space}")
        self.variant: PolicyVariant = check_variant(variant)
        self.embed_dim = embed_dim
        self.num_heads = num_heads
        self.cnn_dim = cnn_dim
        self.frontier_ortho_init = ortho_init
        self.bf16_training = bf16_training
        for key in (*_FORCED, "net_arch", "share_features_extractor", "activation_fn"):
            kwargs.pop(key, None)
        if (
            kwargs.get("optimizer_kwargs") is None
            and kwargs.get("optimizer_class", torch.optim.Adam) is torch.optim.Adam
        ):
            # SB3's eps, plus the fused kernel: ~40x faster than the per-tensor loop on CPU.
            kwargs["optimizer_kwargs"] = {"eps": 1e-5, "fused": True}
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            ortho_init=False,
            features_extractor_class=FrontierFeaturesExtractor,
            features_extractor_kwargs={
                "variant": variant,
                "embed_dim": embed_dim,
                "cnn_dim": cnn_dim,
                "bf16_training": bf16_training,
            },
            share_features_extractor=True,
            normalize_images=False,
            activation_fn=nn.ReLU,
            **kwargs,
        )

    @property
    def frontier_extractor(self) -> FrontierFeaturesExtractor:
        """The shared encoder, typed."""
        extractor = self.features_extractor
        if not isinstance(extractor, FrontierFeaturesExtractor):
            raise TypeError(f"unexpected features extractor {type(extractor).__name__}")
        return extractor

    def _build_mlp_extractor(self) -> None:
        extractor = self.frontier_extractor
        heads: AttentionHeads | ConcatHeads
        if self.variant == "attention":
            heads = AttentionHeads(extractor.slots, self.embed_dim, self.num_heads)
        else:
            heads = ConcatHeads(
                extractor.slots, self.cnn_dim, extractor.feature_dim, self.embed_dim
            )
        # SB3 annotates the seam as MlpExtractor but only needs its interface: latent_dim_pi,
        # latent_dim_vf, forward, forward_actor, forward_critic (SB3 docs, custom policy).
        self.mlp_extractor = heads  # type: ignore[assignment]

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        self.action_net = PackedScorer(self.frontier_extractor.slots, self.embed_dim)
        if self.frontier_ortho_init:
            self._init_orthogonal()
        self.optimizer = self.optimizer_class(
            self.parameters(),
            lr=lr_schedule(1),  # type: ignore[call-arg]
            **self.optimizer_kwargs,
        )

    def _init_orthogonal(self) -> None:
        orthogonal_init(self.features_extractor, RELU_GAIN)
        self.heads.reset_orthogonal()
        self.scorer_net.scorer.reset_orthogonal()
        orthogonal_init(self.value_net, 1.0)

    @property
    def heads(self) -> AttentionHeads | ConcatHeads:
        """The actor/critic heads, typed."""
        heads = self.mlp_extractor
        if not isinstance(heads, AttentionHeads | ConcatHeads):
            raise TypeError(f"unexpected mlp_extractor {type(heads).__name__}")
        return heads

    @property
    def scorer_net(self) -> PackedScorer:
        """The action net, typed."""
        net = self.action_net
        if not isinstance(net, PackedScorer):
            raise TypeError(f"unexpected action_net {type(net).__name__}")
        return net

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for key in (*_FORCED, "net_arch", "activation_fn"):
            data.pop(key, None)
        data.update(
            variant=self.variant,
            embed_dim=self.embed_dim,
            num_heads=self.num_heads,
            cnn_dim=self.cnn_dim,
            ortho_init=self.frontier_ortho_init,
            bf16_training=self.bf16_training,
        )
        return data

    def logits_and_value(
        self, grid: torch.Tensor, features: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Structured forward pass for any number of frontier slots M (export, benchmarks).

        Args:
            grid: (B, C, S, S) map, values 0..255 (uint8 or float).
            features: (B, M, F) float32 frontier features.
            mask: (B, M) bool, True for a valid frontier.

        Returns:
            (logits (B, M) with ``-inf`` on masked slots, value (B, 1)).
        """
        encoding: FrontierEncoding = self.frontier_extractor.encode(grid, features, mask)
        heads = self.heads
        logits = self.scorer_net.scorer(heads.actor(encoding), encoding.mask)
        value = self.value_net(heads.critic(encoding))
        return logits, value


def constant_schedule(value: float) -> Schedule:
    """A constant learning-rate schedule (SB3 ``Schedule``)."""

    def schedule(_progress_remaining: float) -> float:
        return value

    return schedule


def frontier_observation_space(
    size: int, max_frontiers: int, channels: int = 5, feature_dim: int = 5
) -> spaces.Dict:
    """The env's pinned observation space (see ``training/env.py``).

    Args:
        size: Map side S, cells.
        max_frontiers: Frontier slots K.
        channels: Map channels (5).
        feature_dim: Features per frontier (5).

    Returns:
        Dict {"map": Box(0, 255, (C, S, S), uint8), "frontiers": Box(0, 1, (K, F), float32),
        "mask": Box(0, 1, (K,), uint8)}.
    """
    return spaces.Dict(
        {
            MAP_KEY: spaces.Box(0, 255, (channels, size, size), np.uint8),
            FRONTIERS_KEY: spaces.Box(0.0, 1.0, (max_frontiers, feature_dim), np.float32),
            MASK_KEY: spaces.Box(0, 1, (max_frontiers,), np.uint8),
        }
    )


def build_policy(
    size: int = 200,
    max_frontiers: int = 64,
    variant: str = "attention",
    lr: float = 3e-4,
    ortho_init: bool = True,
) -> FrontierPolicy:
    """A freshly initialised policy outside any algorithm (tests, parameter counts, benches).

    Args:
        size: Map side S, cells.
        max_frontiers: Frontier slots K.
        variant: ``attention`` or ``concat``.
        lr: Adam learning rate.
        ortho_init: SB3-style orthogonal init (False keeps torch's defaults, e.g. to count
            parameters quickly).

    Returns:
        The policy on the CPU, in eval mode.
    """
    space = frontier_observation_space(size, max_frontiers)
    policy = FrontierPolicy(
        space,
        spaces.Discrete(max_frontiers),
        constant_schedule(lr),
        variant=variant,
        ortho_init=ortho_init,
    )
    policy.set_training_mode(False)
    return policy


def parameter_table(policy: nn.Module) -> list[tuple[str, int]]:
    """Trainable parameters per top-level block, then the total.

    Args:
        policy: Any module (normally a ``FrontierPolicy``).

    Returns:
        [(block name, parameter count), ..., ("total", n)].
    """
    rows: list[tuple[str, int]] = []
    seen: set[int] = set()
    for name, module in policy.named_modules():
        if name.count(".") != 1 and name not in ("value_net",):
            continue
        count = 0
        for param in module.parameters():
            if id(param) not in seen and param.requires_grad:
                seen.add(id(param))
                count += param.numel()
        if count:
            rows.append((name, count))
    rows.append(("total", sum(p.numel() for p in policy.parameters() if p.requires_grad)))
    return rows
