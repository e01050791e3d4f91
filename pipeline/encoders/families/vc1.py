"""VC-1 ViT-B/16 (Majumdar et al. 2023), MAE-pretrained on egocentric and robot video: global CLS.

Weights: the released `vc1_vitb.pth` (CC-BY-NC), whose `ckpt['model']` uses timm's ViT key names
plus an MAE `mask_token`. VC-1's transform: resize 224, centre crop 224, ImageNet statistics.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.encoders.base import ENCODERS, EncoderOptions
from pipeline.encoders.families.dinov2 import Tokens
from pipeline.encoders.preprocess import Preprocess
from pipeline.encoders.safe_load import MAE_ALLOW, load_checkpoint_file
from pipeline.encoders.torch_encoder import TorchEncoder
from pipeline.encoders.weights import WeightSource, resolve_weights, sha256_file

URL = "https://dl.fbaipublicfiles.com/eai-vc/vc1_vitb.pth"
SOURCE = WeightSource(
    label="VC-1 ViT-B/16",
    filename="vc1_vitb.pth",
    url=URL,
    local_dirs=("~/.cache/vc1", "model_ckpts"),
    fetch=f"python -c \"import torch.hub; torch.hub.load_state_dict_from_url('{URL}')\"",
)
PREPROCESS = Preprocess(resize=224, crop=224, interpolation="bicubic")


def vc1_state_dict(path: str) -> dict[str, torch.Tensor]:
    """The ViT's tensors out of a VC-1 file: `ckpt['model']` of an MAE training checkpoint
    (which may also hold its optimizer state and argparse `args`), or a bare state dict."""
    ckpt = load_checkpoint_file(path, allow=MAE_ALLOW)
    return ckpt.get("model", ckpt)


def vc1_vit(state_dict: dict | None) -> nn.Module:
    """timm's ViT-B/16 (no classifier) with VC-1's weights loaded strictly."""
    import timm

    vit = timm.create_model("vit_base_patch16_224", pretrained=False, num_classes=0)
    if state_dict is not None:
        state = {
            k: v for k, v in state_dict.items() if k != "mask_token" and not k.startswith("head")
        }
        vit.load_state_dict(state, strict=True)
    return vit


@ENCODERS.register("vc1_base")
def vc1_base(options: EncoderOptions) -> TorchEncoder:
    """Global: the CLS token (768-d)."""
    if options.random_init:
        vit, sha = vc1_vit(None), "random-init"
    else:
        path = resolve_weights(SOURCE, options.weights)
        vit, sha = vc1_vit(vc1_state_dict(str(path))), sha256_file(path)
    return TorchEncoder(
        "vc1_base", "global", (1, 768), Tokens(vit, cls=True), PREPROCESS, sha, options.dtype
    )
