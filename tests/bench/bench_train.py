"""Policy training from cached features against the same policy with the frozen encoder in the loop.

Run: `pytest tests/bench/bench_train.py -m bench -s`. Prints samples/s of both, their ratio, and
the share of each cached step spent waiting for data (goal < 10%). The in-loop side is what BAKU
and LeRobot do: every batch's frames go through the frozen encoder before the policy.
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
from pipeline.policies.baku import BakuConfig, BakuPolicy, masked_mse
from pipeline.policies.data import BatchSampler, load_policy_data
from pipeline.policies.normalize import Normalizer
from pipeline.zoo import build_encoder

CFG = RenderConfig(
    tasks=("button-press",),
    demos_per_task=3,
    cameras=("corner2",),
    resolution=(128, 128),
    segmentation=False,
)
BATCH, STEPS = 32, 6


@pytest.fixture(scope="module")
def stores():
    with tempfile.TemporaryDirectory() as tmp:
        render_demos("metaworld", CFG, Path(tmp) / "demos", progress=False)
        yield DemoStore(Path(tmp) / "demos"), Path(tmp)


def sampler_and_model(demos, features, encoder):
    data = load_policy_data(demos, features)
    if features is None:  # in-loop: tokens are computed per batch; the sampler only gives indices
        data.tokens = None
    n, d = encoder.token_shape
    arch = BakuConfig(
        kind=encoder.kind,
        views=1,
        tokens=n,
        token_dim=d,
        proprio_dim=4,
        text_dim=384,
        action_dim=4,
        layers=4,
    )
    sampler = BatchSampler(
        data,
        np.arange(len(data.starts)),
        arch.history,
        arch.chunk,
        Normalizer.fit(data.proprio),
        Normalizer.fit(data.actions),
        np.zeros((1, 384), np.float32),
    )
    return sampler, BakuPolicy(arch)


def run(sampler, model, frames=None, encoder=None) -> tuple[float, float]:
    """Samples/s and the share of time spent getting batches ready."""
    optim = torch.optim.AdamW(model.parameters(), lr=1e-4)
    rng = np.random.default_rng(0)
    wait = total = 0.0
    for step in range(STEPS + 1):
        t0 = time.perf_counter()
        index = rng.integers(0, len(sampler), BATCH)
        batch = sampler.batch(index)
        if encoder is not None:
            obs = sampler.windows.windows(index).obs_index  # (B, H)
            tokens = encoder.encode(frames[obs.ravel()])  # the frozen encoder, every step
            batch["tokens"] = torch.from_numpy(tokens).view(*obs.shape, 1, *encoder.token_shape)
        t1 = time.perf_counter()
        loss = masked_mse(
            model(batch["tokens"], batch["proprio"], batch["task"]), batch["target"], batch["valid"]
        )
        optim.zero_grad()
        loss.backward()
        optim.step()
        if step:  # the first step warms up
            wait, total = wait + t1 - t0, total + time.perf_counter() - t0
    return STEPS * BATCH / total, wait / total


@pytest.mark.bench
@pytest.mark.parametrize(
    "name,options",
    [
        ("efficientnet_lite0", EncoderOptions(image_size=128)),
        ("resnet50", EncoderOptions(random_init=True)),
    ],
)
def test_cached_vs_encoder_in_the_loop(stores, name, options):
    torch.set_num_threads(2)
    demos, tmp = stores
    encoder = build_encoder(name, options)
    out = tmp / f"{name}.zarr"
    if not out.exists():
        encode_store(demos, encoder, options, out, progress=False)
    features = FeatureStore(out)
    frames = demos.array("frames/corner2")[:]
    cached, loop, waits = [], [], []
    for _ in range(2):
        s, m = sampler_and_model(demos, features, encoder)
        speed, wait = run(s, m)
        cached.append(speed)
        waits.append(wait)
        s, m = sampler_and_model(demos, None, encoder)
        loop.append(run(s, m, frames, encoder)[0])
    ratio = statistics.median(cached) / statistics.median(loop)
    print(
        f"\n{name}: cached {statistics.median(cached):.1f} samples/s, encoder in the loop "
        f"{statistics.median(loop):.1f} samples/s, ratio {ratio:.1f}x; data wait "
        f"{100 * statistics.median(waits):.1f}% of a cached step (goal < 10%)"
    )
    assert ratio > 1 and statistics.median(waits) < 0.10
