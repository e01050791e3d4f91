"""Scale-out on this machine's 2 cores, each side by side in one run, outputs compared.

Run: `pytest tests/bench/bench_scale.py -m bench -s`.
- encode: a local Ray cluster with 2 workers vs 1 (1 torch thread each; actor start included, as
  a stage pays it), and the stores byte-for-byte equal to a local run's;
- evaluate: Ray with 2 actors vs 1 (1 thread each), episodes equal to the local backend's;
- train: torchrun with 2 gloo processes vs plain python with 1 (1 thread each), final weights
  within float tolerance (dropout 0: DDP on a split batch only changes the order of sums).
Each figure is the median of `REPEATS` runs.
"""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
import yaml

from pipeline.config import EvalConfig, Params, RenderConfig, TrainConfig
from pipeline.demos.reader import DemoStore
from pipeline.demos.render import render_demos
from pipeline.encoders.base import EncoderOptions
from pipeline.eval.evaluate import evaluate
from pipeline.features.encode import encode_store
from pipeline.features.reader import FeatureStore
from pipeline.policies.fit import fit_policy
from pipeline.scale.ray_encode import ray_episodes
from pipeline.zoo import build_encoder

pytestmark = pytest.mark.bench
CFG = RenderConfig(tasks=("button-press", "drawer-open"), demos_per_task=4, cameras=("corner2",),
                   resolution=(128, 128), segmentation=False)  # fmt: skip
ENCODER, OPTIONS, REPEATS = "efficientnet_lite0_dense", EncoderOptions(), 2


@pytest.fixture(scope="module")
def demos():
    with tempfile.TemporaryDirectory() as tmp:
        render_demos("metaworld", CFG, Path(tmp) / "demos", progress=False)
        yield Path(tmp) / "demos"


def timed(run) -> tuple[float, object]:
    seconds, result = [], None
    for _ in range(REPEATS):
        started = time.perf_counter()
        result = run()
        seconds.append(time.perf_counter() - started)
    return statistics.median(seconds), result


def encode_with(demos: Path, workers: int) -> np.ndarray:
    with tempfile.TemporaryDirectory() as tmp:
        by = None if workers == 0 else ray_episodes(demos, ENCODER, OPTIONS, 32, 1, workers)
        encoder = build_encoder(ENCODER, OPTIONS)
        encode_store(DemoStore(demos), encoder, OPTIONS, Path(tmp) / "f.zarr", 32, 1, False, False,
                     by)  # fmt: skip
        return FeatureStore(Path(tmp) / "f.zarr").load()


def test_ray_encode_two_workers_vs_one(demos):
    torch.set_num_threads(1)
    local_s, local = timed(lambda: encode_with(demos, 0))
    one_s, one = timed(lambda: encode_with(demos, 1))
    two_s, two = timed(lambda: encode_with(demos, 2))
    frames = len(local)
    print(f"\nencode {ENCODER}, {frames} frames at 128 px, 1 thread per worker, "
          f"median of {REPEATS}:"
          f"\n  local {frames / local_s:.1f} frames/s, ray x1 {frames / one_s:.1f}, "
          f"ray x2 {frames / two_s:.1f}; ray 2 vs 1 workers: {one_s / two_s:.2f}x; "
          f"stores equal to local: "
          f"{np.array_equal(one, local) and np.array_equal(two, local)}")  # fmt: skip
    assert np.array_equal(two, local)


@pytest.fixture(scope="module")
def policy(demos):
    with tempfile.TemporaryDirectory() as tmp:
        options = EncoderOptions(image_size=128)
        encoder = build_encoder("efficientnet_lite0", options)
        encode_store(DemoStore(demos), encoder, options, Path(tmp) / "f.zarr", progress=False)
        train = TrainConfig(steps=30, batch_size=16, eval_every=30, checkpoint_every=30)
        params = Params(encoders={"efficientnet_lite0": options}, train=train)
        fit_policy(params, "efficientnet_lite0", 0, demos, Path(tmp) / "f.zarr", Path(tmp) / "p",
                   progress=False)  # fmt: skip
        yield params, Path(tmp) / "p" / "policy"


