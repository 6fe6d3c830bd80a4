"""Building blocks of the frontier policy (paper Table 1), batched over padded frontiers.

Every block works on a batch of ``B`` observations with ``M`` frontier slots each, padded
slots flagged by a boolean ``mask`` (True = a real frontier). Nothing loops over samples or
frontiers in Python, so the same code runs the PPO minibatch, the rollout step and the
exported ONNX graph.

Source: "Cross-attention frontier selection" paper, Section 4 and Table 1; the reference
code's real network is described in ``shared/reference_spec.md`` Section 6.1.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from flightstack.core.errors import ConfigError

#: Conv stack of the map feature extractor: (out_channels, kernel, stride), Table 1.
CNN_LAYERS: tuple[tuple[int, int, int], ...] = ((32, 8, 4), (64, 4, 2), (128, 3, 2))

#: Gain of the orthogonal init of a layer followed by a ReLU (SB3 / openai baselines).
RELU_GAIN = math.sqrt(2.0)


def conv_output_side(size: int) -> int:
    """Side of the last feature map of the CNN for a ``size`` x ``size`` input.

    Args:
        size: Input side S, cells.

    Returns:
        The spatial side after the three convolutions (11 for S = 200).

    Raises:
        ConfigError: When the input is too small for the kernels (S < 36).
    """
    side = size
    for _, kernel, stride in CNN_LAYERS:
        side = (side - kernel) // stride + 1
        if side < 1:
            raise ConfigError(f"map side {size} is too small for the CNN; need at least 36 cells")
    return side


def orthogonal_init(module: nn.Module, gain: float) -> None:
    """Orthogonal weights with ``gain`` and zero biases on every Linear/Conv2d in ``module``.

    Args:
        module: The module whose Linear and Conv2d layers are re-initialised (recursively).
        gain: Scaling gain of the orthogonal matrices.
    """
    for layer in module.modules():
        if isinstance(layer, nn.Linear | nn.Conv2d):
            nn.init.orthogonal_(layer.weight, gain=gain)
            if layer.bias is not None:
                nn.init.zeros_(layer.bias)


class MapCnn(nn.Module):
    """The shared map feature extractor: three ReLU convolutions, Flatten, Linear + ReLU.

    The input is the raw 0..255 map (uint8 or float); it is divided by 255 here, inside the
    network, so that the exported graph consumes the encoder's ``map_u8`` unchanged.

    With ``bf16_training`` the convolutions and the big Linear run under bfloat16 autocast
    while the module is in training mode with autograd on (the PPO update; about 2x faster
    on CPUs with AMX/AVX-512-BF16), and in float32 otherwise (rollouts, evaluation, export).

    Args:
        in_channels: Map channels (5: free, occupied, unknown, frontiers, agent).
        size: Map side S, cells; the Flatten size is computed from it (15,488 for S = 200).
        out_dim: Output features (256 in Table 1).
        bf16_training: Use bfloat16 autocast in the update (see above).
    """

    def __init__(
        self, in_channels: int, size: int, out_dim: int = 256, bf16_training: bool = False
    ) -> None:
        super().__init__()
        self.bf16_training = bf16_training
        self.in_channels = in_channels
        self.size = size
        side = conv_output_side(size)
        layers: list[nn.Module] = []
        channels = in_channels
        for out_channels, kernel, stride in CNN_LAYERS:
            layers += [nn.Conv2d(channels, out_channels, kernel, stride), nn.ReLU()]
            channels = out_channels
        self.convs = nn.Sequential(*layers, nn.Flatten())
        self.flat_dim = channels * side * side
        self.linear = nn.Sequential(nn.Linear(self.flat_dim, out_dim), nn.ReLU())
        self.out_dim = out_dim

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        """Map features.

        Args:
            grid: (B, C, S, S) map, values 0..255 (any numeric dtype).

        Returns:
            (B, out_dim) float32 features.
        """
        x = grid.to(torch.float32) * (1.0 / 255.0)
        if self.bf16_training and self.training and torch.is_grad_enabled():
            with torch.autocast(x.device.type, dtype=torch.bfloat16):
                features = self.linear(self.convs(x))
            return features.to(torch.float32)  # type: ignore[no-any-return]
        return self.linear(self.convs(x))  # type: ignore[no-any-return]


class MaskedCrossAttention(nn.Module):
    """Multi-head attention of one query token over a padded set of key/value tokens.

    Equivalent to ``nn.MultiheadAttention(embed_dim, num_heads, batch_first=True)`` with a
    length-1 query and ``key_padding_mask = ~mask`` (same 16,640 parameters for 64/4), but
    written out so that (a) a row with no valid key gives a zero context instead of the NaN
    torch returns, and (b) the ONNX export is plain MatMul/Softmax with no fused kernel.

    Args:
        embed_dim: Token width n (64).
        num_heads: Number of heads (4); must divide ``embed_dim``.
    """

    def __init__(self, embed_dim: int, num_heads: int) -> None:
        super().__init__()
        if num_heads < 1 or embed_dim % num_heads != 0:
            raise ConfigError(f"num_heads {num_heads} must divide embed_dim {embed_dim}")
        self.embed_dim = embed_dim
        self.num_heads = num_heads
        self.head_dim = embed_dim // num_heads
        self.q_proj = nn.Linear(embed_dim, embed_dim)
        self.k_proj = nn.Linear(embed_dim, embed_dim)
        self.v_proj = nn.Linear(embed_dim, embed_dim)
        self.out_proj = nn.Linear(embed_dim, embed_dim)

    def forward(
        self, query: torch.Tensor, tokens: torch.Tensor, mask: torch.Tensor
    ) -> torch.Tensor:
        """Attend from ``query`` to the valid ``tokens``.

        Args:
            query: (B, D) query embedding (the map embedding).
            tokens: (B, M, D) key/value embeddings (the frontier embeddings).
            mask: (B, M) bool, True for a valid token.

        Returns:
            (B, D) context vector; exactly zero for a row without any valid token.
        """
        batch, slots = tokens.shape[0], tokens.shape[1]
        heads, head_dim = self.num_heads, self.head_dim
        q = self.q_proj(query).reshape(batch, heads, 1, head_dim)
        k = self.k_proj(tokens).reshape(batch, slots, heads, head_dim).transpose(1, 2)
        v = self.v_proj(tokens).reshape(batch, slots, heads, head_dim).transpose(1, 2)
        scores = torch.matmul(q, k.transpose(-1, -2)) * (1.0 / math.sqrt(head_dim))
        has_any = mask.any(dim=1, keepdim=True)
        # A row with every key masked would softmax over all -inf (NaN); let it attend to its
        # padding instead and zero its context below.
        key_ok = (mask | ~has_any).reshape(batch, 1, 1, slots)
        scores = scores.masked_fill(~key_ok, float("-inf"))
        weights = torch.softmax(scores, dim=-1)
        context = torch.matmul(weights, v).reshape(batch, heads * head_dim)
        return self.out_proj(context) * has_any.to(context.dtype)  # type: ignore[no-any-return]


def masked_mean(tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of the valid tokens of each row (zero for a row without any).

    Args:
        tokens: (B, M, D) tokens.
        mask: (B, M) bool, True for a valid token.

    Returns:
        (B, D) mean over the valid tokens.
    """
    weights = mask.to(tokens.dtype).unsqueeze(-1)
    total = (tokens * weights).sum(dim=1)
    count = weights.sum(dim=1).clamp(min=1.0)
    return total / count


