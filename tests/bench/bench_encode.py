"""Encode stage and feature-store reads, each as a ratio measured in one run.

Run: `pytest tests/bench/bench_encode.py -m bench -s`.
- encode stage frames/s against the bare model forward on the same batches (goal >= 0.85);
- random window reads from a feature store against the same arrays held in RAM as numpy;
- bytes per frame on disk for each kind;
- bf16 autocast: speed and error against float32.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.config import RenderConfig
from pipeline.demos.reader import DemoStore
from pipeline.demos.render import render_demos
from pipeline.encoders.base import EncoderOptions
from pipeline.features.encode import encode_store
from pipeline.features.reader import FeatureStore
from pipeline.zoo import build_encoder

CFG = RenderConfig(
    tasks=("button-press", "drawer-open"),
    demos_per_task=3,
    cameras=("corner2",),
    resolution=(128, 128),
    segmentation=False,
)
BATCH = 32
HISTORY, CHUNK = 4, 10


@pytest.fixture(scope="module")
def demos():
    with tempfile.TemporaryDirectory() as tmp:
        render_demos("metaworld", CFG, Path(tmp) / "demos", progress=False)
        yield DemoStore(Path(tmp) / "demos")


def bare_forward(encoder, frames: np.ndarray) -> float:
    """Seconds for the network alone (preprocessing included) over the same batches."""
    started = time.perf_counter()
    for start in range(0, len(frames), BATCH):
        encoder.encode(frames[start : start + BATCH])
    return time.perf_counter() - started


def stage(encoder, options, demos: DemoStore) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        encode_store(
            demos, encoder, options, Path(tmp) / "f.zarr", batch_size=BATCH, progress=False
        )
        return time.perf_counter() - started


@pytest.mark.bench
@pytest.mark.parametrize("name", ["efficientnet_lite0", "efficientnet_lite0_dense"])
def test_encode_stage_vs_bare_forward(demos, name):
    torch.set_num_threads(2)
    options = EncoderOptions(image_size=128)
    encoder = build_encoder(name, options)
    frames = demos.array("frames/corner2")[:]
    bare, staged = [], []
    for _ in range(3):
        bare.append(len(frames) / bare_forward(encoder, frames))
        staged.append(len(frames) / stage(encoder, options, demos))
    ratio = statistics.median(staged) / statistics.median(bare)
    print(
        f"\n{name}: stage {statistics.median(staged):.1f} frames/s, bare forward "
        f"{statistics.median(bare):.1f} frames/s, ratio {ratio:.2f} (goal >= 0.85)"
    )
    assert ratio >= 0.85


@pytest.mark.bench
@pytest.mark.parametrize("name", ["efficientnet_lite0", "efficientnet_lite0_dense"])
def test_bf16_speed_and_error(demos, name):
    frames = demos.array("frames/corner2")[:128]
    f32 = build_encoder(name, EncoderOptions(image_size=128))
    b16 = build_encoder(name, EncoderOptions(image_size=128, dtype="bfloat16"))
    t32 = statistics.median(bare_forward(f32, frames) for _ in range(3))
    t16 = statistics.median(bare_forward(b16, frames) for _ in range(3))
    a, b = f32.encode(frames[:32]), b16.encode(frames[:32])
    rel = np.linalg.norm(a - b) / np.linalg.norm(a)
    cos = np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) + 1e-12)
    print(
        f"\n{name}: bf16 speed-up {t32 / t16:.2f}x, relative error {rel:.4f}, "
        f"min token cosine {cos.min():.4f}"
    )


@pytest.mark.bench
@pytest.mark.parametrize("name", ["efficientnet_lite0", "efficientnet_lite0_dense"])
def test_window_reads_vs_ram_and_bytes_per_frame(demos, name):
    options = EncoderOptions(image_size=128)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "f.zarr"
        encode_store(demos, build_encoder(name, options), options, path, progress=False)
        store = FeatureStore(path)
        on_disk = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
        tokens = store.tokens("corner2")
        ram = tokens[:]
        sampler = store.windows(HISTORY, CHUNK)
        rng = np.random.default_rng(0)
        picks = [sampler.windows(rng.integers(0, len(sampler), 64)) for _ in range(20)]

        def read(source) -> float:
            started = time.perf_counter()
            for w in picks:
                index = w.obs_index.ravel()
                lo, hi = index.min(), index.max() + 1  # one contiguous read, then gather
                source[lo:hi][index - lo]
            return time.perf_counter() - started

        zarr_s = statistics.median(read(tokens) for _ in range(3))
        ram_s = statistics.median(read(ram) for _ in range(3))
        loaded_s = statistics.median(_timed(lambda: store.load()) for _ in range(3))
    n, d = store.token_shape
    print(
        f"\n{name} ({store.kind}, {n}x{d} float16): "
        f"{on_disk / store.n_frames:.0f} bytes/frame on disk "
        f"({n * d * 2} raw); random windows from zarr {1 / zarr_s:.2f} vs RAM {1 / ram_s:.2f} "
        f"batches/s, ratio {ram_s / zarr_s:.3f}; whole store into RAM in {loaded_s * 1e3:.0f} ms"
    )


def _timed(fn) -> float:
    started = time.perf_counter()
    fn()
    return time.perf_counter() - started
