"""The shared part of the policy (CAOM, paper Section 4.3), as an SB3 features extractor.

SB3 hands a features extractor a dict of tensors and expects one flat (B, features_dim)
tensor back. The frontier policy needs structure (a context vector, one token per frontier
slot, and the validity mask), so the extractor packs them side by side in a fixed layout::

    [ context (Dc) | tokens (K * Dt) | mask (K) ]

and ``FrontierEncoding.unpack`` undoes it in the heads. The packing is a view/concat, no
copy of note. The ONNX wrapper skips the packing and calls ``encode`` directly, which is
why the exported graph accepts any number of frontier slots.

Variants:

* ``attention`` (the paper's model): context = map encoder(CNN(map)) (64), tokens =
  frontier embedding (5 -> 64, ReLU), one encoder shared by actor and critic (Table 1).
* ``concat`` (the Section 5.6 ablation): context = CNN(map) (256), tokens = the raw 5
  frontier features; the heads concatenate them per frontier.
"""

from __future__ import annotations

from typing import Any, Final, Literal, NamedTuple

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from flightstack.core.errors import ConfigError
from training.policies.layers import MapCnn

PolicyVariant = Literal["attention", "concat"]
VARIANTS: Final[tuple[str, ...]] = ("attention", "concat")
MAP_KEY: Final = "map"
FRONTIERS_KEY: Final = "frontiers"
MASK_KEY: Final = "mask"


def check_variant(name: str) -> PolicyVariant:
    """Return ``name`` if it is a policy variant, else raise ``ConfigError``."""
    if name not in VARIANTS:
        raise ConfigError(f"unknown policy variant {name!r}; expected one of {VARIANTS}")
    return name  # type: ignore[return-value]


class FrontierEncoding(NamedTuple):
    """The structured output of the shared encoder.

    Attributes:
        context: (B, Dc) map context (the attention query, or the CNN features).
        tokens: (B, M, Dt) one token per frontier slot.
        mask: (B, M) bool, True for a valid frontier.
    """

    context: torch.Tensor
    tokens: torch.Tensor
    mask: torch.Tensor

    def pack(self) -> torch.Tensor:
        """Flatten into SB3's (B, Dc + M * Dt + M) features tensor."""
        batch = self.context.shape[0]
        return torch.cat(
            [self.context, self.tokens.reshape(batch, -1), self.mask.to(self.context.dtype)],
            dim=1,
        )

    @staticmethod
    def unpack(
        flat: torch.Tensor, context_dim: int, token_dim: int, slots: int
    ) -> FrontierEncoding:
        """Inverse of ``pack`` for a fixed layout.

        Args:
            flat: (B, context_dim + slots * token_dim + slots) packed features.
            context_dim: Dc.
            token_dim: Dt.
            slots: Number of frontier slots K.

        Returns:
            The encoding (views into ``flat``; the mask is rebuilt as bool).
        """
        batch = flat.shape[0]
        end_tokens = context_dim + slots * token_dim
        context = flat[:, :context_dim]
        tokens = flat[:, context_dim:end_tokens].reshape(batch, slots, token_dim)
        mask = flat[:, end_tokens : end_tokens + slots] > 0.5
        return FrontierEncoding(context, tokens, mask)


def frontier_space_dims(observation_space: spaces.Space[Any]) -> tuple[int, int, int, int]:
    """Check the Dict observation space and return (channels, side, slots, feature_dim).

    Raises:
        ConfigError: When the space is not the frontier-selection Dict space.
    """
    if not isinstance(observation_space, spaces.Dict):
        raise ConfigError(
            f"frontier policy needs a Dict observation space, got {observation_space}"
        )
    try:
        grid, feats, mask = (observation_space[k] for k in (MAP_KEY, FRONTIERS_KEY, MASK_KEY))
    except KeyError as e:
        raise ConfigError(f"observation space lacks key {e}; has {list(observation_space)}") from e
    shapes = (grid.shape, feats.shape, mask.shape)
    if any(s is None for s in shapes) or len(grid.shape or ()) != 3 or len(feats.shape or ()) != 2:
        raise ConfigError(f"unexpected observation shapes {shapes}")
    channels, rows, cols = grid.shape  # type: ignore[misc]
    slots, feature_dim = feats.shape  # type: ignore[misc]
    if rows != cols or mask.shape != (slots,):
        raise ConfigError(f"need a square map and one mask entry per frontier slot, got {shapes}")
    return int(channels), int(rows), int(slots), int(feature_dim)


class FrontierFeaturesExtractor(BaseFeaturesExtractor):
    """Shared CNN (+ map encoder and frontier embedding for ``attention``).

    Args:
        observation_space: The env's Dict space {"map", "frontiers", "mask"}.
        variant: ``attention`` or ``concat``.
        embed_dim: Embedding width n (64).
        cnn_dim: CNN output width (256).
        bf16_training: bfloat16 autocast for the CNN during updates (see ``MapCnn``).
    """

    def __init__(
        self,
        observation_space: spaces.Space[Any],
        variant: str = "attention",
        embed_dim: int = 64,
        cnn_dim: int = 256,
        bf16_training: bool = False,
    ) -> None:
        channels, side, slots, feature_dim = frontier_space_dims(observation_space)
        self.variant: PolicyVariant = check_variant(variant)
        if self.variant == "attention":
            context_dim, token_dim = embed_dim, embed_dim
        else:
            context_dim, token_dim = cnn_dim, feature_dim
        super().__init__(observation_space, context_dim + slots * token_dim + slots)
        self.slots = slots
        self.feature_dim = feature_dim
        self.context_dim = context_dim
        self.token_dim = token_dim
        self.cnn = MapCnn(channels, side, cnn_dim, bf16_training)
        self.map_encoder: nn.Module = nn.Identity()
        self.frontier_encoder: nn.Module = nn.Identity()
        if self.variant == "attention":
            self.map_encoder = nn.Sequential(nn.Linear(cnn_dim, embed_dim), nn.ReLU())
            self.frontier_encoder = nn.Sequential(nn.Linear(feature_dim, embed_dim), nn.ReLU())

    def encode(
        self, grid: torch.Tensor, features: torch.Tensor, mask: torch.Tensor
    ) -> FrontierEncoding:
        """Encode one batch (any number of frontier slots M).

        Args:
            grid: (B, C, S, S) map, 0..255.
            features: (B, M, F) frontier features (Eq. 1), float.
            mask: (B, M) bool, True for a valid frontier.

        Returns:
            The structured encoding.
        """
        context = self.map_encoder(self.cnn(grid))
        tokens = self.frontier_encoder(features.to(torch.float32))
        return FrontierEncoding(context, tokens, mask)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        """SB3 entry point: encode a preprocessed observation dict and pack it."""
        mask = observations[MASK_KEY] > 0.5
        return self.encode(observations[MAP_KEY], observations[FRONTIERS_KEY], mask).pack()

    def unpack(self, flat: torch.Tensor) -> FrontierEncoding:
        """Inverse of ``forward``'s packing."""
        return FrontierEncoding.unpack(flat, self.context_dim, self.token_dim, self.slots)
