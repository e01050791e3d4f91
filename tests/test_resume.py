"""Resume after a kill: every stage, SIGKILLed mid-run and rerun, ends with an uninterrupted run's
outputs; slot pretraining's resume checkpoint, in process, at every save of both VIDEOSAUR phases.

The kill tests run the stages as DVC does (`python stages/<stage>.py ...`) on a tiny params file,
kill each once it has stored some progress (a finished episode, a checkpoint, a finished
condition), rerun it, and compare with a run that was never stopped in another folder.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import torch
import yaml

from tests.conftest import REPO

PARAMS = {
    "render": {
        "metaworld": {
            "tasks": ["button-press"],
            "demos_per_task": 4,
            "cameras": ["corner2"],
            "resolution": [32, 32],
            "chunk_frames": 16,
            "shard_frames": 64,
        }
    },
    "encoders": {"efficientnet_lite0": {"image_size": 96}},
    "encode": {"batch_size": 8, "threads": 1},
    "sweep": {"suites": ["metaworld"], "encoders": ["efficientnet_lite0"], "seeds": [0]},
    "train": {
        "steps": 400, "batch_size": 8, "width": 32, "layers": 1,
        "heads": 2, "head_hidden": 32, "history": 2, "chunk": 4, "eval_every": 50,
        "checkpoint_every": 50, "val_fraction": 0.0, "threads": 1,
    },
    "evaluate": {
        "conditions": ["id", "textures"], "episodes_per_task": 2,
        "horizon": 20, "envs": 1, "workers": 0, "videos_per_condition": 1, "check_frames": 0,
    },
    "pretrain": {
        "dinosaur": {
            "model": "dinosaur", "suite": "metaworld", "image_size": 64, "n_slots": 4,
            "target_norm": "patch", "slot_dim": 32, "feature_dim": 32, "decoder_hidden": 32,
            "steps": 150, "batch_size": 4, "warmup_steps": 1, "eval_frames": 8, "log_every": 5,
            "score_every": 10, "checkpoint_every": 20, "crop_views": 1, "threads": 1,
        }
    },
}  # fmt: skip
# one torch thread: on a shared machine more threads spin against other jobs and crawl
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1",
       "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}  # fmt: skip


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """A folder with `params.yaml` (the tiny profile above); stages run in it."""
    root = tmp_path_factory.mktemp("resume")
    (root / "params.yaml").write_text(yaml.safe_dump(PARAMS))
    return root


def stage(work: Path, name: str, *args: str | Path) -> list[str]:
    """The command line of DVC stage `name` on the tiny params file."""
    script = str(REPO / "stages" / f"{name}.py")
    return [sys.executable, script, "--params", str(work / "params.yaml"), *map(str, args),
            "--no-progress"]  # fmt: skip


def run(args: list[str], cwd: Path) -> str:
    """Run to completion; its stdout and stderr."""
    done = subprocess.run(args, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"{args} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout + done.stderr


def kill_when(args: list[str], cwd: Path, ready: Callable[[], bool], timeout: float = 180) -> None:
    """Start `args`, SIGKILL its process group as soon as `ready()` holds (polled); fail when the
    command ends (or the time runs out) before that."""
    log = cwd / f"killed-{time.monotonic_ns()}.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(args, cwd=cwd, env=ENV, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + timeout
    try:
        while not ready():
            assert proc.poll() is None, f"ended before the kill:\n{log.read_text()}"
            assert time.monotonic() < deadline, f"no progress in {timeout} s:\n{log.read_text()}"
            time.sleep(0.005)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, f"ended before the kill:\n{log.read_text()}"


def files(folder: Path) -> dict[str, bytes]:
    """Every file under `folder` by relative path, with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}  # fmt: skip


def assert_same_files(a: Path, b: Path) -> None:
    have, want = files(a), files(b)
    assert sorted(have) == sorted(want)
    assert [k for k in want if have[k] != want[k]] == []


def partial_episodes(out: Path) -> Callable[[], bool]:
    """Whether a store writer's partial store beside `out` holds a finished episode."""
    return lambda: any(out.parent.glob(f".{out.name}.partial-*/episodes.parquet"))


def metrics(path: Path) -> dict:
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def demos(work) -> Path:
    """The demo store of an uninterrupted render."""
    out = work / "clean" / "demos"
    run(stage(work, "render", "--out", out, "--previews", work / "clean" / "previews"), work)
    return out


@pytest.fixture(scope="module")
def features(work, demos) -> Path:
    """The feature store of an uninterrupted encode."""
    out = work / "clean" / "features.zarr"
    run(stage(work, "encode", "--encoder", "efficientnet_lite0", "--demos", demos, "--out", out),
        work)  # fmt: skip
    return out


@pytest.fixture(scope="module")
def policy(work, demos, features) -> Path:
    """The output folder of an uninterrupted train."""
    out = work / "clean" / "policy"
    run(stage(work, "train", "--encoder", "efficientnet_lite0", "--demos", demos, "--features",
              features, "--out", out), work)  # fmt: skip
    return out


