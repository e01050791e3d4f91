"""Store reads with and without the per-chunk crc32c, as ratios measured in one run.

Run: `pytest tests/bench/bench_stores.py -m bench -s`.
- whole-array reads of frames (uint8, zstd) and features (float16, lz4) with the checksum codec,
  against the same bytes written without it (goal: checked / unchecked <= 1.10);
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from pipeline import storage
from pipeline.integrity import shard_files

FRAMES = 2048
KINDS = {  # name: (frame shape, dtype, codec)
    "frames 128x128 uint8 zstd": ((128, 128, 3), "uint8", "zstd"),
    "dense tokens 36x112 float16 lz4": ((36, 112), "float16", "lz4"),
}
LIMIT = 1.10


def values(shape: tuple[int, ...], dtype: str) -> np.ndarray:
    rng = np.random.default_rng(0)
    if dtype == "uint8":  # rendered-looking frames: smooth, so they compress as real ones do
        base = rng.integers(0, 255, (FRAMES // 64, *shape), dtype=np.uint8)
        return np.repeat(base, 64, axis=0)
    return rng.normal(size=(FRAMES, *shape)).astype(dtype)


def write(root: Path, shape, dtype, codec, checked: bool) -> zarr.Array:
    group = zarr.open_group(root, mode="w")
    codec_obj = storage.compressor(codec)
    compressors = [c for c in (codec_obj, storage.CHECKSUM if checked else None) if c is not None]
    array = group.create_array("x", shape=(FRAMES, *shape), dtype=dtype, chunks=(32, *shape),
                               shards=(512, *shape), compressors=compressors,
                               chunk_key_encoding=storage.CHUNK_KEYS, fill_value=0)  # fmt: skip
    array[:] = values(shape, dtype)
    return zarr.open_group(root, mode="r")["x"]


def timed(fn) -> float:
    started = time.perf_counter()
    fn()
    return time.perf_counter() - started


@pytest.mark.bench
@pytest.mark.parametrize("kind", list(KINDS))
def test_checksum_read_cost(kind):
    shape, dtype, codec = KINDS[kind]
    with tempfile.TemporaryDirectory() as tmp:
        plain = write(Path(tmp) / "plain", shape, dtype, codec, checked=False)
        checked = write(Path(tmp) / "checked", shape, dtype, codec, checked=True)
        assert np.array_equal(plain[:], checked[:])
        runs = [(timed(lambda: plain[:]), timed(lambda: checked[:])) for _ in range(15)]
        plain_s = statistics.median(r[0] for r in runs)
        checked_s = statistics.median(r[1] for r in runs)
        size = sum(p.stat().st_size for p in (Path(tmp) / "checked").rglob("c.*"))
        assert len(shard_files(checked)) == FRAMES // 512
    ratio = checked_s / plain_s
    print(f"\n{kind}: {FRAMES} frames, {size / 2**20:.1f} MiB; whole read checked / unchecked "
          f"{ratio:.3f} (limit {LIMIT}: {'within' if ratio <= LIMIT else 'OVER'}); "
          f"{size / 2**20 / checked_s:.0f} MiB/s checked")  # fmt: skip
