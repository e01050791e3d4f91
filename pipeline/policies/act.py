"""ACT (Zhao et al. 2023) over frozen feature tokens: LeRobot's own `ACT` network, its camera
backbone replaced by the cached tokens, as the study adapted it for its real-robot track.

LeRobot builds the network (CVAE encoder, transformer encoder-decoder, action head); here only
its image path changes. Every view's tokens are standardised (statistics of the training frames,
buffers in the checkpoint), laid side by side as one feature map, as the original ACT put its
cameras side by side, and projected by a 1x1 convolution to the model width:
- dense: the (h, w) patch grid of each view, with ACT's 2-D sine positions;
- global and slots: a 1 x (V * N) row of tokens with learned 1-D positions (slots have no grid);
- blind: no image input.
The instruction's embedding enters as ACT's `observation.environment_state` token, the proprio as
its `observation.state` token. Loss: L1 over the valid chunk entries plus kl_weight * KL.
Shape legend: B batch, H history (1), V views, N tokens, D token dim, h x w a view's grid,
P proprio, E text dim, W model width, C chunk, A action.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
from torch import nn

from pipeline.policies.config import ActArch, ActConfig
from pipeline.policies.normalize import token_stats

__all__ = ["ActConfig", "ActPolicy"]

STATE, TASK, ACTION = "observation.state", "observation.environment_state", "action"
IMAGE = "observation.images.tokens"


def view_grid(kind: str, tokens: int) -> tuple[int, int]:
    """(h, w) of one view's tokens: a square patch grid for dense, else a row of N."""
    side = math.isqrt(tokens)
    return (side, side) if kind == "dense" and side * side == tokens else (1, tokens)


class TokenMap(nn.Module):
    """Stands in for ACT's ResNet: its input is already the feature map."""

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"feature_map": x}


class LearnedPositions(nn.Module):
    """Learned 1-D positions for a 1 x L row of tokens, in the layout of ACT's 2-D sine module."""

    def __init__(self, width: int, length: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.randn(1, width, 1, length) * 0.02)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, D, 1, L) feature map -> (1, W, 1, L) positions."""
        return self.weight


def lerobot_config(cfg: ActConfig):  # noqa: ANN201 (lerobot's ACTConfig, imported lazily)
    """LeRobot's `ACTConfig` for our shapes: the token map as one image input of (D, h, V*w)."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig as LeRobotACTConfig

    inputs = {STATE: PolicyFeature(FeatureType.STATE, (cfg.proprio_dim,)),
              TASK: PolicyFeature(FeatureType.ENV, (cfg.text_dim,))}  # fmt: skip
    if cfg.kind != "blind":
        h, w = view_grid(cfg.kind, cfg.tokens)
        inputs[IMAGE] = PolicyFeature(FeatureType.VISUAL, (cfg.token_dim, h, cfg.views * w))
    arch = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(ActArch)}  # LeRobot's names
    return LeRobotACTConfig(
        input_features=inputs,
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (cfg.action_dim,))},
        pretrained_backbone_weights=None, device="cpu", **arch,
    )  # fmt: skip


class ActPolicy(nn.Module):
    """(tokens, proprio, task embedding) -> a chunk of normalised actions, as LeRobot's ACT."""

    policy_type = "act"

    def __init__(self, cfg: ActConfig) -> None:
        super().__init__()
        from lerobot.policies.act.modeling_act import ACT

        self.cfg = cfg
        self.act = ACT(lerobot_config(cfg))
        if cfg.kind != "blind":
            self.act.backbone = TokenMap()
            self.act.encoder_img_feat_input_proj = nn.Conv2d(cfg.token_dim, cfg.dim_model, 1)
            if cfg.kind != "dense":
                self.act.encoder_cam_feat_pos_embed = LearnedPositions(
                    cfg.dim_model, cfg.views * cfg.tokens
                )
        stats_shape = (cfg.views, cfg.tokens, cfg.token_dim)
        self.register_buffer("token_mean", torch.zeros(stats_shape))
        self.register_buffer("token_std", torch.ones(stats_shape))

    def fit_token_stats(
        self, tokens: np.ndarray, frames: np.ndarray, min_std: float = 1e-2
    ) -> None:
        """Standardise image tokens with the statistics of `tokens[frames]` (as BAKU's)."""
        mean, std = token_stats(tokens, frames, tuple(self.token_mean.shape), min_std)
        self.token_mean.copy_(mean)
        self.token_std.copy_(std)

    def inputs(
        self, tokens: torch.Tensor | None, proprio: torch.Tensor, task: torch.Tensor
    ) -> dict:
        """(B, 1, V, N, D), (B, 1, P), (B, E) -> ACT's batch of its current step."""
        batch = {STATE: proprio[:, -1], TASK: task}
        if self.cfg.kind != "blind":
            x = (tokens[:, -1] - self.token_mean) / self.token_std  # (B, V, N, D)
            b, v, n, d = x.shape
            h, w = view_grid(self.cfg.kind, n)
            grid = x.view(b, v, h, w, d).permute(0, 4, 2, 1, 3).reshape(b, d, h, v * w)
            batch["observation.images"] = [grid]  # (B, D, h, V*w): the views side by side
        return batch

    def forward(
        self, tokens: torch.Tensor | None, proprio: torch.Tensor, task: torch.Tensor
    ) -> torch.Tensor:
        """The chunk of the current step: (B, 1, C, A) normalised actions (latent at its mean)."""
        actions, _ = self.act(self.inputs(tokens, proprio, task))
        return actions[:, None]

    def loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """L1 over the valid (B, 1, C) entries plus kl_weight * KL (the VAE only in training);
        divided by the whole batch's `valid_count` and `batch_total` on one rank's slice."""
        inputs = self.inputs(batch.get("tokens"), batch["proprio"], batch["task"])
        valid = batch["valid"][:, -1]  # (B, C)
        inputs[ACTION], inputs["action_is_pad"] = batch["target"][:, -1], ~valid.bool()
        actions, (mu, log_sigma_x2) = self.act(inputs)
        count = batch.get("valid_count", valid.sum()).clamp(min=1)
        err = (actions - inputs[ACTION]).abs().mean(-1)  # (B, C)
        loss = (err * valid).sum() / count
        if mu is not None:
            total = batch.get("batch_total", len(mu))
            kld = (-0.5 * (1 + log_sigma_x2 - mu.pow(2) - log_sigma_x2.exp())).sum(-1)
            loss = loss + self.cfg.kl_weight * kld.sum() / total
        return loss
