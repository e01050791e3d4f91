"""Random-crop views of robot video for slot pretraining, fixed per episode.

With a fixed camera every scene part sits at nearly the same image position in every frame, and
a slot model can then reconstruct the features well by splitting the image into fixed regions
instead of objects. Crop views move the content: each view of an episode is a random square
crop (side `min_scale`..1 of the shorter frame side, anywhere in the frame), the same for every
frame of that episode so VIDEOSAUR's clips stay consistent in time. The backbone runs once over
every view into the feature cache; training samples a view per clip, evaluation uses the frames
as they are. With `flip`, each view is also mirrored left to right on a fair coin, so a region of
the scene is as often on one side of the image as on the other.
Shape legend: n frames, H, W frame size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError

CROP_STREAM = 0x63726F70  # keeps crop draws apart from every other seeded stream
FLIP_STREAM = 0x666C6970  # the flips' own stream: the boxes stay those drawn without flips


@dataclass(frozen=True)
class CropViews:
    """`count` extra views per episode, square crops of side in [min_scale, 1] x min(H, W), each
    mirrored on a coin with `flip`."""

    count: int
    min_scale: float
    seed: int = 0
    flip: bool = False

    def __post_init__(self) -> None:
        if self.count < 0:
            raise InputError(f"crop view count must be >= 0, got {self.count}")
        if not 0.0 < self.min_scale <= 1.0:
            raise InputError(f"crop min_scale must be in (0, 1], got {self.min_scale}")

    def describe(self) -> dict[str, float | int | bool]:
        """What the cached views depend on (`flip` only when on: caches without it stay valid)."""
        described = {"count": self.count, "min_scale": self.min_scale, "seed": self.seed}
        return {**described, "flip": True} if self.flip else described

    def box(self, source: int, episode: int, view: int, h: int, w: int) -> tuple[int, int, int]:
        """(top, left, side) of view `view` of an episode: a pure function of its arguments."""
        rng = np.random.default_rng([CROP_STREAM, self.seed, source, episode, view])
        side = int(round(rng.uniform(self.min_scale, 1.0) * min(h, w)))
        top = int(rng.integers(0, h - side + 1))
        left = int(rng.integers(0, w - side + 1))
        return top, left, side

    def mirrored(self, source: int, episode: int, view: int) -> bool:
        """Whether view `view` of an episode is mirrored (always False without `flip`)."""
        if not self.flip:
            return False
        return bool(np.random.default_rng([FLIP_STREAM, self.seed, source, episode, view]).random()
                    < 0.5)  # fmt: skip

    def view(self, frames: np.ndarray, source: int, episode: int, view: int) -> np.ndarray:
        """(n, H, W, 3) frames of an episode -> (n, side, side, 3), its view `view`."""
        out = crop(frames, self.box(source, episode, view, *frames.shape[1:3]))
        if not self.mirrored(source, episode, view):
            return out
        return np.ascontiguousarray(out[:, :, ::-1])


def crop(frames: np.ndarray, box: tuple[int, int, int]) -> np.ndarray:
    """(n, H, W, 3) -> (n, side, side, 3): the square `box` = (top, left, side) of every frame."""
    top, left, side = box
    return np.ascontiguousarray(frames[:, top : top + side, left : left + side])
