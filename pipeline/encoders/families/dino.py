"""DINO (v1) ViT-B/16 at 224 px: global (the CLS token) and dense (14x14 patch tokens), and the
backbone of the released DINO-based VIDEOSAUR (YT-VIS) and of DINOSAUR's COCO recipe.

Weights: timm's `timm/vit_base_patch16_224.dino` (`model.safetensors`) from the Hugging Face
cache. ImageNet statistics, bicubic resize.
Shape legend: B frames, N = 196 patches, D = 768.
"""

from __future__ import annotations

from torch import nn

from pipeline.encoders.base import ENCODERS, EncoderOptions
from pipeline.encoders.families.dinov2 import Tokens
from pipeline.encoders.preprocess import Preprocess
from pipeline.encoders.torch_encoder import TorchEncoder
from pipeline.encoders.weights import WeightSource, resolve_weights, sha256_file
from pipeline.errors import InputError

ARCH = "vit_base_patch16_224"
HF_REPO = "timm/vit_base_patch16_224.dino"
SOURCE = WeightSource(
    label="DINO ViT-B/16 (ImageNet, self-supervised)",
    filename="model.safetensors",
    hf_repo=HF_REPO,
    fetch=f"huggingface-cli download {HF_REPO} model.safetensors",
)
SIZE = 224
PREPROCESS = Preprocess(resize=SIZE, crop=SIZE, interpolation="bicubic")


def dino_vitb16(options: EncoderOptions, size: int = SIZE) -> tuple[nn.Module, str]:
    """timm's ViT-B/16 at `size` px with the DINO weights (or random ones)."""
    import timm

    if size % 16:
        raise InputError(f"DINO ViT-B/16 needs an image size that is a multiple of 16, got {size}")
    if options.random_init:
        model = timm.create_model(ARCH, pretrained=False, img_size=size, num_classes=0)
        return model, "random-init"
    path = resolve_weights(SOURCE, options.weights)
    model = timm.create_model(
        ARCH, pretrained=True, img_size=size, num_classes=0,
        pretrained_cfg_overlay={"file": str(path)},
    )  # fmt: skip
    return model, sha256_file(path)


@ENCODERS.register("dino_vitb16")
def dino_global(options: EncoderOptions) -> TorchEncoder:
    """Global: the CLS token (768-d)."""
    vit, sha = dino_vitb16(options)
    return TorchEncoder(
        "dino_vitb16", "global", (1, 768), Tokens(vit, True), PREPROCESS, sha, options.dtype
    )


@ENCODERS.register("dino_vitb16_dense")
def dino_dense(options: EncoderOptions) -> TorchEncoder:
    """Dense: the 14x14 patch tokens (768-d each)."""
    vit, sha = dino_vitb16(options)
    return TorchEncoder("dino_vitb16_dense", "dense", (196, 768), Tokens(vit, False), PREPROCESS,
                        sha, options.dtype)  # fmt: skip
