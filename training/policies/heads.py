"""Actor and critic heads over the shared encoding, shaped as SB3's ``mlp_extractor``.

SB3's seam for a custom network after the features extractor is an ``mlp_extractor`` with
``latent_dim_pi``, ``latent_dim_vf``, ``forward``, ``forward_actor`` and ``forward_critic``
(SB3 docs, "Custom Policy Network", advanced example). The actor latent keeps one token per
frontier plus the mask, packed as ``[tokens (K * n) | mask (K)]``; ``PackedScorer`` (the
``action_net``) turns it into one logit per frontier. The critic latent is the pooled (B, 64)
vector that SB3's own ``value_net`` (Linear 64 -> 1) maps to V(s).

* ``AttentionHeads`` (paper Section 4.3): actor cross-attention (query = map embedding,
  keys/values = frontier embeddings), context added to every frontier embedding; the critic
  has its own attention, the same residual, a masked mean pool and Linear 64 -> 64 + ReLU.
* ``ConcatHeads`` (Section 5.6 ablation, reference_spec Section 6.4): per frontier,
  [CNN features (256), frontier features (5)] -> Linear 261 -> 64 + ReLU, separately for
  actor and critic; the critic mean-pools and applies Linear 64 -> 64 + ReLU.
"""

from __future__ import annotations

import torch
from torch import nn

from training.policies.extractor import FrontierEncoding
from training.policies.layers import (
    RELU_GAIN,
    MaskedCrossAttention,
    TokenScorer,
    masked_mean,
    orthogonal_init,
)


