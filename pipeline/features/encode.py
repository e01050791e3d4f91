"""The encode job: run one frozen encoder once over a demo store into a feature store.

Batched, under `inference_mode`, with a deliberate thread count; resumable per episode (the
store writer keeps finished episodes of an interrupted run). The store records the encoder's
name, kind, token shape, weights sha256 and preprocessing, and the demo store's fingerprint.
Shape legend: L episode length, B batch, N tokens, D dim.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from pipeline.demos.reader import DemoStore
from pipeline.demos.schema import EPISODE_COLUMNS
from pipeline.demos.writer import StoreWriter
from pipeline.encoders.base import EncoderOptions, FrozenEncoder
from pipeline.encoders.identity import encoder_fingerprint
from pipeline.errors import InputError
from pipeline.features.schema import SCHEMA, feature_arrays
from pipeline.mapping import to_mapping
from pipeline.zoo import build_encoder


@dataclass(frozen=True)
class EncodeSummary:
    """What an encode run did."""

    episodes: int
    encoded_episodes: int
    frames: int
    seconds: float

    def as_dict(self) -> dict[str, float]:
        fps = self.frames / self.seconds if self.seconds > 0 else 0.0
        return {"episodes": self.episodes, "encoded_episodes": self.encoded_episodes,
                "frames": self.frames, "seconds": round(self.seconds, 2),
                "frames_per_second": round(fps, 2)}  # fmt: skip


def encoder_attrs(encoder: FrozenEncoder, options: EncoderOptions) -> dict[str, Any]:
    """What a feature store says about the encoder that made it."""
    return {
        "name": encoder.name,
        "kind": encoder.kind,
        "token_shape": list(encoder.token_shape),
        "weights_sha256": encoder.weights_sha256,
        "preprocessing": encoder.preprocessing,
        "options": to_mapping(options),
        "fingerprint": encoder_fingerprint(encoder),
    }


def encode_frames(
    encoder: FrozenEncoder,
    frames: np.ndarray,
    seg: np.ndarray | None,
    batch_size: int,
    with_masks: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """One episode's (L, H, W, 3) uint8 [+ (L, H, W) ids] -> (L, N, D) float32 [+ masks].

    Stateless encoders see batches of `batch_size` frames; a stateful one (VIDEOSAUR-style) sees
    the episode's frames in order, one step of one stream at a time.
    """
    step = 1 if getattr(encoder, "stateful", False) else batch_size
    tokens, masks = [], []
    for start in range(0, len(frames), step):
        part = slice(start, start + step)
        seg_part = None if seg is None else seg[part]
        if with_masks:
            t, m = encoder.encode_with_masks(frames[part], seg_part)  # type: ignore[attr-defined]
            masks.append(m)
        else:
            t = encoder.encode(frames[part], seg_part)
        tokens.append(t)
    return np.concatenate(tokens), (np.concatenate(masks) if with_masks else None)


EpisodeEncoder = Callable[[list[int]], Iterable[dict[str, np.ndarray]]]
"""Episode numbers -> each one's arrays (`tokens/<camera>`, `masks/<camera>`), in that order."""


def local_episodes(
    demos: DemoStore, encoder: FrozenEncoder, batch_size: int
) -> EpisodeEncoder:
    """The episodes encoded one after another in this process."""
    with_masks = getattr(encoder, "mask_shape", None) is not None

    def run(episodes: list[int]) -> Iterator[dict[str, np.ndarray]]:
        for episode in episodes:
            window = demos.episode_slice(episode)
            yield encode_episode(demos, encoder, window, batch_size, with_masks)

    return run


def encode_store(
    demos: DemoStore,
    encoder: FrozenEncoder,
    options: EncoderOptions,
    out: Path,
    batch_size: int = 32,
    threads: int = 0,
    overwrite: bool = False,
    progress: bool = True,
    episodes_by: EpisodeEncoder | None = None,
) -> EncodeSummary:
    """Encode every frame of every camera of `demos` with `encoder` into a feature store at `out`.

    `episodes_by` computes the arrays of the episodes still to do (default: in this process; see
    `pipeline.scale.ray_encode` for Ray actors); this process alone writes the store, in episode
    order, so the store is the same whichever computes them."""
    if batch_size <= 0:
        raise InputError(f"batch_size must be positive, got {batch_size}")
    if threads > 0:
        torch.set_num_threads(threads)
    if encoder.needs_segmentation and not demos.request.get("segmentation"):
        raise InputError(
            f"{encoder.name} needs segmentation maps; {demos.path} was rendered without"
        )
    mask_shape = getattr(encoder, "mask_shape", None)
    arrays = feature_arrays(demos.cameras, encoder.token_shape, mask_shape)
    request = {"encoder": encoder_attrs(encoder, options), "source": demos.fingerprint,
               "cameras": list(demos.cameras), "schema": SCHEMA}  # fmt: skip
    writer = StoreWriter(out, SCHEMA, arrays, request, 256, 2048, overwrite, EPISODE_COLUMNS)
    done = {row["episode"] for row in writer.rows}
    frames_before, encoded, started = writer.frames, 0, time.perf_counter()
    bar = tqdm(total=demos.n_frames, initial=frames_before, unit="frame",
               desc=f"encode {encoder.name}", disable=not progress)  # fmt: skip
    pending = [e for e in range(demos.n_episodes) if e not in done]
    episodes_by = episodes_by or local_episodes(demos, encoder, batch_size)
    for episode, arrays_of in zip(pending, episodes_by(pending), strict=True):
        window = demos.episode_slice(episode)
        row = {
            k: _plain(v[episode]) for k, v in demos.episodes.items() if k not in ("start", "length")
        }
        writer.add_episode({k: row[k] for k in row if k not in ("episode", "digest")}, arrays_of)
        encoded += 1
        bar.update(window.stop - window.start)
    bar.close()
    seconds = time.perf_counter() - started
    writer.finish({"source_path": str(demos.path), "arrays": [s.name for s in arrays],
                   "tasks": list(demos.tasks),
                   "instructions": demos.attrs.get("instructions", {})})  # fmt: skip
    return EncodeSummary(len(writer.rows), encoded, writer.frames - frames_before, seconds)


def encode_episode(
    demos: DemoStore, encoder: FrozenEncoder, window: slice, batch_size: int, with_masks: bool
) -> dict[str, np.ndarray]:
    """One episode's float16 tokens (and masks) per camera."""
    out = {}
    for camera in demos.cameras:
        frames = demos.array(f"frames/{camera}")[window]
        seg = demos.array(f"seg/{camera}")[window] if encoder.needs_segmentation else None
        encoder.reset(1)
        tokens, masks = encode_frames(encoder, frames, seg, batch_size, with_masks)
        out[f"tokens/{camera}"] = tokens.astype(np.float16)
        if masks is not None:
            out[f"masks/{camera}"] = masks.astype(np.float16)
    return out


def _plain(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def build_and_encode(
    demo_path: Path, name: str, options: EncoderOptions, out: Path, **kwargs: Any
) -> EncodeSummary:
    """Open the demo store, build encoder `name`, and encode (see `encode_store`)."""
    demos = DemoStore(demo_path)
    encoder = build_encoder(name, options)
    return encode_store(demos, encoder, options, out, **kwargs)
