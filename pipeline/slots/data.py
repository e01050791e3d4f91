"""Robot-video sources, the frozen backbone, its feature cache, and the clip sampler.

Sources: any demo store (`DemoSource`, with ground-truth segmentation when rendered with it) and
LeRobot-format datasets (`LeRobotSource`), mixed with per-source weights. The frozen backbone
runs once over every frame into a float16 cache (`FeatureCache`), keyed by what made it (source
fingerprints, backbone, preprocessing), so training steps never pay for the backbone.
Shape legend: T frames, E episodes, H, W frame size, S network input size, N = h * w patches,
D feature dim, L clip length.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from pipeline.encoders.preprocess import Preprocess
from pipeline.errors import InputError, UnknownNameError
from pipeline.integrity import has_checksums, load_checked_npy, write_npy_checksums
from pipeline.slots.augment import CropViews


class VideoSource(Protocol):
    """Frames of robot video, episode by episode."""

    name: str
    starts: np.ndarray  # (E,) first frame of each episode
    lengths: np.ndarray  # (E,)
    fingerprint: str

    def frames(self, index: slice) -> np.ndarray:
        """(n, H, W, 3) uint8 frames of the time axis slice."""
        ...

    def seg(self, index: slice) -> np.ndarray | None:
        """(n, H, W) uint8 entity ids (0 background, 1 table, 2 robot, 3.. objects), or None."""
        ...


class DemoSource:
    """One camera of a demo store."""

    def __init__(self, path: str | Path, camera: str | None = None) -> None:
        from pipeline.demos.reader import DemoStore

        self.store = DemoStore(path)
        self.camera = camera or self.store.cameras[0]
        if self.camera not in self.store.cameras:
            raise UnknownNameError(
                f"{path} has no camera {self.camera!r}; it has {list(self.store.cameras)}"
            )
        self.name = f"{Path(path).name}/{self.camera}"
        self.starts = self.store.episodes["start"].astype(np.int64)
        self.lengths = self.store.episodes["length"].astype(np.int64)
        self.fingerprint = f"{self.store.fingerprint}/{self.camera}"
        self.has_seg = f"seg/{self.camera}" in self.store.array_names()

    def frames(self, index: slice) -> np.ndarray:
        return np.asarray(self.store.array(f"frames/{self.camera}")[index])

    def seg(self, index: slice) -> np.ndarray | None:
        return np.asarray(self.store.array(f"seg/{self.camera}")[index]) if self.has_seg else None


class LeRobotSource:
    """One image key of a local LeRobot-format dataset (v3), read through `LeRobotDataset`."""

    def __init__(self, root: str | Path, key: str | None = None) -> None:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        root = Path(root)
        # PyAV decodes video with the FFmpeg it bundles: no system FFmpeg libraries needed
        self.dataset = LeRobotDataset(root.name, root=root, return_uint8=True, video_backend="pyav")
        keys = [k for k, f in self.dataset.features.items() if f.get("dtype") in ("image", "video")]
        self.key = key or (keys[0] if keys else "")
        if self.key not in keys:
            raise UnknownNameError(f"{root} has no image feature {self.key!r}; it has {keys}")
        episode = np.asarray(self.dataset.hf_dataset["episode_index"])
        change = np.flatnonzero(np.diff(episode)) + 1
        self.starts = np.concatenate([[0], change]).astype(np.int64)
        self.lengths = np.diff(np.concatenate([self.starts, [len(episode)]])).astype(np.int64)
        info = (root / "meta" / "info.json").read_bytes()
        self.fingerprint = hashlib.sha256(info + self.key.encode()).hexdigest()[:16]
        self.name = f"{root.name}/{self.key}"

    def frames(self, index: slice) -> np.ndarray:
        items = [self.dataset[i][self.key] for i in range(*index.indices(int(self.lengths.sum())))]
        return np.stack([_hwc_uint8(x) for x in items])

    def seg(self, index: slice) -> np.ndarray | None:
        return None


def _hwc_uint8(x: Any) -> np.ndarray:
    x = torch.as_tensor(x)
    if x.dtype != torch.uint8:
        x = (x.float().clamp(0, 1) * 255).round().to(torch.uint8)
    return x.permute(1, 2, 0).numpy() if x.shape[0] == 3 else x.numpy()


def open_source(path: str | Path, fmt: str = "demos", camera: str | None = None) -> VideoSource:
    """A `DemoSource` ('demos') or `LeRobotSource` ('lerobot')."""
    if fmt == "demos":
        return DemoSource(path, camera)
    if fmt == "lerobot":
        return LeRobotSource(path, camera)
    raise InputError(f"unknown source format {fmt!r}; known: demos, lerobot")


@dataclass
class FeatureBackbone:
    """A frozen backbone read as a patch grid: uint8 (B, H, W, 3) -> (B, N, D) float32."""

    name: str
    stride: int
    network: nn.Module
    preprocess: Preprocess
    grid: tuple[int, int]
    dim: int
    weights_sha256: str
    final_norm: bool = True  # DINOv2: tokens after the final norm; else the last block's output
    key_dim: int = 0  # > 0: each patch also carries the last block's attention keys (D + key_dim)

    @property
    def width(self) -> int:
        """Values per patch the network returns: the D features, then any keys."""
        return self.dim + self.key_dim

    @torch.inference_mode()
    def __call__(self, frames: np.ndarray) -> torch.Tensor:
        return self.network(self.preprocess(frames)).float()

    def describe(self) -> dict[str, Any]:
        """JSON-ready: what made the features (stored with caches and checkpoints)."""
        return {
            "name": self.name,
            "stride": self.stride,
            "grid": list(self.grid),
            "dim": self.dim,
            "weights_sha256": self.weights_sha256,
            "preprocess": self.preprocess.describe(),
            **({} if self.final_norm else {"final_norm": False}),
            **({"key_dim": self.key_dim} if self.key_dim else {}),
        }


def _dinov2_loader() -> Callable[..., tuple[nn.Module, str]]:
    from pipeline.encoders.families.dinov2 import dinov2_vitb14

    return dinov2_vitb14


def _dino_loader() -> Callable[..., tuple[nn.Module, str]]:
    from pipeline.encoders.families.dino import dino_vitb16

    return dino_vitb16


VIT_BACKBONES: dict[str, tuple[str, int, Callable[[], Callable[..., tuple[nn.Module, str]]]]] = {
    "dinov2_vitb14": ("DINOv2", 14, _dinov2_loader),
    "dino_vitb16": ("DINO ViT-B/16", 16, _dino_loader),
}
"""The ViT backbones by name: title, patch stride, and (imported on use) the loader of
(options, image size) -> (ViT, weights sha256)."""


def build_backbone(
    name: str,
    stride: int,
    image_size: int,
    weights: str | None = None,
    random_init: bool = False,
    final_norm: bool = True,
    keys: bool = False,
    runtime: str = "onnxruntime",
) -> FeatureBackbone:
    """EfficientNet-Lite0 at stride 16 (112-d) or 8 (40-d), or DINOv2 ViT-B/14 or DINO ViT-B/16
    patches (768-d), after the final norm or (`final_norm=False`) from the last block, as DINOSAUR
    reads them; with `keys` (the ViTs) each patch also carries the last block's attention keys.
    `runtime`: what runs Lite0 on a CPU (`pipeline.encoders.onnx_runtime`); ViTs run in torch."""
    from pipeline.encoders.base import EncoderOptions
    from pipeline.encoders.torch_encoder import freeze

    options = EncoderOptions(weights=weights, random_init=random_init)
    if name == "efficientnet_lite0":
        from pipeline.encoders.families.efficientnet_lite0 import (
            StrideMap,
            lite0_backbone,
            lite0_preprocess,
        )

        stages = {16: 5, 8: 3}
        if stride not in stages:
            raise InputError(f"Lite0 feature stride must be 8 or 16, got {stride}")
        if not final_norm:
            raise InputError("Lite0 has no final norm to leave out (final_norm is the ViTs')")
        if keys:
            raise InputError("Lite0 has no attention keys (keys are the ViTs')")
        model, sha = lite0_backbone(options)
        from pipeline.encoders.onnx_runtime import on_runtime

        network = on_runtime(StrideMap(model, stages[stride]), runtime, image_size)
        dim = {16: 112, 8: 40}[stride]
        preprocess = lite0_preprocess(image_size)
    elif name in VIT_BACKBONES:
        from pipeline.encoders.families.dinov2 import Tokens, TokensAndKeys

        title, vit_stride, load = VIT_BACKBONES[name]
        if stride != vit_stride:
            raise InputError(f"{title} runs at stride {vit_stride}, got {stride}")
        vit, sha = load()(options, image_size)
        if not final_norm:
            vit.norm = nn.Identity()
        network, dim = (TokensAndKeys(vit) if keys else Tokens(vit, cls=False)), 768
        preprocess = Preprocess(resize=image_size, crop=image_size, interpolation="bicubic")
    else:
        raise InputError(
            f"unknown backbone {name!r}; known: efficientnet_lite0, {', '.join(VIT_BACKBONES)}"
        )
    side = math.ceil(preprocess.crop / stride)
    grid = (side, side)
    key_dim = dim if keys else 0
    return FeatureBackbone(name, stride, freeze(network), preprocess, grid, dim, sha, final_norm,
                           key_dim)  # fmt: skip


def seg_to_input(seg: np.ndarray, preprocess: Preprocess) -> torch.Tensor:
    """(B, H, W) ids -> (B, S, S) ids, resized (nearest) and centre-cropped as the frames are."""
    x = torch.from_numpy(np.ascontiguousarray(seg)).long()[:, None].float()
    h, w = x.shape[-2:]
    scale = preprocess.resize / min(h, w)
    size = (round(h * scale), round(w * scale))
    if size != (h, w):
        x = F.interpolate(x, size=size, mode="nearest-exact")
    top, left = (size[0] - preprocess.crop) // 2, (size[1] - preprocess.crop) // 2
    return x[:, 0, top : top + preprocess.crop, left : left + preprocess.crop].long()


def entity_fractions(
    seg_input: torch.Tensor, ids: list[int], grid: tuple[int, int]
) -> torch.Tensor:
    """(B, S, S) ids -> (B, len(ids), h, w): the fraction of each patch covered by each entity."""
    onehot = torch.stack([(seg_input == i).float() for i in ids], 1)
    return F.adaptive_avg_pool2d(onehot, grid)


def upsample_masks(masks: torch.Tensor, grid: tuple[int, int], size: int) -> torch.Tensor:
    """(B, K, N) patch masks -> (B, K, S, S), bilinear (as DINOSAUR evaluates)."""
    b, k, _ = masks.shape
    return F.interpolate(
        masks.reshape(b, k, *grid), size=(size, size), mode="bilinear", align_corners=False
    )


@contextmanager
def written_atomically(npy: Path, shape: tuple[int, ...]) -> Iterator[np.ndarray]:
    """A float16 array memory-mapped at `<npy>.<pid>.part`, renamed to `npy` only when the block
    ends without an error: an interrupted build leaves no half-written cache behind (its part file
    is deleted by the next build), and two processes building the same cache at once (two
    pretrain jobs over one cache folder) do not collide."""
    remove_stale_parts(npy)
    part = Path(f"{npy}.{os.getpid()}.part")
    out = np.lib.format.open_memmap(str(part), "w+", np.float16, shape)
    yield out
    out.flush()
    del out
    write_npy_checksums(part, npy)
    part.rename(npy)


def _made_from(meta: dict[str, Any], sources: list[VideoSource], backbone: FeatureBackbone) -> bool:
    """Whether a cache's metadata names these sources and this backbone in full."""
    want = json.loads(json.dumps(backbone.describe()))
    return meta.get("sources") == [s.fingerprint for s in sources] and meta.get("backbone") == want


