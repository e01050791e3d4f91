"""Theia (Shang et al. 2024) base, CDiV targets: dense 14x14 patch tokens of its DeiT-B/16 backbone.

Theia distils CLIP, DINOv2 and ViT into a DeiT-base backbone; its representation is the backbone's
patch tokens. Weights: `theaiinstitute/theia-base-patch16-224-cdiv` (`model.safetensors`); the
backbone's tensors are found by their Hugging Face ViT key suffixes and loaded strictly into
`transformers.ViTModel`, so no remote code runs. Preprocessing: resize 224, ImageNet statistics.
Shape legend: B frames, N = 196 patches, D = 768.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.encoders.base import ENCODERS, EncoderOptions
from pipeline.encoders.preprocess import Preprocess
from pipeline.encoders.torch_encoder import TorchEncoder
from pipeline.encoders.weights import WeightSource, resolve_weights, sha256_file
from pipeline.errors import InputError

HF_REPO = "theaiinstitute/theia-base-patch16-224-cdiv"
SOURCE = WeightSource(
    label="Theia base (CDiV)",
    filename="model.safetensors",
    hf_repo=HF_REPO,
    fetch=f"huggingface-cli download {HF_REPO} model.safetensors",
)
PREPROCESS = Preprocess(resize=224, crop=224)
ANCHOR = "embeddings.patch_embeddings.projection.weight"


def deit_base() -> nn.Module:
    """DeiT-base/16 at 224 px as a transformers ViTModel without the pooler."""
    from transformers import ViTConfig, ViTModel

    config = ViTConfig(hidden_size=768, num_hidden_layers=12, num_attention_heads=12,
                       intermediate_size=3072, image_size=224, patch_size=16)  # fmt: skip
    return ViTModel(config, add_pooling_layer=False)


def backbone_state(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The backbone's tensors of a Theia checkpoint, with their prefix removed."""
    anchors = [k for k in tensors if k.endswith(ANCHOR)]
    if len(anchors) != 1:
        raise InputError(
            f"expected one '*{ANCHOR}' tensor in the Theia checkpoint, found {anchors}"
        )
    prefix = anchors[0][: -len(ANCHOR)]
    return {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}


class PatchTokens(nn.Module):
    """(B, 3, 224, 224) -> (B, 196, 768): the last layer's patch tokens (CLS dropped)."""

    def __init__(self, vit: nn.Module) -> None:
        super().__init__()
        self.vit = vit

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.vit(pixel_values=x).last_hidden_state[:, 1:]


@ENCODERS.register("theia_base_cdiv")
def theia_base_cdiv(options: EncoderOptions) -> TorchEncoder:
    """Dense: 196 patch tokens of 768-d."""
    vit = deit_base()
    sha = "random-init"
    if not options.random_init:
        from safetensors.torch import load_file

        path = resolve_weights(SOURCE, options.weights)
        vit.load_state_dict(backbone_state(load_file(str(path))), strict=True)
        sha = sha256_file(path)
    return TorchEncoder(
        "theia_base_cdiv", "dense", (196, 768), PatchTokens(vit), PREPROCESS, sha, options.dtype
    )
