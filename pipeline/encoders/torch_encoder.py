"""The adapter from a frozen torch module to the `FrozenEncoder` protocol.

Shape legend: B frames, N tokens per view, D token dim.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from pipeline.encoders.base import Kind
from pipeline.encoders.preprocess import Preprocess
from pipeline.precision import use_bf16


def freeze(module: nn.Module) -> nn.Module:
    """`eval()` and no gradients, for good."""
    module.eval()
    module.requires_grad_(False)
    return module


class TorchEncoder:
    """A stateless encoder: preprocess, run `network` (B, 3, S, S) -> (B, N, D), return float32."""

    needs_segmentation = False

    def __init__(
        self,
        name: str,
        kind: Kind,
        token_shape: tuple[int, int],
        network: nn.Module,
        preprocess: Preprocess,
        weights_sha256: str,
        dtype: str = "float32",
    ) -> None:
        self.name = name
        self.kind = kind
        self.token_shape = token_shape
        self.network = freeze(network)
        self.preprocess = preprocess
        self.weights_sha256 = weights_sha256
        self.dtype = dtype
        self.device = torch.device("cpu")
        self._bf16_checked: torch.device | None = None
        self.preprocessing: dict[str, Any] = {**preprocess.describe(), "dtype": dtype}

    def to(self, device: str | torch.device) -> TorchEncoder:
        """Run the network on `device` (e.g. the GPU a Ray actor was given); tokens come back
        to the CPU as float32 either way."""
        self.device = torch.device(device)
        self.network.to(self.device)
        return self

    def reset(self, n_streams: int) -> None:
        """Stateless: nothing to clear."""

    def _autocast(self) -> contextlib.AbstractContextManager:
        if self.dtype == "bfloat16":
            if self._bf16_checked != self.device:  # warns once per device without native bf16
                use_bf16(True, str(self.device), f"the {self.name} encoder")
                self._bf16_checked = self.device
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def restart(self, streams: Sequence[int]) -> None:
        """Stateless: nothing to clear."""

    def encode(
        self,
        frames: np.ndarray,
        seg: np.ndarray | None = None,
        streams: Sequence[int] | None = None,
    ) -> np.ndarray:
        """(B, H, W, 3) uint8 -> (B, N, D) float32 (stateless: `streams` changes nothing)."""
        x = self.preprocess(frames).to(self.device)
        with torch.inference_mode(), self._autocast():
            tokens = self.network(x)
        return tokens.float().cpu().numpy()
