"""Per-dimension normalisation fitted on the training data and saved with the checkpoint.

Shape legend: X dims.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