class TokenScorer(nn.Module):
    """The scoring network: Linear + ReLU, Linear -> one logit per frontier; padding at -inf.

    Args:
        embed_dim: Token width n (64).
        hidden_dim: Hidden width (64).
    """

    def __init__(self, embed_dim: int = 64, hidden_dim: int = 64) -> None:
        super().__init__()
        self.hidden = nn.Sequential(nn.Linear(embed_dim, hidden_dim), nn.ReLU())
        self.out = nn.Linear(hidden_dim, 1)

    def forward(
        self, tokens: torch.Tensor, mask: torch.Tensor, fill: float = float("-inf")
    ) -> torch.Tensor:
        """Score every frontier.

        Args:
            tokens: (B, M, D) context-augmented frontier embeddings.
            mask: (B, M) bool, True for a valid frontier.
            fill: Logit of a masked slot: ``-inf`` (exported graph) or a large finite
                negative (the SB3 distribution, which must stay finite even for a row with
                no valid slot).

        Returns:
            (B, M) logits, ``fill`` exactly where ``mask`` is False.
        """
        logits: torch.Tensor = self.out(self.hidden(tokens)).squeeze(-1)
        return logits.masked_fill(~mask, fill)

    def reset_orthogonal(self) -> None:
        """SB3-style init: sqrt(2) on the hidden layer, 0.01 on the output layer."""
        orthogonal_init(self.hidden, RELU_GAIN)
        orthogonal_init(self.out, 0.01)
