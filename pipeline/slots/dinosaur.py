"""DINOSAUR (Seitzer et al. 2023): slot attention over frozen patch features, an MLP decoder that
reconstructs the features from each slot broadcast over positions, mixed by per-slot alpha masks.

`Dinosaur.forward(features)` -> {"slots", "masks" (grouping attention), "decoder_masks",
"reconstruction"}; `loss(batch)` -> (loss, logs), the feature reconstruction MSE.
Shape legend: B batch, N patches, D backbone feature dim, K slots, S slot dim.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.errors import InputError
from pipeline.slots.config import Layout, SlotArch
from pipeline.slots.slot_attention import MLP, SlotAttention, build_initializer, kmeans_init


def top_k_logits(alpha: torch.Tensor, grouping: torch.Tensor, k: int) -> torch.Tensor:
    """(B, K, N) alpha logits -> the same with every slot outside each patch's `k` largest
    grouping masks at -inf (FT-DINOSAUR's top-k decoding: a patch is decoded from those slots
    only, so the decoder's masks stay inside the grouping's). No gradient through the choice."""
    chosen = grouping.detach().topk(k, dim=1).indices  # (B, k, N)
    keep = torch.zeros_like(alpha, dtype=torch.bool).scatter_(1, chosen, True)
    return alpha.masked_fill(~keep, float("-inf"))


class MLPDecoder(nn.Module):
    """(B, K, S) -> reconstruction (B, N, D), masks (B, K, N): each slot decoded everywhere, or,
    with `top_k` and the grouping masks, at the patches where it is among the top k."""

    def __init__(
        self,
        slot_dim: int,
        out_dim: int,
        hidden: tuple[int, ...],
        n_patches: int,
        top_k: int = 0,
    ) -> None:
        super().__init__()
        self.out_dim, self.top_k = out_dim, top_k
        self.mlp = MLP(slot_dim, out_dim + 1, hidden)
        self.pos_emb = nn.Parameter(torch.randn(1, 1, n_patches, slot_dim) * slot_dim**-0.5)

    def forward(
        self, slots: torch.Tensor, grouping: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """(B, K, S) slots [, (B, K, N) grouping masks, needed with `top_k`] -> reconstruction,
        masks."""
        # The first Linear of (slot + pos) is Linear(slot) + W pos: no (B, K, N, S) sum is built.
        first, rest = self.mlp.layers[0], self.mlp.layers[1:]
        x = first(slots)[:, :, None, :] + nn.functional.linear(
            self.pos_emb, first.weight
        )  # (B, K, N, H)
        recons, alpha = rest(x).split((self.out_dim, 1), dim=-1)
        logits = alpha.squeeze(-1)  # (B, K, N)
        if self.top_k:
            if grouping is None:
                raise InputError("top-k decoding needs the grouping masks")
            logits = top_k_logits(logits, grouping, self.top_k)
        masks = logits.softmax(dim=1)  # (B, K, N), sums to one over slots
        recon = torch.einsum("bkn,bknd->bnd", masks, recons)
        return {"reconstruction": recon, "masks": masks}


def normalize_features(
    features: torch.Tensor, mean: torch.Tensor, std: torch.Tensor, patch_norm: bool
) -> torch.Tensor:
    """(.., D) raw -> (x - mean) / std, then, with `patch_norm`, each vector scaled to norm sqrt(D)
    (the reconstruction becomes a cosine loss: patches weigh the same whatever their magnitude)."""
    x = (features - mean) / std
    return nn.functional.normalize(x, dim=-1) * x.shape[-1] ** 0.5 if patch_norm else x


class InputMLP(nn.Module):
    """VIDEOSAUR's feature input transform (LayerNorm, Linear, ReLU, Linear): (.., D) -> (.., F)."""

    def __init__(self, inp: int, out: int, hidden: int) -> None:
        super().__init__()
        self.mlp = MLP(inp, out, (hidden,), layer_norm=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(x)


def grouping(
    cfg: SlotArch, feat_dim: int, layout: Layout
) -> tuple[nn.Module, InputMLP, SlotAttention]:
    """The initializer, input MLP and slot attention that DINOSAUR and VIDEOSAUR share."""
    initializer = build_initializer(cfg.init, cfg.n_slots, cfg.slot_dim)
    proj_hidden = layout.proj_hidden or 2 * max(feat_dim, cfg.feature_dim)
    project = InputMLP(feat_dim, cfg.feature_dim, proj_hidden)
    attention = SlotAttention(
        cfg.feature_dim,
        cfg.slot_dim,
        hidden_dim=layout.mlp_hidden,
        iters=cfg.iters,
        straight_through=cfg.straight_through,
        use_mlp=cfg.slot_mlp,
        norm_hidden=cfg.gru_normed_hidden,
    )
    return initializer, project, attention


class SlotModel(nn.Module):
    """What DINOSAUR and VIDEOSAUR share: their config, sizes and feature normalisation (the
    channel statistics are buffers, set before training and kept in the checkpoint)."""

    def __init__(self, cfg: SlotArch, feat_dim: int, n_patches: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.n_slots, self.n_patches, self.feat_dim = cfg.n_slots, n_patches, feat_dim
        self.register_buffer("feature_mean", torch.zeros(feat_dim))
        self.register_buffer("feature_std", torch.ones(feat_dim))
        self.patch_norm = cfg.patch_norm

    def normalize(self, features: torch.Tensor) -> torch.Tensor:
        """Raw backbone features -> the standardised ones the model groups and reconstructs."""
        return normalize_features(features, self.feature_mean, self.feature_std, self.patch_norm)


class Dinosaur(SlotModel):
    """Initializer -> input MLP -> slot attention -> MLP decoder, over (B, N, D) features.

    Args:
        cfg: the architecture (a `SlotArch`, or the whole `PretrainConfig`).
        feat_dim: D of the backbone features (the reconstruction target).
        n_patches: N.
        layout: widths a released checkpoint fixes; derived from `cfg` when None.
    """

    def __init__(
        self, cfg: SlotArch, feat_dim: int, n_patches: int, layout: Layout | None = None
    ) -> None:
        super().__init__(cfg, feat_dim, n_patches)
        self.initializer, self.project, self.grouper = grouping(cfg, feat_dim, layout or Layout())
        hidden = (cfg.decoder_hidden,) * cfg.decoder_layers
        self.decoder = MLPDecoder(cfg.slot_dim, feat_dim, hidden, n_patches, cfg.decoder_top_k)

    def group(
        self,
        features: torch.Tensor,
        init: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> dict[str, torch.Tensor]:
        """(B, N, D) raw features -> {"slots": (B, K, S), "masks": (B, K, N)}; `init` overrides the
        initializer."""
        normed = self.normalize(features)
        inputs = self.project(normed)  # (B, N, S)
        if init is None and self.cfg.init == "kmeans":
            init = kmeans_init(normed, inputs, self.n_slots)
        elif init is None:
            init = self.initializer(len(features), generator)
        return self.grouper(init, inputs)

    def forward(
        self, features: torch.Tensor, generator: torch.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        """(B, N, D) raw -> slots, grouping masks, decoder masks (B, K, N), reconstruction and its
        target (the normalised features, (B, N, D))."""
        out = self.group(features, generator=generator)
        dec = self.decoder(out["slots"], out["masks"])
        return {
            **out,
            "decoder_masks": dec["masks"],
            "reconstruction": dec["reconstruction"],
            "target": self.normalize(features),
        }

    def loss(self, batch: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """(B, 1, N, D) or (B, N, D) features -> feature reconstruction MSE."""
        features = batch[:, 0] if batch.ndim == 4 else batch
        out = self(features)
        mse = (out["reconstruction"] - out["target"]).pow(2).mean()
        peak = float(out["decoder_masks"].detach().max(dim=1).values.mean())
        return mse, {"loss": mse.item(), "mse": mse.item(), "mask_max": peak}
