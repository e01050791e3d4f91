"""ResNet-50 with torchvision's ImageNet weights (IMAGENET1K_V1): global (pooled) and dense (7x7).

Weights: torchvision's `resnet50-0676ba61.pth`, from torch hub's cache. Preprocessing is
torchvision's eval transform: shorter side to 256, centre crop 224, ImageNet statistics.
Shape legend: B frames, N = 49 cells of the stride-32 map.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.encoders.base import ENCODERS, EncoderOptions
from pipeline.encoders.preprocess import Preprocess
from pipeline.encoders.torch_encoder import TorchEncoder
from pipeline.encoders.weights import WeightSource, resolve_weights, sha256_file

URL = "https://download.pytorch.org/models/resnet50-0676ba61.pth"
SOURCE = WeightSource(
    label="ResNet-50 (torchvision ImageNet1K_V1)",
    filename="resnet50-0676ba61.pth",
    url=URL,
    fetch="python -c \"import torchvision; torchvision.models.resnet50(weights='IMAGENET1K_V1')\"",
)
PREPROCESS = Preprocess(resize=256, crop=224)


class ResNetTrunk(nn.Module):
    """torchvision ResNet without its classifier: (B, 3, 224, 224) -> (B, 2048, 7, 7)."""

    def __init__(self, resnet: nn.Module) -> None:
        super().__init__()
        self.body = nn.Sequential(*list(resnet.children())[:-2])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


class Pool(nn.Module):
    """(B, C, h, w) map -> (B, 1, C) mean."""

    def __init__(self, trunk: nn.Module) -> None:
        super().__init__()
        self.trunk = trunk

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.trunk(x).mean(dim=(2, 3))[:, None]


class Cells(nn.Module):
    """(B, C, h, w) map -> (B, h*w, C) cells, row-major."""

    def __init__(self, trunk: nn.Module) -> None:
        super().__init__()
        self.trunk = trunk

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.trunk(x).flatten(2).transpose(1, 2)


def resnet50_trunk(state_dict: dict | None) -> ResNetTrunk:
    """torchvision's ResNet-50 with `state_dict` loaded strictly (random init when None)."""
    import torchvision

    model = torchvision.models.resnet50(weights=None)
    if state_dict is not None:
        model.load_state_dict(state_dict, strict=True)
    return ResNetTrunk(model)


def _imagenet_trunk(options: EncoderOptions) -> tuple[ResNetTrunk, str]:
    if options.random_init:
        return resnet50_trunk(None), "random-init"
    path = resolve_weights(SOURCE, options.weights)
    return resnet50_trunk(torch.load(path, map_location="cpu", weights_only=True)), sha256_file(
        path
    )


@ENCODERS.register("resnet50")
def resnet50(options: EncoderOptions) -> TorchEncoder:
    """Global: the pooled 2048-d vector."""
    trunk, sha = _imagenet_trunk(options)
    return TorchEncoder(
        "resnet50", "global", (1, 2048), Pool(trunk), PREPROCESS, sha, options.dtype
    )


@ENCODERS.register("resnet50_dense")
def resnet50_dense(options: EncoderOptions) -> TorchEncoder:
    """Dense: the 7x7 stride-32 map, 2048-d per cell."""
    trunk, sha = _imagenet_trunk(options)
    return TorchEncoder(
        "resnet50_dense", "dense", (49, 2048), Cells(trunk), PREPROCESS, sha, options.dtype
    )