def rollouts(params: Params, demos: Path, policy: Path, **backend: object) -> list[tuple]:
    cfg = EvalConfig(conditions=("id",), episodes_per_task=4, horizon=80, envs=2, threads=1,
                     videos_per_condition=0, check_frames=0, **backend)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        evaluate(dataclasses.replace(params, evaluate=cfg), "efficientnet_lite0", 0,
                 Path(tmp) / "e", demos, policy, progress=False)  # fmt: skip
        rows = pq.read_table(Path(tmp) / "e" / "episodes.parquet").to_pylist()
    return [(r["task"], r["index"], r["success"], r["steps"]) for r in rows]


def test_ray_evaluate_two_actors_vs_one(demos, policy):
    params, folder = policy
    local_s, local = timed(lambda: rollouts(params, demos, folder, workers=2))
    one_s, one = timed(lambda: rollouts(params, demos, folder, backend="ray", workers=1))
    two_s, two = timed(lambda: rollouts(params, demos, folder, backend="ray", workers=2))
    n = len(local)
    print(f"\nevaluate: {n} rollouts of 80 steps, waves of 2 envs, 1 thread, median of {REPEATS}:"
          f"\n  local (2 env processes) {n / local_s:.2f} rollouts/s, ray x1 {n / one_s:.2f}, "
          f"ray x2 {n / two_s:.2f}; ray 2 vs 1 actors: {one_s / two_s:.2f}x; "
          f"episodes equal to local: {one == local and two == local}")  # fmt: skip
    assert two == local


def train_with(folder: Path, demos: Path, features: Path, **launch: object) -> dict:
    params = folder / "params.yaml"
    # the default profile's policy (params.yaml), dropout 0 so that the weights can be compared
    train = {"history": 2, "chunk": 10, "width": 192, "layers": 3, "heads": 4, "head_hidden": 256,
             "steps": 40, "batch_size": 32, "threads": 1, "dropout": 0.0, "eval_every": 40,
             "checkpoint_every": 40, **launch}  # fmt: skip
    params.write_text(yaml.safe_dump({"encoders": {ENCODER: {}}, "train": train}))
    out = folder / f"policy-{launch.get('nproc', 1)}"
    command = [sys.executable, "-m", "pipeline.cli", "train", "--encoder", ENCODER, "--params",
               str(params), "--demos", str(demos), "--features", str(features), "--out", str(out),
               "--metrics", str(out) + ".json", "--overwrite", "--no-progress"]  # fmt: skip
    subprocess.run(
        command, check=True, capture_output=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}
    )
    return json.loads(Path(str(out) + ".json").read_text())


def test_torchrun_train_two_processes_vs_one(demos):
    from safetensors.numpy import load_file

    with tempfile.TemporaryDirectory() as tmp:
        features = Path(tmp) / "f.zarr"
        encode_store(DemoStore(demos), build_encoder(ENCODER, OPTIONS), OPTIONS, features,
                     progress=False)  # fmt: skip
        one_s, one = timed(lambda: train_with(Path(tmp), demos, features))
        two_s, two = timed(lambda: train_with(Path(tmp), demos, features, launcher="torchrun",
                                              nproc=2))  # fmt: skip
        a = load_file(str(Path(tmp) / "policy-1" / "policy" / "model.safetensors"))
        b = load_file(str(Path(tmp) / "policy-2" / "policy" / "model.safetensors"))
        worst = max(float(np.abs(a[k] - b[k]).max()) for k in a)
    print(f"\ntrain (dense tokens, the default profile's policy, batch 32, 40 steps, "
          f"1 thread each), median of {REPEATS}:"
          f"\n  python x1 {one['samples_per_second']:.0f} samples/s, torchrun x2 "
          f"{two['samples_per_second']:.0f}; 2 vs 1 processes: "
          f"{two['samples_per_second'] / one['samples_per_second']:.2f}x steady, "
          f"{one_s / two_s:.2f}x wall (process start included); "
          f"largest weight difference {worst:.2g}")  # fmt: skip
    assert worst < 1e-3