def pack_tokens(tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Pack (B, K, D) tokens and their (B, K) mask into a (B, K * D + K) actor latent."""
    return torch.cat([tokens.reshape(tokens.shape[0], -1), mask.to(tokens.dtype)], dim=1)


def unpack_tokens(latent: torch.Tensor, slots: int, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Inverse of ``pack_tokens``: (B, K, D) tokens and a (B, K) bool mask."""
    tokens = latent[:, : slots * dim].reshape(latent.shape[0], slots, dim)
    return tokens, latent[:, slots * dim : slots * dim + slots] > 0.5


class _PackedHeads(nn.Module):
    """Common SB3 plumbing: unpack the features, run the structured heads, pack the latents."""

    def __init__(self, context_dim: int, token_dim: int, slots: int, embed_dim: int) -> None:
        super().__init__()
        self.context_dim = context_dim
        self.token_dim = token_dim
        self.slots = slots
        self.embed_dim = embed_dim
        self.latent_dim_pi = slots * embed_dim + slots
        self.latent_dim_vf = embed_dim
        self.critic_mlp = nn.Sequential(nn.Linear(embed_dim, embed_dim), nn.ReLU())

    def actor(self, encoding: FrontierEncoding) -> torch.Tensor:
        """(B, M, n) context-augmented frontier tokens for the scorer."""
        raise NotImplementedError

    def critic(self, encoding: FrontierEncoding) -> torch.Tensor:
        """(B, n) critic latent for the value layer."""
        raise NotImplementedError

    def _unpack(self, features: torch.Tensor) -> FrontierEncoding:
        return FrontierEncoding.unpack(features, self.context_dim, self.token_dim, self.slots)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """SB3 entry point: (actor latent, critic latent) from packed features."""
        encoding = self._unpack(features)
        return pack_tokens(self.actor(encoding), encoding.mask), self.critic(encoding)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        """SB3 entry point: the packed actor latent."""
        encoding = self._unpack(features)
        return pack_tokens(self.actor(encoding), encoding.mask)

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        """SB3 entry point: the critic latent."""
        return self.critic(self._unpack(features))

    def reset_orthogonal(self) -> None:
        """SB3-style init: sqrt(2) before ReLUs, 1 on the (linear) attention projections."""
        orthogonal_init(self, RELU_GAIN)
        for module in self.modules():
            if isinstance(module, MaskedCrossAttention):
                orthogonal_init(module, 1.0)


class AttentionHeads(_PackedHeads):
    """Actor and critic cross-attention heads (the paper's model).

    Args:
        slots: Frontier slots K of the observation space.
        embed_dim: Embedding width n (64).
        num_heads: Attention heads (4).
    """

    def __init__(self, slots: int, embed_dim: int = 64, num_heads: int = 4) -> None:
        super().__init__(embed_dim, embed_dim, slots, embed_dim)
        self.actor_attention = MaskedCrossAttention(embed_dim, num_heads)
        self.critic_attention = MaskedCrossAttention(embed_dim, num_heads)

    def actor(self, encoding: FrontierEncoding) -> torch.Tensor:
        """Frontier embeddings plus the actor's attention context (the residual)."""
        context: torch.Tensor = self.actor_attention(
            encoding.context, encoding.tokens, encoding.mask
        )
        return encoding.tokens + context.unsqueeze(1)

    def critic(self, encoding: FrontierEncoding) -> torch.Tensor:
        """Critic attention, residual, masked mean pool, Linear + ReLU."""
        context = self.critic_attention(encoding.context, encoding.tokens, encoding.mask)
        pooled = masked_mean(encoding.tokens + context.unsqueeze(1), encoding.mask)
        return self.critic_mlp(pooled)  # type: ignore[no-any-return]


class ConcatHeads(_PackedHeads):
    """No-attention ablation: map features concatenated to every frontier's features.

    Args:
        slots: Frontier slots K.
        cnn_dim: CNN feature width (256).
        feature_dim: Frontier feature width (5).
        embed_dim: Hidden width n (64).
    """

    def __init__(
        self, slots: int, cnn_dim: int = 256, feature_dim: int = 5, embed_dim: int = 64
    ) -> None:
        super().__init__(cnn_dim, feature_dim, slots, embed_dim)
        self.actor_fuse = nn.Sequential(nn.Linear(cnn_dim + feature_dim, embed_dim), nn.ReLU())
        self.critic_fuse = nn.Sequential(nn.Linear(cnn_dim + feature_dim, embed_dim), nn.ReLU())

    @staticmethod
    def _concat(encoding: FrontierEncoding) -> torch.Tensor:
        context = encoding.context.unsqueeze(1).expand(-1, encoding.tokens.shape[1], -1)
        return torch.cat([context, encoding.tokens], dim=-1)

    def actor(self, encoding: FrontierEncoding) -> torch.Tensor:
        """Per-frontier fusion of [map features, frontier features]."""
        return self.actor_fuse(self._concat(encoding))  # type: ignore[no-any-return]

    def critic(self, encoding: FrontierEncoding) -> torch.Tensor:
        """Per-frontier fusion, masked mean pool, Linear + ReLU."""
        pooled = masked_mean(self.critic_fuse(self._concat(encoding)), encoding.mask)
        return self.critic_mlp(pooled)  # type: ignore[no-any-return]


#: Logit of a padded slot inside PPO: sb3-contrib's own ``HUGE_NEG``; exp(-1e8) is 0.0.
MASKED_LOGIT = -1e8


class PackedScorer(nn.Module):
    """SB3 ``action_net``: the scoring network applied to the packed actor latent.

    Args:
        slots: Frontier slots K.
        embed_dim: Token width n (64).
    """

    def __init__(self, slots: int, embed_dim: int = 64) -> None:
        super().__init__()
        self.slots = slots
        self.embed_dim = embed_dim
        self.scorer = TokenScorer(embed_dim, embed_dim)

    def forward(self, latent_pi: torch.Tensor) -> torch.Tensor:
        """(B, K) logits, ``MASKED_LOGIT`` on padded slots (finite, see ``TokenScorer``)."""
        tokens, mask = unpack_tokens(latent_pi, self.slots, self.embed_dim)
        return self.scorer(tokens, mask, MASKED_LOGIT)  # type: ignore[no-any-return]
