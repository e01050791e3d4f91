"""Backbone features streamed from the sources: a stand-in for `FeatureCache` with nothing on disk.

Paper-scale robot video (BridgeData V2, Fractal, DROID) would need terabytes as a float16 cache
of every frame and crop view; `StreamedFeatures` has the cache's attributes (`features`,
`views`, `offsets`, `meta`, `channel_stats`) but decodes the frames a read asks for and runs the
frozen backbone on them then, so each training step pays for its backbone passes. Crop views
are cut as the cache cuts them (`CropViews.box` of the source, episode and view, then `crop`),
so a streamed run sees the same inputs as a cached one, within float16 rounding of backbone
outputs batched differently. `StreamedClipSampler` draws what `ClipSampler` draws and runs the
backbone once per sampled frame, on the view its clip is read from. `use_cache` decides
between the two from `feature_cache` and the cache's estimated size.
Shape legend: R rows read, T frames of all sources, V crop views, N patches, D feature dim,
B clips, L clip length.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from pipeline.errors import InputError
from pipeline.slots.augment import CropViews
from pipeline.slots.config import FEATURE_CACHE
from pipeline.slots.data import ClipSampler, FeatureBackbone, FeatureCache, VideoSource

GB = 1e9


def cache_estimate_gb(frames: int, patches: int, dim: int, crop_views: int) -> float:
    """Size in GB (1e9 bytes) of a float16 cache of `frames` frames and `crop_views` views."""
    return frames * patches * dim * 2 * (1 + crop_views) / GB


def use_cache(mode: str, estimate_gb: float, limit_gb: float) -> bool:
    """Whether to cache (True) or stream (False) features for a cache of `estimate_gb`.

    `auto` caches within `limit_gb`; `always` caches and refuses a cache over the limit;
    `never` streams."""
    if mode not in FEATURE_CACHE:
        raise InputError(f"feature_cache must be one of {list(FEATURE_CACHE)}, got {mode!r}")
    if mode == "always" and estimate_gb > limit_gb:
        raise InputError(
            f"feature_cache 'always': the feature cache would take about {estimate_gb:.3g} GB, "
            f"over cache_limit_gb ({limit_gb:g} GB); raise cache_limit_gb, make the cache smaller "
            "(fewer crop_views, frames or patches), or stream the features with feature_cache "
            "'auto' or 'never'"
        )
    return mode == "always" or (mode == "auto" and estimate_gb <= limit_gb)


class StreamedFeatures:
    """Features of every frame of `sources` (and of `crops` views), computed when read.

    `features[rows]` -> float16 (R, N, D) and `views[v, rows]` -> float16 (R, N, D) as in
    `FeatureCache`; rows are global frame rows (source `s` starts at `offsets[s]`)."""

    def __init__(
        self,
        sources: list[VideoSource],
        backbone: FeatureBackbone,
        batch: int = 32,
        crops: CropViews | None = None,
    ) -> None:
        if batch <= 0:
            raise InputError(f"batch must be positive, got {batch}")
        self.sources, self.backbone, self.batch = sources, backbone, batch
        self.crops = crops if crops is not None and crops.count > 0 else None
        lengths = [int(s.lengths.sum()) for s in sources]
        self.offsets: list[int] = [int(x) for x in np.cumsum([0, *lengths[:-1]])] if sources else []
        self.total = sum(lengths)
        self.shape = (self.total, backbone.grid[0] * backbone.grid[1], backbone.width)
        self.episode_starts = np.concatenate(
            [off + s.starts for s, off in zip(sources, self.offsets, strict=True)] or [[]]
        ).astype(np.int64)
        self.first_episode = np.cumsum([0, *[len(s.starts) for s in sources[:-1]]])
        self.meta: dict[str, Any] = {
            "offsets": self.offsets,
            "sources": [s.fingerprint for s in sources],
            "backbone": backbone.describe(),
            "streamed": True,
        }
        self.features = StreamedView(self, 0)
        self.views = StreamedViews(self, self.crops.count) if self.crops is not None else None

    @torch.inference_mode()
    def read(self, rows: np.ndarray, views: np.ndarray | int = 0) -> np.ndarray:
        """float16 (R, N, D) features of global frame `rows` (R,) in any order, each of view
        `views` (an int or (R,)): 0 the frame as it is, v the crop view v - 1."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        views = np.broadcast_to(np.asarray(views, dtype=np.int64), rows.shape)
        if rows.size and (rows.min() < 0 or rows.max() >= self.total):
            raise IndexError(
                f"frame rows must be in [0, {self.total}), got {rows.min()}..{rows.max()}"
            )
        count = 0 if self.crops is None else self.crops.count
        if views.size and (views.min() < 0 or views.max() > count):
            raise IndexError(f"views must be in [0, {count}] (0: no crop), got {views.max()}")
        unique, inverse = np.unique(views * self.total + rows, return_inverse=True)
        out = np.empty((len(unique), *self.shape[1:]), np.float16)
        pending: list[torch.Tensor] = []  # preprocessed frames not yet through the network
        done = waiting = 0
        for view, first, stop in self._runs(unique // self.total, unique % self.total):
            pending.append(self.backbone.preprocess(self._frames(view, first, stop)))
            waiting += stop - first
            if waiting >= self.batch:
                done, pending = self._forward(torch.cat(pending), out, done, flush=False)
                waiting = sum(len(x) for x in pending)
        if pending:
            self._forward(torch.cat(pending), out, done, flush=True)
        return out[inverse.reshape(-1)]

    def _runs(self, views: np.ndarray, rows: np.ndarray) -> list[tuple[int, int, int]]:
        """(view, first row, stop row) of the sorted unique (view, row) pairs: runs of
        consecutive rows of one view and source (and, for crop views, one episode) of at most
        `batch` frames, each one `source.frames` read."""
        if not len(rows):
            return []
        source = np.searchsorted(self.offsets, rows, side="right")
        episode = np.searchsorted(self.episode_starts, rows, side="right")
        breaks = (np.diff(rows) != 1) | (np.diff(views) != 0) | (np.diff(source) != 0)
        breaks |= (views[1:] > 0) & (np.diff(episode) != 0)
        edges = [0, *(np.flatnonzero(breaks) + 1), len(rows)]
        return [
            (int(views[a]), int(rows[at]), int(rows[min(at + self.batch, b) - 1]) + 1)
            for a, b in zip(edges[:-1], edges[1:], strict=True)
            for at in range(a, b, self.batch)
        ]

    def _frames(self, view: int, first: int, stop: int) -> np.ndarray:
        """uint8 (n, H, W, 3) frames `first`..`stop` (global rows of one source), cropped to
        crop view `view - 1` of their episode when `view` > 0, as `FeatureCache` crops them."""
        s = int(np.searchsorted(self.offsets, first, side="right")) - 1
        local = slice(first - self.offsets[s], stop - self.offsets[s])
        frames = self.sources[s].frames(local)
        if view == 0 or self.crops is None:
            return frames
        episode = int(np.searchsorted(self.episode_starts, first, side="right")) - 1
        return self.crops.view(frames, s, episode - int(self.first_episode[s]), view - 1)

    def _forward(
        self, x: torch.Tensor, out: np.ndarray, done: int, flush: bool
    ) -> tuple[int, list[torch.Tensor]]:
        """Run the backbone on whole batches of the preprocessed `x` (all of it when `flush`)
        into `out[done:]`; returns the next row of `out` and what is left of `x`."""
        end = len(x) if flush else len(x) - len(x) % self.batch
        for at in range(0, end, self.batch):
            part = x[at : min(at + self.batch, end)]
            out[done : done + len(part)] = self.backbone.network(part).float().numpy()
            done += len(part)
        return done, [x[end:]] if end < len(x) else []

    def channel_stats(self, rows: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-channel mean and std over the given frames (training frames only)."""
        x = torch.from_numpy(np.asarray(self.features[np.sort(rows)], dtype=np.float32))
        x = x.flatten(0, 1)
        return x.mean(0), x.std(0).clamp_min(1e-4)


Features = FeatureCache | StreamedFeatures
"""What pretraining reads features from: the disk cache or the sources themselves."""


def _index_rows(key: Any, total: int) -> tuple[np.ndarray, tuple[int, ...]]:
    """(rows, shape of the answer's leading axes) of an int, slice or int-array index."""
    if isinstance(key, slice):
        rows = np.arange(total)[key]
        return rows, rows.shape
    rows = np.asarray(key)
    if rows.size and not np.issubdtype(rows.dtype, np.integer):
        raise IndexError(f"frame rows must be integers, got {rows.dtype}")
    rows = rows.astype(np.int64)
    if rows.size and (rows.min() < -total or rows.max() >= total):
        raise IndexError(
            f"frame rows must be in [-{total}, {total}), got {rows.min()}..{rows.max()}"
        )
    return np.where(rows < 0, rows + total, rows).reshape(-1), rows.shape


class StreamedView:
    """One view of `StreamedFeatures` read as a float16 (T, N, D) array: 0 the frames as they
    are, v the crop view v - 1. Indexed by an int, a slice or an int array of rows."""

    def __init__(self, streamed: StreamedFeatures, view: int) -> None:
        self.streamed, self.view = streamed, view
        self.shape, self.dtype, self.ndim = streamed.shape, np.dtype(np.float16), 3

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key: Any) -> np.ndarray:
        rows, lead = _index_rows(key, len(self))
        return self.streamed.read(rows, self.view).reshape(*lead, *self.shape[1:])


class StreamedViews:
    """The crop views of `StreamedFeatures` read as a float16 (V, T, N, D) array:
    `views[v, rows]` (as `FeatureCache.views`) or `views[v]`, a `StreamedView`."""

    def __init__(self, streamed: StreamedFeatures, count: int) -> None:
        self.streamed, self.count = streamed, count
        self.shape, self.dtype, self.ndim = (self.count, *streamed.shape), np.dtype(np.float16), 4

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, key: Any) -> StreamedView | np.ndarray:
        view, rows = key if isinstance(key, tuple) and len(key) == 2 else (key, None)
        if not isinstance(view, int | np.integer) or not -self.count <= view < self.count:
            raise IndexError(f"crop view must be an int in [0, {self.count}), got {view!r}")
        one = StreamedView(self.streamed, int(view) % self.count + 1)
        return one if rows is None else one[rows]


class StreamedClipSampler(ClipSampler):
    """`ClipSampler` over `StreamedFeatures`: the same draws (rows, then a view per clip) and so
    the same batches, but the backbone runs once per frame, on the view its clip is read from,
    not also on the uncropped frame."""

    def sample(self, batch: int) -> torch.Tensor:
        rows = self.rows(batch)
        if self.cache.views is not None:
            view = self.rng.integers(0, 1 + len(self.cache.views), batch)
        else:
            view = np.zeros(batch, np.int64)
        x = self.cache.read(rows.reshape(-1), np.repeat(view, self.clip_len))
        x = np.asarray(x, dtype=np.float32)
        return torch.from_numpy(x).reshape(batch, self.clip_len, *x.shape[1:])
