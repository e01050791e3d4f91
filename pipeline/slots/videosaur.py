"""VIDEOSAUR (Zadaianchuk et al. 2023): DINOSAUR for video.

Per frame t: a corrector (slot attention) refines slots initialised from the predictor's output
at t-1 (from the initializer at t = 0); a transformer predictor maps them to the initial slots of
t+1; a SlotMixer decoder (Sajjadi et al. 2022: an allocator transformer lets every position attend
to the slots, a softmax over slots mixes them, an MLP renders the mix) decodes each frame. The loss
is the temporal similarity loss -- the decoder predicts, for each patch of t, the softmax affinity
of its feature to every patch of t+1 -- plus a weighted feature reconstruction loss.
`step` runs one frame; `forward` runs a clip as a loop over `step`, so frame-by-frame equals
the whole clip. Parameter names follow VIDEOSAUR's, for mapping released checkpoints.
Shape legend: B batch, T time, N patches, D backbone dim, K slots, S slot dim, E embed dim.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from pipeline.errors import InputError
from pipeline.slots.config import Layout, SlotArch
from pipeline.slots.dinosaur import MLPDecoder, SlotModel, grouping
from pipeline.slots.slot_attention import MLP


class Attention(nn.Module):
    """Multi-head attention with a query projection `q` and a joint key-value projection `kv`.

    `logit_scale` multiplies query-key dots; None is the usual head_dim ** -0.5.
    """

    def __init__(
        self, dim: int, heads: int, kv_dim: int | None = None, logit_scale: float | None = None
    ) -> None:
        super().__init__()
        if dim % heads:
            raise InputError(f"dim {dim} must divide by heads {heads}")
        self.heads, self.head_dim = heads, dim // heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(kv_dim or dim, 2 * dim)
        self.out_proj = nn.Linear(dim, dim)
        self.logit_scale = self.head_dim**-0.5 if logit_scale is None else logit_scale

    def forward(self, x: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        q = self.q(x).view(b, n, self.heads, self.head_dim).transpose(1, 2)
        k, v = (
            self.kv(memory)
            .view(b, memory.shape[1], 2, self.heads, self.head_dim)
            .permute(2, 0, 3, 1, 4)
        )
        attn = (q @ k.transpose(-2, -1) * self.logit_scale).softmax(dim=-1)
        return self.out_proj((attn @ v).transpose(1, 2).reshape(b, n, d))


class Block(nn.Module):
    """Pre-norm transformer block; attends to `memory` when given (cross), else to itself."""

    def __init__(
        self,
        dim: int,
        heads: int,
        hidden: int,
        kv_dim: int | None = None,
        logit_scale: float | None = None,
    ) -> None:
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.self_attn = Attention(dim, heads, kv_dim, logit_scale)
        self.linear1, self.linear2 = nn.Linear(dim, hidden), nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None) -> torch.Tensor:
        h = self.norm1(x)
        x = x + self.self_attn(h, h if memory is None else memory)
        return x + self.linear2(F.relu(self.linear1(self.norm2(x))))


class Transformer(nn.Module):
    """A stack of `Block`s: (B, L, E) [, memory (B, M, kv_dim)] -> (B, L, E)."""

    def __init__(
        self,
        dim: int,
        layers: int,
        heads: int,
        hidden: int,
        kv_dim: int | None = None,
        logit_scale: float | None = None,
    ) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(
            Block(dim, heads, hidden, kv_dim, logit_scale) for _ in range(layers)
        )

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None) -> torch.Tensor:
        for block in self.blocks:
            x = block(x, memory)
        return x


class SlotMixerDecoder(nn.Module):
    """(B, K, S) -> reconstruction (B, N, out_dim), masks (B, K, N).

    Positions (learned embeddings) attend to the slots through the allocator; each position's
    query scores the slots, a softmax over slots mixes them (the masks), and the renderer MLP
    decodes the mixed slot plus the position embedding.
    """

    def __init__(
        self,
        slot_dim: int,
        out_dim: int,
        embed_dim: int,
        n_patches: int,
        allocator_layers: int = 2,
        heads: int = 4,
        hidden: int = 512,
        logit_scale: float | None = None,
        renderer_dims: tuple[int, ...] | None = None,
        norms: bool = False,
    ) -> None:
        super().__init__()
        # VIDEOSAUR's `use_layer_norms`: LayerNorms on the allocator's memory and on the inputs
        # of to_q / to_k; the slots are mixed raw either way
        norm = (lambda dim: nn.LayerNorm(dim)) if norms else (lambda dim: nn.Identity())
        self.norm_memory, self.norm_q, self.norm_k = norm(slot_dim), norm(embed_dim), norm(slot_dim)
        self.allocator = Transformer(
            embed_dim, allocator_layers, heads, hidden, slot_dim, logit_scale
        )
        att = max(embed_dim, slot_dim)
        self.to_q = nn.Linear(embed_dim, att, bias=False)
        self.to_k = nn.Linear(slot_dim, att, bias=False)
        self.scale = att**-0.5
        self.pos_emb = nn.Parameter(torch.randn(1, n_patches, embed_dim) * embed_dim**-0.5)
        dims = renderer_dims or (hidden,) * 3
        self.renderer = MLP(slot_dim, dims[-1], dims[:-1])
        self.output_transform = nn.Linear(dims[-1], out_dim)
        if embed_dim != slot_dim:
            raise InputError(
                f"pos_embed 'add' needs embed_dim == slot_dim, got {embed_dim}, {slot_dim}"
            )

    def forward(self, slots: torch.Tensor) -> dict[str, torch.Tensor]:
        pos = self.pos_emb.expand(len(slots), -1, -1)
        queries = self.allocator(pos, memory=self.norm_memory(slots))
        q, k = self.to_q(self.norm_q(queries)), self.to_k(self.norm_k(slots))
        dots = torch.einsum("bne,bke->bnk", q, k) * self.scale
        attn = dots.softmax(dim=-1)  # (B, N, K)
        mixed = torch.einsum("bnk,bks->bns", attn, slots) + pos
        recon = self.output_transform(F.relu(self.renderer(mixed)))
        return {"reconstruction": recon, "masks": attn.transpose(1, 2)}


def similarity_target(
    features: torch.Tensor, temperature: float, threshold: float = -1.0
) -> torch.Tensor:
    """(B, T, N, D) -> (B, T-1, N, N): softmax over j of cos(x_t[i], x_{t+1}[j]) / temperature,
    where similarities below `threshold` are left out (-inf) and a row with none left is uniform,
    as VIDEOSAUR's target transform does; the default -1 leaves nothing out."""
    x = F.normalize(features, dim=-1)
    dots = torch.einsum("btnd,btmd->btnm", x[:, :-1], x[:, 1:])
    logits = dots.masked_fill(dots < threshold, float("-inf")) / temperature
    empty = torch.isinf(logits).all(dim=-1, keepdim=True)
    return logits.masked_fill(empty, 0.0).softmax(dim=-1)


