"""Released DINOSAUR / VIDEOSAUR checkpoints (martius-lab/videosaur, PyTorch Lightning `.ckpt`)
mapped onto our modules.

Their layout (`ckpt["state_dict"]`): `initializer.{mean,log_std}` or `initializer.slots`;
`encoder[.module].backbone.model.*` (the timm ViT) and `encoder[.module].output_transform.layers.*`
(the input MLP); `processor[.module].corrector.*` (slot attention, the same names as ours);
`processor.module.predictor.blocks.i.*` (VIDEOSAUR); `decoder[.module].mlp.layers.*` + `pos_emb`
(MLP decoder) or `decoder.module.{allocator.blocks.i.*,to_q,to_k,pos_emb,renderer.layers.*,
output_transform}` (SlotMixer). `.module.` appears in video models (their MapOverTime/ScanOverTime
wrappers). Their self-attention packs q, k, v into `self_attn.qkv`; we split it into `q` and `kv`.
Their attention multiplies logits by sqrt(head_dim) (`q / head_dim ** -0.5`); we rebuild that.
The number of slots and iterations are not stored in the weights: they come from the caller.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import torch

from pipeline.encoders.safe_load import load_checkpoint_file
from pipeline.errors import UnknownNameError
from pipeline.slots.config import Layout, SlotArch
from pipeline.slots.dinosaur import Dinosaur
from pipeline.slots.videosaur import Videosaur

RENAMES = (
    (r"^encoder\.(module\.)?output_transform\.", "project.mlp."),
    (r"^processor\.(module\.)?corrector\.", "<grouper>."),
    (r"^processor\.module\.predictor\.", "predictor."),
    (r"^decoder\.(module\.)?", "decoder."),
    (r"^initializer\.", "initializer."),
)
BACKBONE = re.compile(r"^encoder\.(module\.)?backbone\.model\.")


def read_lightning_state(path: str | Path) -> dict[str, torch.Tensor]:
    """The tensors of a Lightning checkpoint (or of a plain state dict file).

    Read with `weights_only=True` and no extra classes: the released checkpoints hold tensors,
    numbers, strings and plain containers only (their modules save no hyper-parameters).
    """
    ckpt = load_checkpoint_file(path)
    state = ckpt.get("state_dict", ckpt) if isinstance(ckpt, dict) else ckpt
    return {k: v for k, v in state.items() if isinstance(v, torch.Tensor)}


def map_state(
    state: dict[str, torch.Tensor], video: bool
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """(their state) -> (our slot-model state, the backbone's timm state); unknown keys raise."""
    grouper = "corrector" if video else "grouper"
    ours, backbone = {}, {}
    for key, value in state.items():
        if BACKBONE.match(key):
            backbone[BACKBONE.sub("", key)] = value
            continue
        for pattern, repl in RENAMES:
            if re.match(pattern, key):
                new = re.sub(pattern, repl.replace("<grouper>", grouper), key)
                break
        else:
            raise UnknownNameError(
                f"unexpected key {key!r} in a released "
                f"{'VIDEOSAUR' if video else 'DINOSAUR'} checkpoint"
            )
        m = re.match(r"(.*\.self_attn\.)qkv\.(weight|bias)$", new)
        if m:
            dim = value.shape[0] // 3
            ours[f"{m[1]}q.{m[2]}"], ours[f"{m[1]}kv.{m[2]}"] = value[:dim], value[dim:]
        else:
            ours[new] = value
    return ours, backbone


def _linears(state: dict[str, torch.Tensor], prefix: str) -> list[torch.Tensor]:
    """Weights of the Linear layers (2-D) under `prefix` + 'layers.i.weight', in order."""
    found = {
        int(m[1]): v
        for k, v in state.items()
        if (m := re.match(re.escape(prefix) + r"layers\.(\d+)\.weight$", k)) and v.ndim == 2
    }
    return [found[i] for i in sorted(found)]


def build_released(
    state: dict[str, torch.Tensor], video: bool, n_slots: int, iters: int = 3, first_iters: int = 0
) -> Dinosaur | Videosaur:
    """Our model with the shapes of a mapped released state (see `map_state`), weights loaded;
    `first_iters` (VIDEOSAUR): iterations on an episode's first frame (0: `iters`)."""
    init = "random" if "initializer.mean" in state else "learned"
    slot_dim = state["initializer.mean" if init == "random" else "initializer.slots"].shape[-1]
    proj = _linears(state, "project.mlp.")
    grouper = "corrector" if video else "grouper"
    slot_mlp = _linears(state, f"{grouper}.mlp.")  # none where slot attention has no MLP
    heads = 4 if slot_dim % 4 == 0 else 1
    arch = dict(
        n_slots=n_slots,
        slot_dim=slot_dim,
        iters=iters,
        init=init,
        feature_dim=proj[-1].shape[0],
        slot_mlp=bool(slot_mlp),
        predictor_heads=heads,
        gru_normed_hidden=True,  # the releases come from VIDEOSAUR's code, which does
    )
    widths = dict(
        proj_hidden=proj[0].shape[0], mlp_hidden=slot_mlp[0].shape[0] if slot_mlp else None
    )
    feat_dim = proj[0].shape[1]
    if not video:
        dec = _linears(state, "decoder.mlp.")
        cfg = SlotArch(
            model="dinosaur", decoder_hidden=dec[0].shape[0], decoder_layers=len(dec) - 1, **arch
        )
        n_patches = state["decoder.pos_emb"].shape[2]
        model: Dinosaur | Videosaur = Dinosaur(cfg, feat_dim, n_patches, Layout(**widths))
        model.feat_dim = dec[-1].shape[0] - 1
    else:
        blocks = {int(m[1]) for k in state if (m := re.match(r"predictor\.blocks\.(\d+)\.", k))}
        alloc = {
            int(m[1]) for k in state if (m := re.match(r"decoder\.allocator\.blocks\.(\d+)\.", k))
        }
        cfg = SlotArch(
            model="videosaur",
            decoder_hidden=state["decoder.allocator.blocks.0.linear1.weight"].shape[0],
            allocator_layers=len(alloc),
            predictor_layers=len(blocks),
            predictor_hidden=state["predictor.blocks.0.linear1.weight"].shape[0],
            mixer_norms="decoder.norm_q.weight" in state,
            first_iters=first_iters,
            **arch,
        )
        layout = Layout(
            logit_scale=(slot_dim // heads) ** 0.5,
            renderer_dims=tuple(w.shape[0] for w in _linears(state, "decoder.renderer.")),
            out_dim=state["decoder.output_transform.weight"].shape[0],
            **widths,
        )
        model = Videosaur(cfg, feat_dim, state["decoder.pos_emb"].shape[1], layout)
    missing = set(model.state_dict()) - set(state) - {"feature_mean", "feature_std"}
    unexpected = set(state) - set(model.state_dict())
    if missing or unexpected:
        raise UnknownNameError(
            f"released checkpoint does not fit: lacks {sorted(missing)}, extra {sorted(unexpected)}"
        )
    model.load_state_dict(state, strict=False)
    return model.eval()


def load_released(
    path: str | Path, video: bool, n_slots: int, iters: int = 3, first_iters: int = 0
) -> tuple[Dinosaur | Videosaur, dict[str, Any]]:
    """A released `.ckpt` -> (our model, the backbone's timm state dict, possibly empty)."""
    ours, backbone = map_state(read_lightning_state(path), video)
    return build_released(ours, video, n_slots, iters, first_iters), backbone
