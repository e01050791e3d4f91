"""The `FrozenEncoder` protocol, its options, and the registry of encoder factories.

Families register into `ENCODERS`; `pipeline.zoo.build_encoder` imports every family and builds any
registered name.

Shape legend: B frames, H, W image size, N tokens per view, D token dim, K slots.
Every encoder is frozen (`eval()`, no grads) and the same object serves the encode stage and the
rollout loop, so features seen at evaluation are the features the policy was trained on.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from pipeline.errors import InputError
from pipeline.registry import Registry

Kind = Literal["global", "dense", "slots"]
KINDS: tuple[str, ...] = ("global", "dense", "slots")


class FrozenEncoder(Protocol):
    """A frozen image encoder that turns uint8 frames into a token set per frame."""

    name: str
    kind: Kind
    token_shape: tuple[int, int]  # (tokens per view, dim): (1, D) | (N, D) | (K, D)
    needs_segmentation: bool  # oracle slots read the ground-truth segmentation map
    weights_sha256: str  # of the weights file used; "random-init" when none
    preprocessing: dict[str, Any]  # what was done to frames before the network

    def reset(self, n_streams: int) -> None:
        """Start `n_streams` new episodes (stateful encoders clear their state)."""
        ...

    def restart(self, streams: Sequence[int]) -> None:
        """New episodes in `streams` only; the other streams go on."""
        ...

    def encode(
        self,
        frames: np.ndarray,
        seg: np.ndarray | None = None,
        streams: Sequence[int] | None = None,
    ) -> np.ndarray:
        """(B, H, W, 3) uint8 [+ (B, H, W) entity ids] -> (B, N, D) float32. `streams` names the
        stream of each frame (stateful encoders step those only); None: all, in order."""
        ...


@dataclass(frozen=True)
class EncoderOptions:
    """What a factory may be told: a weights file, the input size, the compute dtype, threads."""

    weights: str | None = None
    """Explicit path to a weights file; else the local caches are searched."""
    image_size: int | None = None
    """Network input size (square); the family's own default when None."""
    dtype: Literal["float32", "bfloat16"] = "float32"
    """Compute dtype on the CPU (bfloat16 autocast where measured to be accurate enough)."""
    random_init: bool = False
    """Build the exact architecture with random weights (tests; no download)."""
    runtime: Literal["onnxruntime", "torch"] = "onnxruntime"
    """What runs a CPU network that can be exported (EfficientNet-Lite0): ONNX Runtime (1.2 to
    2.6x faster on a CPU, within 1e-4 of torch) or torch; any other network runs in torch."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Family-specific options (slot models: their checkpoint folder, number of slots...)."""

    def __post_init__(self) -> None:
        if self.image_size is not None and self.image_size <= 0:
            raise InputError(f"image_size must be positive, got {self.image_size}")
        if self.runtime not in ("onnxruntime", "torch"):
            raise InputError(f"runtime must be onnxruntime or torch, got {self.runtime!r}")


EncoderFactory = Callable[[EncoderOptions], FrozenEncoder]
ENCODERS: Registry[EncoderFactory] = Registry("encoder")


def warm_up(encoder: FrozenEncoder, size: int = 64) -> None:
    """One blank frame through `encoder`, so that the first real frame of a control loop pays no
    one-time cost (an ONNX Runtime session made and checked, torch's first-call allocations);
    its streams are cleared after."""
    frames = np.zeros((1, size, size, 3), np.uint8)
    seg = np.zeros((1, size, size), np.uint8) if encoder.needs_segmentation else None
    encoder.reset(1)
    encoder.encode(frames, seg, [0])
    encoder.reset(1)