@pytest.mark.slow
def test_render_resumes_from_its_finished_episodes(work, demos):
    out, previews, summary = work / "cut" / "demos", work / "cut" / "previews", work / "render.json"
    args = stage(work, "render", "--out", out, "--previews", previews, "--metrics", summary)
    kill_when(args, work, partial_episodes(out))
    assert not out.exists()
    run(args, work)
    assert 0 < metrics(summary)["rendered_episodes"] < metrics(summary)["episodes"] == 4
    assert_same_files(out, demos)
    assert_same_files(previews, work / "clean" / "previews")


@pytest.mark.slow
def test_encode_resumes_from_its_finished_episodes(work, demos, features):
    out, summary = work / "cut" / "features.zarr", work / "encode.json"
    args = stage(work, "encode", "--encoder", "efficientnet_lite0", "--demos", demos, "--out", out,
                 "--metrics", summary)  # fmt: skip
    kill_when(args, work, partial_episodes(out))
    assert not out.exists()
    run(args, work)
    assert 0 < metrics(summary)["encoded_episodes"] < metrics(summary)["episodes"]
    assert_same_files(out, features)


@pytest.mark.slow
def test_pretrain_resumes_from_its_checkpoint(work, demos):
    outs = {}
    for name in ("whole", "cut"):
        outs[name] = work / name / "slots" / "dinosaur"
    args = {name: stage(work, "pretrain", "--name", "dinosaur", "--demos", demos, "--out", out,
                        "--cache", work / "cache", "--metrics", work / f"{name}-pretrain.json")
            for name, out in outs.items()}  # fmt: skip
    run(args["whole"], work)
    state = outs["cut"].parent / ".dinosaur.resume" / "state.pt"
    kill_when(args["cut"], work, state.is_file)
    assert not (outs["cut"] / "model.safetensors").exists()
    assert torch.load(state, weights_only=True)["step"] < 150
    assert "pretrain: resuming from" in run(args["cut"], work)
    assert not state.parent.exists()
    for name in ("model.safetensors", "config.json", "loss.csv", "scores.csv", "loss.json"):
        assert (outs["cut"] / name).read_bytes() == (outs["whole"] / name).read_bytes(), name
    a, b = (metrics(work / f"{n}-pretrain.json") for n in ("whole", "cut"))
    assert {**a, "steps_per_second": 0} == {**b, "steps_per_second": 0}


@pytest.mark.slow
def test_train_resumes_from_its_checkpoint(work, demos, features, policy):
    out = work / "cut" / "policy"
    args = stage(work, "train", "--encoder", "efficientnet_lite0", "--demos", demos,
                 "--features", features, "--out", out)  # fmt: skip
    last = out.parent / ".policy.resume" / "last"
    # weights, optimizer state and log are swapped in together: any moment after the first is safe
    kill_when(args, work, lambda: (last / "log.csv").is_file())
    assert not (out / "policy").exists()
    run(args, work)
    assert not last.parent.exists()
    for name in ("policy/model.safetensors", "policy/config.json", "log.csv"):
        assert (out / name).read_bytes() == (policy / name).read_bytes(), name


def episodes(folder: Path) -> list[dict]:
    """The per-episode rows less their wall time."""
    return [{k: v for k, v in r.items() if k != "seconds"}
            for r in pq.read_table(folder / "episodes.parquet").to_pylist()]  # fmt: skip


@pytest.mark.slow
def test_evaluate_skips_the_conditions_it_finished(work, demos, policy):
    outs = {name: work / name / "eval" for name in ("whole", "cut")}
    args = {name: stage(work, "evaluate", "--encoder", "efficientnet_lite0", "--demos", demos,
                        "--policy", policy / "policy", "--out", out)
            for name, out in outs.items()}  # fmt: skip
    run(args["whole"], work)
    finished = lambda: list(work.joinpath("cut").glob(".eval.partial-*/id.parquet"))  # noqa: E731
    kill_when(args["cut"], work, lambda: bool(finished()))
    assert not (outs["cut"] / "summary.json").exists()
    (kept,) = finished()
    kept_timings = json.loads(pq.read_schema(kept).metadata[b"timings"])
    run(args["cut"], work)
    assert not list(outs["cut"].parent.glob(".eval.partial-*"))
    assert episodes(outs["cut"]) == episodes(outs["whole"])
    cut, whole = (json.loads((outs[n] / "summary.json").read_text()) for n in ("cut", "whole"))
    assert cut["timings"]["id"] == kept_timings  # the rerun skipped `id`
    assert {**cut, "timings": None} == {**whole, "timings": None}
    assert sorted(p.name for p in (outs["cut"] / "videos").iterdir()) == sorted(
        p.name for p in (outs["whole"] / "videos").iterdir()
    )


# slot pretraining in process: a kill is an exception right after the n-th checkpoint save

