"""Training and slot pretraining under torchrun with 2 gloo processes on the CPU: the same
result as one process within float tolerance, rank 0 alone writing, clear refusals."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from safetensors.numpy import load_file

from pipeline.demos.reader import DemoStore
from pipeline.encoders.base import EncoderOptions
from pipeline.features.encode import encode_store
from pipeline.zoo import build_encoder

OPTIONS = EncoderOptions(image_size=64)
ENCODER = "efficientnet_lite0"
TRAIN = {"steps": 12, "batch_size": 8, "width": 32, "layers": 1, "heads": 2, "head_hidden": 32,
         "history": 2, "chunk": 4, "eval_every": 6, "checkpoint_every": 6, "threads": 1,
         "dropout": 0.0}  # fmt: skip
PRETRAIN = {"model": "dinosaur", "image_size": 64, "n_slots": 4, "slot_dim": 32, "feature_dim": 32,
            "decoder_hidden": 32, "steps": 6, "batch_size": 4, "warmup_steps": 1, "log_every": 2,
            "eval_frames": 8, "crop_views": 0, "threads": 1}  # fmt: skip


def manirep(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)  # fmt: skip


def params_file(folder: Path, **sections: dict) -> Path:
    path = folder / "params.yaml"
    base = {"encoders": {ENCODER: {"image_size": 64}}}
    path.write_text(yaml.safe_dump({**base, **sections}))
    return path


@pytest.fixture(scope="module")
def features(tiny_store, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("features") / "f.zarr"
    encode_store(
        DemoStore(tiny_store), build_encoder(ENCODER, OPTIONS), OPTIONS, out, progress=False
    )
    return out


def train_run(tmp: Path, tiny_store: Path, features: Path, **launch: object) -> Path:
    folder = tmp / ("ddp" if launch else "one")
    folder.mkdir()
    params = params_file(folder, train={**TRAIN, **launch})
    done = manirep("train", "--encoder", ENCODER, "--params", str(params),
                   "--demos", str(tiny_store),
                   "--features", str(features), "--out", str(folder / "policy"),
                   "--metrics", str(folder / "metrics.json"), "--no-progress",
                   cwd=Path.cwd())  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return folder


def losses(path: Path) -> np.ndarray:
    with open(path) as f:
        return np.array([float(r["train_loss"] if "train_loss" in r else r["loss"])
                         for r in csv.DictReader(f)])  # fmt: skip


def test_train_with_two_gloo_processes_matches_one(tiny_store, features, tmp_path):
    one = train_run(tmp_path, tiny_store, features)
    two = train_run(tmp_path, tiny_store, features, launcher="torchrun", nproc=2)
    a = load_file(one / "policy" / "policy" / "model.safetensors")
    b = load_file(two / "policy" / "policy" / "model.safetensors")
    assert a.keys() == b.keys()
    # the same global batch, split in two and the gradients averaged: only the order of sums differs
    worst = max(float(np.abs(a[k] - b[k]).max()) for k in a)
    assert worst < 1e-4, worst
    np.testing.assert_allclose(losses(two / "policy" / "log.csv"),
                               losses(one / "policy" / "log.csv"), rtol=1e-4)  # fmt: skip
    assert '"processes": 2' in (two / "metrics.json").read_text()
    assert not list((two / "policy").parent.glob(".policy.resume*"))  # rank 0 cleaned up


def test_pretrain_with_two_gloo_processes_tracks_one(tiny_store, tmp_path):
    runs = {}
    for name, launch in (("one", {}), ("ddp", {"launcher": "torchrun", "nproc": 2})):
        folder = tmp_path / name
        folder.mkdir()
        params = params_file(folder, pretrain={"dinosaur": {**PRETRAIN, **launch}})
        done = manirep("pretrain", "--name", "dinosaur", "--params", str(params), "--demos",
                       str(tiny_store), "--out", str(folder / "slots"), "--cache",
                       str(tmp_path / "cache"), "--no-progress", cwd=Path.cwd())  # fmt: skip
        assert done.returncode == 0, done.stderr[-3000:]
        assert (folder / "slots" / "model.safetensors").is_file()
        runs[name] = losses(folder / "slots" / "loss.csv")
    # each rank draws its own slot-initialisation noise for its half of the batch: close, not equal
    np.testing.assert_allclose(runs["ddp"], runs["one"], rtol=1e-2)


@pytest.mark.parametrize(
    "launch,message",
    [
        ({"launcher": "torchrun", "nproc": 64}, "nproc must be in 1.."),
        ({"launcher": "torchrun", "nproc": 3}, "must be divisible by nproc 3"),
        ({"launcher": "mpirun"}, "launcher must be one of"),
    ],
)
def test_launch_settings_are_refused_before_any_work(tmp_path, launch, message):
    params = params_file(tmp_path, train={**TRAIN, **launch})
    if launch.get("nproc") == 3 and (os.cpu_count() or 1) < 3:
        params = params_file(tmp_path, train={**TRAIN, **launch, "nproc": 2, "batch_size": 9})
        message = "must be divisible by nproc 2"
    done = manirep("train", "--encoder", ENCODER, "--params", str(params), cwd=tmp_path)
    assert done.returncode == 2 and message in done.stderr, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
