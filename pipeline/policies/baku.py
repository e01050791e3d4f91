"""A BAKU-style multi-task policy over token sets (Haldar et al. 2024), as adapted in the paper.

Sequence: [task] then, for each of H steps, [tokens of view 1] ... [tokens of view V] [proprio]
[action]; a causal minGPT trunk; a deterministic MLP head on every action token predicts a chunk
of C future actions. Global (N = 1), dense (N patches) and slot (N = K) inputs enter the same way:
a standardisation per view, token and dim (statistics of the training frames, kept as buffers
in the checkpoint), a per-kind linear projection to the model width, plus learned position
embeddings over the sequence (which tell patches, views and steps apart), so no kind is favoured.
Shape legend: B batch, H history, V views, N tokens per view, D token dim, P proprio, E text dim,
W model width, L sequence length, C chunk, A action dim.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from pipeline.policies.config import BakuConfig
from pipeline.policies.normalize import token_stats

__all__ = ["BakuConfig", "BakuPolicy"]


class CausalSelfAttention(nn.Module):
    """Multi-head self-attention where token i sees tokens 0..i only (minGPT)."""

    def __init__(self, width: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, length, w = x.shape
        q, k, v = self.qkv(x).view(b, length, 3, self.heads, w // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(
            q, k, v, is_causal=True, dropout_p=self.dropout if self.training else 0.0
        )  # (B, heads, L, W / heads)
        return self.proj(y.transpose(1, 2).reshape(b, length, w))


class Block(nn.Module):
    """Pre-norm transformer block with causal self-attention (minGPT)."""

    def __init__(self, width: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(width)
        self.attn = CausalSelfAttention(width, heads, dropout)
        self.norm2 = nn.LayerNorm(width)
        self.mlp = nn.Sequential(
            nn.Linear(width, 4 * width), nn.GELU(), nn.Linear(4 * width, width), nn.Dropout(dropout)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


def masked_mse(
    pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, count: torch.Tensor | None = None
) -> torch.Tensor:
    """Mean squared error over valid (B, H, C) entries of (B, H, C, A) chunks; divided by `count`
    valid entries when given (those of the whole batch, when this is one rank's slice)."""
    err = ((pred - target) ** 2).mean(-1)
    return (err * valid).sum() / (valid.sum() if count is None else count).clamp(min=1)


class BakuPolicy(nn.Module):
    """(tokens, proprio, task embedding) -> chunks of normalised actions at every step."""

    policy_type = "baku"

    def __init__(self, cfg: BakuConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.image_proj = nn.Linear(cfg.token_dim, w) if cfg.kind != "blind" else None
        stats_shape = (cfg.views, cfg.tokens, cfg.token_dim)
        self.register_buffer("token_mean", torch.zeros(stats_shape))
        self.register_buffer("token_std", torch.ones(stats_shape))
        self.proprio_proj = nn.Linear(cfg.proprio_dim, w)
        self.task_proj = nn.Linear(cfg.text_dim, w)
        self.action_token = nn.Parameter(torch.zeros(1, 1, w))
        self.position = nn.Parameter(torch.zeros(1, cfg.length, w))
        self.drop = nn.Dropout(cfg.dropout)
        self.blocks = nn.ModuleList(Block(w, cfg.heads, cfg.dropout) for _ in range(cfg.layers))
        self.norm = nn.LayerNorm(w)
        self.head = nn.Sequential(
            nn.Linear(w, cfg.head_hidden), nn.GELU(),
            nn.Linear(cfg.head_hidden, cfg.head_hidden), nn.GELU(),
            nn.Linear(cfg.head_hidden, cfg.chunk * cfg.action_dim),
        )  # fmt: skip
        nn.init.normal_(self.position, std=0.02)
        nn.init.normal_(self.action_token, std=0.02)

    def fit_token_stats(
        self, tokens: np.ndarray, frames: np.ndarray, min_std: float = 1e-2
    ) -> None:
        """Standardise image tokens with the statistics of `tokens[frames]` ((T, V, N, D) tokens,
        the training frames' indices)."""
        mean, std = token_stats(tokens, frames, tuple(self.token_mean.shape), min_std)
        self.token_mean.copy_(mean)
        self.token_std.copy_(std)

    def sequence(
        self, tokens: torch.Tensor | None, proprio: torch.Tensor, task: torch.Tensor
    ) -> torch.Tensor:
        """(B, H, V, N, D), (B, H, P), (B, E) -> (B, L, W) input sequence."""
        b, h = proprio.shape[:2]
        parts = []
        if self.image_proj is not None:
            tokens = (tokens - self.token_mean) / self.token_std
            image = self.image_proj(tokens).flatten(2, 3)  # (B, H, V*N, W)
            parts.append(image)
        parts.append(self.proprio_proj(proprio)[:, :, None])  # (B, H, 1, W)
        parts.append(self.action_token.expand(b, h, -1)[:, :, None])
        steps = torch.cat(parts, dim=2).flatten(1, 2)  # (B, H * step_tokens, W)
        x = torch.cat([self.task_proj(task)[:, None], steps], dim=1)
        return self.drop(x + self.position)

    def forward(
        self, tokens: torch.Tensor | None, proprio: torch.Tensor, task: torch.Tensor
    ) -> torch.Tensor:
        """Predicted chunks at every step: (B, H, C, A) normalised actions."""
        x = self.sequence(tokens, proprio, task)
        for block in self.blocks:
            x = block(x)
        x = self.norm(x)
        action_at = 1 + torch.arange(self.cfg.history, device=x.device) * self.cfg.step_tokens
        action_at = action_at + self.cfg.step_tokens - 1
        out = self.head(x[:, action_at])  # (B, H, C*A)
        return out.view(*out.shape[:2], self.cfg.chunk, self.cfg.action_dim)

    def loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Masked MSE of every step's chunk (divided by the whole batch's `valid_count` if
        given)."""
        pred = self(batch.get("tokens"), batch["proprio"], batch["task"])
        return masked_mse(pred, batch["target"], batch["valid"], batch.get("valid_count"))