def temporal_similarity_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Cross-entropy between predicted affinity logits (B, T-1, N, N) and the target rows."""
    return -(target * logits.log_softmax(dim=-1)).sum(-1).mean()


class Videosaur(SlotModel):
    """Initializer -> input MLP -> (corrector, predictor) scanned over time -> SlotMixer decoder.

    The decoder's output per position is [D reconstructed features | N affinity logits to t+1].
    Built from `cfg` (a `SlotArch` or the whole `PretrainConfig`) as `Dinosaur` is, plus the
    predictor, the decoder (`auto` and `slotmixer`: SlotMixer; `mlp`: DINOSAUR's, per-slot alpha
    masks) and the loss weights; `layout` rebuilds a released checkpoint's widths. With
    `cfg.predictor_norm` a LayerNorm on the predictor's output (SAVi's post-norm predictor) keeps
    the state handed to the next frame at its scale however long the episode.
    """

    def __init__(
        self, cfg: SlotArch, feat_dim: int, n_patches: int, layout: Layout | None = None
    ) -> None:
        super().__init__(cfg, feat_dim, n_patches)
        layout = layout or Layout()
        self.sim_temperature, self.featrec_weight = cfg.sim_temperature, cfg.featrec_weight
        self.sim_weight, self.sim_threshold = cfg.sim_weight, cfg.sim_threshold
        self.sim_target = cfg.sim_target
        self.iters, self.first_iters = cfg.iters, cfg.first_iters or cfg.iters
        self.initializer, self.project, self.corrector = grouping(cfg, feat_dim, layout)
        s, scale = cfg.slot_dim, layout.logit_scale
        self.predictor = Transformer(
            s, cfg.predictor_layers, cfg.predictor_heads, cfg.predictor_hidden, logit_scale=scale
        )
        self.predictor_norm = nn.LayerNorm(s) if cfg.predictor_norm else nn.Identity()
        out_dim = layout.out_dim or feat_dim + n_patches
        renderer = (cfg.renderer_hidden,) * 3 if cfg.renderer_hidden else None
        if cfg.decoder == "mlp":
            hidden = (cfg.decoder_hidden,) * cfg.decoder_layers
            self.decoder = MLPDecoder(s, out_dim, hidden, n_patches, cfg.decoder_top_k)
        elif cfg.decoder in ("auto", "slotmixer"):
            self.decoder = SlotMixerDecoder(
                s, out_dim, s, n_patches, cfg.allocator_layers, cfg.predictor_heads,
                cfg.decoder_hidden, scale, layout.renderer_dims or renderer, cfg.mixer_norms,
            )  # fmt: skip
        else:
            raise InputError(f"unknown VIDEOSAUR decoder {cfg.decoder!r}; known: mlp, slotmixer")

    def step(
        self,
        features: torch.Tensor,
        state: torch.Tensor | None,
        generator: torch.Generator | None = None,
        first: bool | None = None,
    ) -> dict[str, torch.Tensor]:
        """One frame: (B, N, D) raw features (any keys after the D are ignored), predicted slots
        of t-1 (B, K, S) or None ->
        {"slots", "masks" (B, K, N), "predicted" (the next frame's initial slots)}. `first`
        (default: `state is None`) runs the first frame's iterations, from initial slots given
        as `state` or drawn here."""
        first = state is None if first is None else first
        features = features[..., : self.feat_dim]
        init = self.initializer(len(features), generator) if state is None else state
        iters = self.first_iters if first else self.iters
        out = self.corrector(init, self.project(self.normalize(features)), iters)
        return {**out, "predicted": self.predictor_norm(self.predictor(out["slots"]))}

    def forward(
        self, clip: torch.Tensor, generator: torch.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        """(B, T, N, D) raw (or (B, T, N, D + Dk): the last block's keys after the features) ->
        slots (B, T, K, S), masks and decoder_masks (B, T, K, N), reconstruction (B, T, N, D),
        affinity logits (B, T, N, N), and what the similarity target compares (`similar`)."""
        clip, keys = clip[..., : self.feat_dim], clip[..., self.feat_dim :]
        state, steps = None, []
        for t in range(clip.shape[1]):
            out = self.step(clip[:, t], state, generator)
            steps.append(out)
            state = out["predicted"]
        slots = torch.stack([s["slots"] for s in steps], 1)
        b, t, k, s = slots.shape
        masks = torch.stack([s["masks"] for s in steps], 1)  # (B, T, K, N)
        flat = slots.reshape(b * t, k, s)
        if isinstance(self.decoder, MLPDecoder):  # top-k decoding reads the grouping masks
            dec = self.decoder(flat, masks.reshape(b * t, k, -1))
        else:
            dec = self.decoder(flat)
        recon, logits = (
            dec["reconstruction"]
            .reshape(b, t, self.n_patches, -1)
            .split((self.feat_dim, self.n_patches), dim=-1)
        )
        return {
            "slots": slots,
            "masks": masks,
            "decoder_masks": dec["masks"].reshape(b, t, k, -1),
            "reconstruction": recon,
            "affinity_logits": logits,
            "target": self.normalize(clip),
            "similar": self._similar(clip, keys),
        }

    def _similar(self, clip: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
        """(B, T, N, .) what the temporal similarity target compares between frames."""
        if self.sim_target == "features":
            return self.normalize(clip)
        if keys.shape[-1] == 0:
            raise InputError("sim_target: keys needs the backbone's attention keys beside the "
                             "features (a backbone built with keys=True)")  # fmt: skip
        return keys

    def loss(self, batch: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """(B, T, N, D) clips -> sim_weight * temporal similarity CE + featrec_weight * feature MSE
        (T = 1, single frames: the MSE term alone)."""
        out = self(batch)
        target = similarity_target(out["similar"], self.sim_temperature, self.sim_threshold)
        timesim = (
            temporal_similarity_loss(out["affinity_logits"][:, :-1], target)
            if batch.shape[1] > 1
            else batch.new_zeros(())  # single frames (the image phase): no next frame to match
        )
        mse = (out["reconstruction"] - out["target"]).pow(2).mean()
        loss = self.sim_weight * timesim + self.featrec_weight * mse
        peak = float(out["decoder_masks"].detach().max(dim=2).values.mean())
        return loss, {
            "loss": loss.item(),
            "timesim": timesim.item(),
            "mse": mse.item(),
            "mask_max": peak,
        }
