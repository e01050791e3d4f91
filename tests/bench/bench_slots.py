"""Slot-model training throughput: steps/s from the feature cache vs the backbone every step,
and bfloat16 autocast against float32 for the default profile's slot model.

Run: `pytest tests/bench/bench_slots.py -m bench -s`. Both loops of the first run the same
DINOSAUR step (batch 32, K=8, Lite0 stride-16 features at 224 px, the precision `bf16: auto`
picks, 1 thread); one reads cached features, the other runs the frozen backbone on the batch's
frames first. Prints the ratio (the cache is worth it when the ratio is well above 1), and
k-means slot encoding frames/s. `-k precision` times the default VIDEOSAUR-style step of
params.yaml in both precisions, interleaved, and checks that `auto` picks the faster one.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import pytest
import torch

from pipeline.config import pretrain_section
from pipeline.precision import cpu_capability, use_bf16
from pipeline.slots.checkpoint import build_model
from pipeline.slots.config import PretrainConfig
from pipeline.slots.data import build_backbone

STEPS, BATCH = 8, 32


def _median_step(model, opt, batch_fn, bf16: bool | None = None, steps: int = STEPS) -> float:
    bf16 = use_bf16("auto") if bf16 is None else bf16
    times = []
    for _ in range(steps):
        started = time.perf_counter()
        batch = batch_fn()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss, _ = model.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - started)
    return statistics.median(times[1:])


@pytest.mark.bench
def test_cached_features_vs_backbone_every_step():
    torch.set_num_threads(1)
    backbone = build_backbone("efficientnet_lite0", 16, 224)
    cfg = PretrainConfig()
    model = build_model(cfg, backbone.dim, backbone.grid[0] * backbone.grid[1])
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr)
    frames = np.random.default_rng(0).integers(0, 255, (BATCH, 224, 224, 3), dtype=np.uint8)
    cached = backbone(frames)[:, None].clone()
    t_cache = _median_step(model, opt, lambda: cached)
    t_backbone = _median_step(model, opt, lambda: backbone(frames)[:, None])
    print(
        f"\nDINOSAUR step, batch {BATCH}, 1 thread: cache {1 / t_cache:.2f} steps/s, "
        f"backbone every step {1 / t_backbone:.2f} steps/s, ratio {t_backbone / t_cache:.2f}x"
    )
    assert t_backbone > t_cache


@pytest.mark.bench
@pytest.mark.parametrize("phase", ["frames", "clips"])
def test_precision_auto_picks_the_faster_one_for_the_default_slot_model(phase):
    torch.set_num_threads(1)
    cfg = pretrain_section("params.yaml", "videosaur")
    backbone = build_backbone(cfg.backbone, cfg.feature_stride, cfg.image_size)
    n_patches = backbone.grid[0] * backbone.grid[1]
    torch.manual_seed(0)
    model = build_model(cfg, backbone.dim, n_patches)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr)
    clips = phase == "clips"
    batch, frames = (cfg.batch_size, cfg.clip_len) if clips else (cfg.batch_size * cfg.clip_len, 1)
    features = torch.randn(batch, frames, n_patches, backbone.dim)
    runs = {False: [], True: []}
    for _ in range(3):  # interleaved, so that both precisions see the same machine load
        for bf16 in runs:
            runs[bf16].append(_median_step(model, opt, lambda: features, bf16, steps=4))
    fp32, bf16 = (statistics.median(runs[x]) for x in (False, True))
    auto = use_bf16("auto")
    print(f"\n{cfg.model} {phase} phase, batch {batch} x {frames}, 1 thread, {cpu_capability()}: "
          f"float32 {1 / fp32:.2f} steps/s, bf16 {1 / bf16:.2f} steps/s, "
          f"bf16 / float32 speed {fp32 / bf16:.2f}x; auto picks {'bf16' if auto else 'float32'}")
    picked, other = (bf16, fp32) if auto else (fp32, bf16)
    assert picked <= 1.1 * other


@pytest.mark.bench
def test_kmeans_slot_encoder_frames_per_second():
    from pipeline.encoders.base import EncoderOptions
    from pipeline.zoo import build_encoder

    torch.set_num_threads(2)
    frames = np.random.default_rng(0).integers(0, 255, (BATCH, 128, 128, 3), dtype=np.uint8)
    timings = {}
    for name in ("efficientnet_lite0_dense", "kmeans_slots"):
        encoder = build_encoder(name, EncoderOptions(image_size=224))
        encoder.encode(frames[:4])
        started = time.perf_counter()
        encoder.encode(frames)
        timings[name] = BATCH / (time.perf_counter() - started)
    print(
        f"\nframes/s at 224 px: dense {timings['efficientnet_lite0_dense']:.1f}, "
        f"k-means slots {timings['kmeans_slots']:.1f}"
    )
    assert timings["kmeans_slots"] > 0.3 * timings["efficientnet_lite0_dense"]
