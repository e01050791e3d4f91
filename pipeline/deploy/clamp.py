"""A safety clamp on joint targets: absolute limits, and a largest step from the present position.

Shape legend: A action.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError

LIMIT_STDS = 4.0  # without demonstrations: the training actions' mean +/- this many std


@dataclass(frozen=True)
class JointClamp:
    """Targets are clipped into [low, high] and, where the present positions are known, to at most
    `max_step` away from them (0: no step limit)."""

    low: np.ndarray  # (A,)
    high: np.ndarray  # (A,)
    max_step: float = 0.0

    def __post_init__(self) -> None:
        if self.low.shape != self.high.shape or np.any(self.low > self.high):
            raise InputError(f"joint limits must have low <= high: {self.low} / {self.high}")
        if self.max_step < 0:
            raise InputError(f"max_step must be >= 0 (0: no limit), got {self.max_step}")

    @classmethod
    def from_actions(cls, actions: np.ndarray, margin: float, max_step: float) -> JointClamp:
        """Limits from demonstrated (T, A) actions, each range widened by `margin` of itself."""
        if margin < 0:
            raise InputError(f"margin must be >= 0, got {margin}")
        low, high = actions.min(0), actions.max(0)
        pad = (high - low) * margin
        return cls((low - pad).astype(np.float32), (high + pad).astype(np.float32), max_step)

    @classmethod
    def from_normalizer(cls, mean: np.ndarray, std: np.ndarray, max_step: float) -> JointClamp:
        """Limits of mean +/- LIMIT_STDS std of the training actions (from the checkpoint)."""
        return cls(mean - LIMIT_STDS * std, mean + LIMIT_STDS * std, max_step)

    def apply(self, target: np.ndarray, present: np.ndarray | None) -> tuple[np.ndarray, bool]:
        """The clamped (A,) target, and whether anything was changed."""
        out = np.clip(target, self.low, self.high)
        if self.max_step and present is not None:
            out = np.clip(out, present - self.max_step, present + self.max_step)
        return out.astype(np.float32), bool(np.any(out != target))
