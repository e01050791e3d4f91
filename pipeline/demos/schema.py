"""The demo store's layout: which arrays it holds, their per-frame shapes and codecs.

Shape legend: T frames of all episodes back to back, H, W image size, S state, P proprio, A action.

    <store>/zarr.json            attributes under "manirep" (schema, producer, request, fingerprint)
    <store>/frames/<camera>      uint8 (T, H, W, 3)    zstd
    <store>/seg/<camera>         uint8 (T, H, W)       zstd, entity ids (optional)
    <store>/state                float64 (T, S)
    <store>/proprio              float32 (T, P)
    <store>/action               float32 (T, A)
    <store>/reward               float32 (T,)
    <store>/success              bool (T,)
    <store>/episodes.parquet     one row per episode
"""

from __future__ import annotations

from dataclasses import dataclass

import pyarrow as pa

SCHEMA = "manirep.demos/2"  # /2: every chunk carries a crc32c

EPISODE_COLUMNS = pa.schema(
    [
        ("episode", pa.int64()),
        ("start", pa.int64()),
        ("length", pa.int64()),
        ("task", pa.string()),
        ("task_id", pa.int64()),
        ("index", pa.int64()),
        ("instruction", pa.string()),
        ("seed", pa.int64()),
        ("attempts", pa.int64()),
        ("success", pa.bool_()),
        ("condition", pa.string()),
        ("condition_value", pa.string()),
        ("digest", pa.string()),
    ]
)


@dataclass(frozen=True)
class ArraySpec:
    """One per-frame array of a store."""

    name: str
    frame_shape: tuple[int, ...]
    dtype: str
    codec: str


def demo_arrays(
    cameras: tuple[str, ...],
    height: int,
    width: int,
    segmentation: bool,
    state_dim: int,
    proprio_dim: int,
    action_dim: int,
) -> tuple[ArraySpec, ...]:
    """The arrays of a demo store with these cameras and sizes, in a fixed order."""
    specs = [ArraySpec(f"frames/{c}", (height, width, 3), "uint8", "zstd") for c in cameras]
    if segmentation:
        specs += [ArraySpec(f"seg/{c}", (height, width), "uint8", "zstd") for c in cameras]
    specs += [
        ArraySpec("state", (state_dim,), "float64", "lz4"),
        ArraySpec("proprio", (proprio_dim,), "float32", "lz4"),
        ArraySpec("action", (action_dim,), "float32", "lz4"),
        ArraySpec("reward", (), "float32", "lz4"),
        ArraySpec("success", (), "bool", "lz4"),
    ]
    return tuple(specs)
