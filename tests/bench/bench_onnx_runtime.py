"""Lite0 on ONNX Runtime against torch, in one run: the network alone and the whole `encode`
(preprocessing included), for each Lite0 encoder of the default profile at its input size.

Run: `pytest tests/bench/bench_onnx_runtime.py -m bench -s`. Prints the median milliseconds of
a batch for each side, the sides run in turn round after round, and torch / ONNX Runtime;
checks the tokens agree.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import pytest
import torch

from pipeline.encoders.base import EncoderOptions
from pipeline.zoo import build_encoder

ENCODERS = {"efficientnet_lite0": 96, "efficientnet_lite0_dense": 96, "kmeans_slots": 160}
BATCHES = (1, 12, 32)  # one env, the default's evaluate slots, the encode stage's batch
ROUNDS = 30


def interleaved(runs: dict[str, object], rounds: int = ROUNDS) -> dict[str, float]:
    """Median milliseconds of each of `runs`, run in turn round after round (so that the shared
    machine's drift falls on every side alike), after one warm-up call each (the first ONNX
    Runtime call makes and checks its session)."""
    times: dict[str, list[float]] = {side: [] for side in runs}
    for run in runs.values():
        run()
    for _ in range(rounds):
        for side, run in runs.items():
            started = time.perf_counter()
            run()
            times[side].append(time.perf_counter() - started)
    return {side: 1e3 * statistics.median(t) for side, t in times.items()}


@pytest.mark.bench
@pytest.mark.parametrize("name", list(ENCODERS))
def test_onnx_runtime_against_torch(name):
    size = ENCODERS[name]
    onnx = build_encoder(name, EncoderOptions(image_size=size))
    eager = build_encoder(name, EncoderOptions(image_size=size, runtime="torch"))
    network = getattr(onnx, "network", None) or onnx.backbone.network
    torch_network = getattr(eager, "network", None) or eager.backbone.network
    rng = np.random.default_rng(0)
    for batch in BATCHES:
        frames = rng.integers(0, 256, (batch, 128, 128, 3), dtype=np.uint8)
        x = (onnx.preprocess if hasattr(onnx, "preprocess") else onnx.backbone.preprocess)(frames)
        np.testing.assert_allclose(onnx.encode(frames), eager.encode(frames), rtol=1e-3, atol=1e-3)
        with torch.inference_mode():
            ms = interleaved({
                "network torch": lambda x=x: torch_network(x),
                "network onnx": lambda x=x: network(x),
                "encode torch": lambda f=frames: eager.encode(f),
                "encode onnx": lambda f=frames: onnx.encode(f),
            })  # fmt: skip
        print(f"\n{name} at {size} px, batch {batch}: network torch {ms['network torch']:.1f} "
              f"ms, onnx {ms['network onnx']:.1f} ms "
              f"({ms['network torch'] / ms['network onnx']:.2f}x); encode torch "
              f"{ms['encode torch']:.1f} ms, onnx {ms['encode onnx']:.1f} ms "
              f"({ms['encode torch'] / ms['encode onnx']:.2f}x)")  # fmt: skip
