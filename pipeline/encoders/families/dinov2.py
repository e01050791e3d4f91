"""DINOv2 ViT-B/14 (LVD-142M) at 224 px: global (the CLS token) and dense (16x16 patch tokens).
The slot models' backbone may run it at another size (a multiple of 14).

Weights: timm's `timm/vit_base_patch14_dinov2.lvd142m` (`model.safetensors`) from the Hugging Face
cache; timm resamples the position embedding from 518 to 224 px on load. ImageNet statistics.
Shape legend: B frames, N = 256 patches, D = 768.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.encoders.base import ENCODERS, EncoderOptions
from pipeline.encoders.preprocess import Preprocess
from pipeline.encoders.torch_encoder import TorchEncoder
from pipeline.encoders.weights import WeightSource, resolve_weights, sha256_file
from pipeline.errors import InputError, UnknownNameError

HF_REPO = "timm/vit_base_patch14_dinov2.lvd142m"
SOURCE = WeightSource(
    label="DINOv2 ViT-B/14 (LVD-142M)",
    filename="model.safetensors",
    hf_repo=HF_REPO,
    fetch=f"huggingface-cli download {HF_REPO} model.safetensors",
)
SIZE = 224
PREPROCESS = Preprocess(resize=SIZE, crop=SIZE, interpolation="bicubic")


def dinov2_vitb14(options: EncoderOptions, size: int = SIZE) -> tuple[nn.Module, str]:
    """timm's ViT-B/14 at `size` px with the DINOv2 weights (or random ones)."""
    import timm

    if size % 14:
        raise InputError(
            f"DINOv2 ViT-B/14 needs an image size that is a multiple of 14, got {size}"
        )
    if options.random_init:
        return timm.create_model(
            "vit_base_patch14_dinov2", pretrained=False, img_size=size
        ), "random-init"
    path = resolve_weights(SOURCE, options.weights)
    model = timm.create_model(
        "vit_base_patch14_dinov2", pretrained=True, img_size=size,
        pretrained_cfg_overlay={"file": str(path)},
    )  # fmt: skip
    return model, sha256_file(path)


def load_block_weights(vit: nn.Module, state: dict[str, torch.Tensor]) -> None:
    """Load a timm ViT state that may lack the final norm (a model cut after its last block, as
    the released DINOSAUR / VIDEOSAUR keep it: then the final norm becomes the identity) and may
    hold the position embedding of another grid (resampled to this model's grid)."""
    from timm.layers import resample_abs_pos_embed

    state = dict(state)
    grid = vit.patch_embed.grid_size
    if "pos_embed" in state and state["pos_embed"].shape != vit.pos_embed.shape:
        state["pos_embed"] = resample_abs_pos_embed(
            state["pos_embed"], list(grid), num_prefix_tokens=vit.num_prefix_tokens
        )
    if not any(key.startswith("norm.") for key in state):
        vit.norm = nn.Identity()
    result = vit.load_state_dict(state, strict=False)
    if result.missing_keys or result.unexpected_keys:
        raise UnknownNameError(f"ViT weights do not fit: lack {result.missing_keys[:5]}, "
                               f"extra {result.unexpected_keys[:5]}")  # fmt: skip


class Tokens(nn.Module):
    """(B, 3, S, S) -> the last block's tokens through the final norm (the identity where the
    weights have none); `cls` picks the CLS token, else the patch tokens."""

    def __init__(self, vit: nn.Module, cls: bool) -> None:
        super().__init__()
        self.vit, self.cls = vit, cls

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        tokens = self.vit.forward_features(x)  # (B, 1 + N, D)
        return tokens[:, :1] if self.cls else tokens[:, self.vit.num_prefix_tokens :]


class TokensAndKeys(nn.Module):
    """(B, 3, S, S) -> (B, N, 2D): the patch tokens (as `Tokens` gives them) beside the attention
    keys of the last block, `qkv(norm1(x))`'s middle third with every head's channels in order
    and the prefix tokens dropped, as VIDEOSAUR's `vit_block_keys12` reads them."""

    def __init__(self, vit: nn.Module) -> None:
        super().__init__()
        self.vit = vit
        self._qkv: list[torch.Tensor] = []
        vit.blocks[-1].attn.qkv.register_forward_hook(lambda _m, _i, out: self._qkv.append(out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._qkv.clear()
        prefix = self.vit.num_prefix_tokens
        tokens = self.vit.forward_features(x)[:, prefix:]  # (B, N, D)
        qkv = self._qkv.pop()  # (B, prefix + N, 3D)
        keys = qkv.unflatten(-1, (3, tokens.shape[-1]))[:, prefix:, 1]
        return torch.cat([tokens, keys], dim=-1)


@ENCODERS.register("dinov2_vitb14")
def dinov2_global(options: EncoderOptions) -> TorchEncoder:
    """Global: the CLS token (768-d)."""
    vit, sha = dinov2_vitb14(options)
    return TorchEncoder(
        "dinov2_vitb14", "global", (1, 768), Tokens(vit, True), PREPROCESS, sha, options.dtype
    )


@ENCODERS.register("dinov2_vitb14_dense")
def dinov2_dense(options: EncoderOptions) -> TorchEncoder:
    """Dense: the 16x16 patch tokens (768-d each)."""
    vit, sha = dinov2_vitb14(options)
    return TorchEncoder("dinov2_vitb14_dense", "dense", (256, 768), Tokens(vit, False), PREPROCESS,
                        sha, options.dtype)  # fmt: skip
