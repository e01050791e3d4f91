"""Lite0 on ONNX Runtime against torch, in one run: the network alone and the whole `encode`
(preprocessing included), for each Lite0 encoder of the default profile at its input size.

Run: `pytest tests/bench/bench_onnx_runtime.py -m bench -s`. Prints the median milliseconds of
a batch for each side, one after the other in one process, and torch / ONNX Runtime; checks
the tokens agree.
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


def milliseconds(run, rounds: int = ROUNDS) -> float:
    run()  # warm-up (the first ONNX Runtime call makes and checks its session)
    times = []
    for _ in range(rounds):
        started = time.perf_counter()
        run()
        times.append(time.perf_counter() - started)
    return 1e3 * statistics.median(times)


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
            rows = {}
            for side, net, enc in (("torch", torch_network, eager), ("onnx", network, onnx)):
                rows[side] = (milliseconds(lambda n=net, x=x: n(x)),
                              milliseconds(lambda e=enc, f=frames: e.encode(f)))  # fmt: skip
        print(f"\n{name} at {size} px, batch {batch}: network torch {rows['torch'][0]:.1f} ms, "
              f"onnx {rows['onnx'][0]:.1f} ms ({rows['torch'][0] / rows['onnx'][0]:.2f}x); "
              f"encode torch {rows['torch'][1]:.1f} ms, onnx {rows['onnx'][1]:.1f} ms "
              f"({rows['torch'][1] / rows['onnx'][1]:.2f}x)")  # fmt: skip