SLOTS = {
    "image_size": 64, "steps": 10, "warmup_steps": 1, "log_every": 2, "batch_size": 4,
    "eval_frames": 6, "n_slots": 4, "decoder_hidden": 32, "predictor_hidden": 32,
    "checkpoint_every": 3, "score_every": 4, "crop_views": 1, "init": "random",
}  # fmt: skip


class Killed(Exception):
    """Stands in for SIGKILL."""


def pretrain_killed_after(cfg, out: Path, demos: Path, cache: Path, saves: int, monkeypatch):
    """Run `pretrain` until its `saves`-th checkpoint save; returns the saved state."""
    from pipeline.slots import resume
    from pipeline.slots.pretrain import pretrain

    real, count = resume.ResumeCheckpoint.save, {"n": 0}

    def save(self, *args, **kwargs):
        real(self, *args, **kwargs)
        count["n"] += 1
        if count["n"] == saves:
            raise Killed

    with monkeypatch.context() as patch:
        patch.setattr(resume.ResumeCheckpoint, "save", save)
        with pytest.raises(Killed):
            pretrain(cfg, out, demos, cache, progress=False)
    return torch.load(resume.resume_folder(out) / resume.STATE, weights_only=True)


@pytest.mark.parametrize("ema_decay", [0.0, 0.9], ids=["live-weights", "weight-average"])
def test_videosaur_resumes_exactly_in_both_phases(
    tiny_store, tmp_path, monkeypatch, capsys, ema_decay
):
    from safetensors.torch import load_file

    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.pretrain import pretrain
    from pipeline.slots.resume import resume_folder

    cfg = PretrainConfig(
        **SLOTS, model="videosaur", image_steps=4, clip_lr=1e-4, ema_decay=ema_decay
    )
    pretrain(cfg, tmp_path / "whole", tiny_store, tmp_path / "cache", progress=False)
    whole = load_file(tmp_path / "whole" / "model.safetensors")
    # saves: image phase steps 3 and 4 (its end), clip phase steps 3 and 6 (its end)
    for saves, (phase, step) in zip((1, 2, 3), ((0, 3), (0, 4), (1, 3)), strict=True):
        out = tmp_path / f"cut{saves}"
        state = pretrain_killed_after(cfg, out, tiny_store, tmp_path / "cache", saves, monkeypatch)
        assert (state["phase"], state["step"]) == (phase, step)
        pretrain(cfg, out, tiny_store, tmp_path / "cache", progress=False)
        assert f"phase {phase}, step {step}" in capsys.readouterr().err
        assert not resume_folder(out).exists()
        resumed = load_file(out / "model.safetensors")
        assert all(torch.equal(whole[k], resumed[k]) for k in whole)
        for name in ("loss.csv", "scores.csv"):
            assert (out / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name


def test_a_checkpoint_of_another_config_starts_over(tiny_store, tmp_path, monkeypatch, capsys):
    from safetensors.torch import load_file

    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.pretrain import pretrain

    cfg = PretrainConfig(**SLOTS, model="dinosaur")
    other = dataclasses.replace(cfg, lr=1e-3)
    pretrain(cfg, tmp_path / "whole", tiny_store, tmp_path / "cache", progress=False)
    pretrain_killed_after(other, tmp_path / "cut", tiny_store, tmp_path / "cache", 2, monkeypatch)
    pretrain(cfg, tmp_path / "cut", tiny_store, tmp_path / "cache", progress=False)
    assert "made by another config or feature cache; starting over" in capsys.readouterr().err
    whole, cut = (load_file(tmp_path / n / "model.safetensors") for n in ("whole", "cut"))
    assert all(torch.equal(whole[k], cut[k]) for k in whole)


def test_checkpoint_every_must_be_positive():
    from pipeline.errors import InputError
    from pipeline.slots.config import PretrainConfig

    with pytest.raises(InputError, match="checkpoint_every must be positive"):
        PretrainConfig(checkpoint_every=0)


@pytest.mark.slow
def test_a_libero_render_resumes_to_the_same_store(tmp_path):
    """LIBERO's episodes are functions of their seed too: killed after its first demonstration,
    the render stage resumes to the store an unbroken run writes."""
    libero = {"render": {"libero": {"tasks": ["k10-close-the-top-drawer-of-the-cabinet"],
                                    "demos_per_task": 2, "cameras": ["agentview"],
                                    "resolution": [32, 32], "horizon": 300, "chunk_frames": 16,
                                    "shard_frames": 64}},
              "sweep": {"suites": ["libero"]}}  # fmt: skip
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(libero))
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    run(stage(tmp_path, "render", "--suite", "libero", "--out", whole, "--previews",
              tmp_path / "p1"), tmp_path)  # fmt: skip
    args = stage(tmp_path, "render", "--suite", "libero", "--out", cut, "--previews",
                 tmp_path / "p2")  # fmt: skip
    kill_when(args, tmp_path, partial_episodes(cut))
    assert not cut.exists()
    run(args, tmp_path)
    assert_same_files(whole, cut)