def _rebuild(npy: Path) -> str:
    return f"delete {npy} (a cache) and rerun: the next run rebuilds it"


def remove_stale_parts(npy: Path) -> None:
    """Delete the part files of `npy` whose writing process no longer runs."""
    for part in npy.parent.glob(f"{npy.name}.*.part"):
        pid = part.name[len(npy.name) + 1 : -len(".part")]
        if pid.isdigit() and not _running(int(pid)):
            part.unlink(missing_ok=True)


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the process exists
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        return True
    return True


class FeatureCache:
    """Backbone features of every frame of a list of sources, float16 (T, N, D), built once,
    and optionally of `CropViews` of every episode, float16 (V, T, N, D) in `views`.

    Stored as `<folder>/<key>.npy` + `<key>.json` (crop views: `<key>-views-<digest>.npy`), the key
    a hash of the sources' fingerprints and the backbone's description; an existing cache with
    the same key is reused.
    """

    def __init__(
        self,
        features: np.ndarray,
        offsets: list[int],
        meta: dict[str, Any],
        views: np.ndarray | None = None,
    ) -> None:
        self.features, self.offsets, self.meta, self.views = features, offsets, meta, views

    @staticmethod
    def key(sources: list[VideoSource], backbone: FeatureBackbone) -> str:
        blob = json.dumps(
            {"sources": [s.fingerprint for s in sources], "backbone": backbone.describe()},
            sort_keys=True,
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    @classmethod
    def build(
        cls,
        sources: list[VideoSource],
        backbone: FeatureBackbone,
        folder: Path,
        batch: int = 32,
        progress: bool = True,
        crops: CropViews | None = None,
    ) -> FeatureCache:
        """Load the cache for (sources, backbone[, crops]) in `folder`, computing what's missing."""
        cache = cls._build_frames(sources, backbone, folder, batch, progress)
        if crops is not None and crops.count > 0:
            cache.views = cls._build_views(sources, backbone, folder, batch, progress, crops)
        return cache

    @classmethod
    def _build_frames(
        cls,
        sources: list[VideoSource],
        backbone: FeatureBackbone,
        folder: Path,
        batch: int,
        progress: bool,
    ) -> FeatureCache:
        key = cls.key(sources, backbone)
        npy, meta_path = folder / f"{key}.npy", folder / f"{key}.json"
        if npy.is_file() and meta_path.is_file() and has_checksums(npy):
            meta = json.loads(meta_path.read_text())
            if _made_from(meta, sources, backbone):  # the key is short: check what it stands for
                return cls(load_checked_npy(npy, _rebuild(npy)), meta["offsets"], meta)
        from tqdm.auto import tqdm

        folder.mkdir(parents=True, exist_ok=True)
        total = sum(int(s.lengths.sum()) for s in sources)
        offsets, at = [], 0
        bar = tqdm(total=total, unit="frame", desc=f"cache {backbone.name}", disable=not progress)
        shape = (total, backbone.grid[0] * backbone.grid[1], backbone.width)
        with written_atomically(npy, shape) as out:
            for source in sources:
                offsets.append(at)
                n = int(source.lengths.sum())
                for start in range(0, n, batch):
                    part = slice(start, min(start + batch, n))
                    out[at + part.start : at + part.stop] = backbone(source.frames(part)).numpy()
                    bar.update(part.stop - part.start)
                at += n
        bar.close()
        meta = {
            "offsets": offsets,
            "sources": [s.fingerprint for s in sources],
            "backbone": backbone.describe(),
        }
        meta_path.write_text(json.dumps(meta, indent=2))
        return cls(load_checked_npy(npy, _rebuild(npy)), offsets, json.loads(meta_path.read_text()))

    @classmethod
    def _build_views(
        cls,
        sources: list[VideoSource],
        backbone: FeatureBackbone,
        folder: Path,
        batch: int,
        progress: bool,
        crops: CropViews,
    ) -> np.ndarray:
        """(V, T, N, D) features of every episode's crop views, computed once per (key, crops)."""
        from tqdm.auto import tqdm

        digest = hashlib.sha256(json.dumps(crops.describe(), sort_keys=True).encode()).hexdigest()
        npy = folder / f"{cls.key(sources, backbone)}-views-{digest[:12]}.npy"
        if npy.is_file() and has_checksums(npy):
            return load_checked_npy(npy, _rebuild(npy))
        total = sum(int(s.lengths.sum()) for s in sources)
        n_patches = backbone.grid[0] * backbone.grid[1]
        bar = tqdm(total=total * crops.count, unit="frame", desc="cache crop views",
                   disable=not progress)  # fmt: skip
        at = 0
        with written_atomically(npy, (crops.count, total, n_patches, backbone.width)) as out:
            for index, source in enumerate(sources):
                for episode, (first, length) in enumerate(
                    zip(source.starts, source.lengths, strict=True)
                ):
                    for start in range(first, first + length, batch):
                        part = slice(int(start), int(min(start + batch, first + length)))
                        frames = source.frames(part)
                        for view in range(crops.count):
                            rows = slice(at + part.start, at + part.stop)
                            seen = crops.view(frames, index, episode, view)
                            out[view, rows] = backbone(seen).numpy()
                        bar.update((part.stop - part.start) * crops.count)
                at += int(source.lengths.sum())
        bar.close()
        return load_checked_npy(npy, _rebuild(npy))

    def channel_stats(self, rows: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-channel mean and std over the given frames (training frames only)."""
        x = torch.from_numpy(np.asarray(self.features[np.sort(rows)], dtype=np.float32)).flatten(
            0, 1
        )
        return x.mean(0), x.std(0).clamp_min(1e-4)


def split_episodes(n_episodes: int, holdout: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train, held-out) episode positions; at least one of each when there are two or more."""
    order = np.random.default_rng(seed).permutation(n_episodes)
    n_out = min(max(1, round(holdout * n_episodes)), n_episodes - 1) if n_episodes > 1 else 0
    return np.sort(order[n_out:]), np.sort(order[:n_out])


class ClipSampler:
    """Random clips of L frames `step` apart, sources drawn by mixture weight, then uniformly
    among their clip starts: yields float32 (B, L, N, D) tensors from the cache. When the cache
    holds crop views, each clip is read from one of the 1 + V views (the frames as they are, or
    a crop), drawn uniformly."""

    def __init__(
        self,
        cache: FeatureCache,
        sources: list[VideoSource],
        episodes: list[np.ndarray],
        weights: list[float],
        clip_len: int,
        step: int,
        seed: int,
    ) -> None:
        self.cache, self.clip_len, self.step = cache, clip_len, step
        span = (clip_len - 1) * step
        self.starts: list[np.ndarray] = []
        for source, picks, offset in zip(sources, episodes, cache.offsets, strict=False):
            per = [
                offset + source.starts[e] + np.arange(max(0, source.lengths[e] - span))
                for e in picks
            ]
            self.starts.append(np.concatenate(per) if per else np.zeros(0, np.int64))
        w = np.array(
            [wt if len(s) else 0.0 for wt, s in zip(weights, self.starts, strict=False)],
            dtype=np.float64,
        )
        if w.sum() == 0:
            raise InputError(
                f"no episode is long enough for clips of {clip_len} frames {step} apart"
            )
        self.weights = w / w.sum()
        self.rng = np.random.default_rng(seed)

    def rows(self, batch: int) -> np.ndarray:
        """(B, L) frame rows of the cache."""
        which = self.rng.choice(len(self.starts), size=batch, p=self.weights)
        first = np.array([self.starts[s][self.rng.integers(len(self.starts[s]))] for s in which])
        return first[:, None] + self.step * np.arange(self.clip_len)[None]

    def sample(self, batch: int) -> torch.Tensor:
        rows = self.rows(batch)
        x = np.asarray(self.cache.features[rows.reshape(-1)], dtype=np.float32)
        if self.cache.views is not None:
            view = self.rng.integers(0, 1 + len(self.cache.views), batch)
            for b in np.flatnonzero(view):
                at = slice(b * self.clip_len, (b + 1) * self.clip_len)
                x[at] = self.cache.views[view[b] - 1, rows[b]]
        return torch.from_numpy(x).reshape(batch, self.clip_len, *x.shape[1:])
