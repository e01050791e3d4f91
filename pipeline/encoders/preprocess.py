"""Image preprocessing as the original models define it: resize, centre crop, normalise.

Shape legend: B frames, H, W input size, S output size.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.errors import InputError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class Preprocess:
    """uint8 (B, H, W, 3) -> float (B, 3, S, S): shorter side to `resize`, crop `crop`,
    normalise."""

    resize: int
    crop: int
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    interpolation: str = "bilinear"

    def __call__(self, frames: np.ndarray) -> torch.Tensor:
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
            raise InputError(
                f"frames must be uint8 (B, H, W, 3), got {frames.dtype} {frames.shape}"
            )
        if not frames.flags.writeable or not frames.flags.c_contiguous:
            frames = np.array(frames, copy=True)
        x = torch.from_numpy(frames).permute(0, 3, 1, 2).float().div_(255.0)
        h, w = x.shape[-2:]
        scale = self.resize / min(h, w)
        size = (round(h * scale), round(w * scale))
        if size != (h, w):
            x = F.interpolate(
                x, size=size, mode=self.interpolation, antialias=True, align_corners=False
            )
        top, left = (size[0] - self.crop) // 2, (size[1] - self.crop) // 2
        x = x[..., top : top + self.crop, left : left + self.crop]
        mean = torch.tensor(self.mean).view(1, 3, 1, 1)
        std = torch.tensor(self.std).view(1, 3, 1, 1)
        return (x - mean) / std

    def describe(self) -> dict:
        """JSON-ready description for a store's attributes."""
        return asdict(self)
