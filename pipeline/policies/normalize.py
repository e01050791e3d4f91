"""Per-dimension normalisation fitted on the training data and saved with the checkpoint.

Shape legend: X dims; T frames, V views, N tokens, D token dim.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

MIN_STD = 1e-2


@dataclass(frozen=True)
class Normalizer:
    """x -> (x - mean) / std per dimension (std floored so constant dims stay finite)."""

    mean: np.ndarray  # (X,)
    std: np.ndarray  # (X,)

    @classmethod
    def fit(cls, values: np.ndarray) -> Normalizer:
        """Fit on (T, X) training values."""
        values = np.asarray(values, dtype=np.float64)
        return cls(
            values.mean(0).astype(np.float32), np.maximum(values.std(0), MIN_STD).astype(np.float32)
        )

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return ((x - self.mean) / self.std).astype(np.float32)

    def inverse(self, nx: np.ndarray) -> np.ndarray:
        return (nx * self.std + self.mean).astype(np.float32)


def token_stats(
    tokens: np.ndarray, frames: np.ndarray, shape: tuple[int, ...], min_std: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and std (at least `min_std`) of `tokens[frames]` per view, token and dim, summed in
    chunks so that large float16 stores are not copied: two (V, N, D) float64 tensors."""
    mean = np.zeros(shape)
    sq = np.zeros_like(mean)
    for start in range(0, len(frames), 4096):
        part = np.asarray(tokens[frames[start : start + 4096]], np.float64)
        mean += part.sum(0)
        sq += (part**2).sum(0)
    mean /= len(frames)
    std = np.sqrt(np.maximum(sq / len(frames) - mean**2, 0.0))
    return torch.from_numpy(mean), torch.from_numpy(np.maximum(std, min_std))
