"""Writer and reader on synthetic episodes: round trip, resume, atomicity, refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import zarr

from pipeline.demos.reader import DemoStore
from pipeline.demos.schema import SCHEMA, demo_arrays
from pipeline.demos.writer import StoreWriter, partial_path
from pipeline.storage import ATTRS_KEY, StoreError

SPECS = demo_arrays(("cam",), 8, 8, True, state_dim=3, proprio_dim=2, action_dim=2)
REQUEST = {"suite": "fake", "tasks": ["a", "b"], "cameras": ["cam"], "schema": SCHEMA}


def episode(length: int, value: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(value)
    return {
        "frames/cam": rng.integers(0, 255, (length, 8, 8, 3), dtype=np.uint8),
        "seg/cam": rng.integers(0, 4, (length, 8, 8), dtype=np.uint8),
        "state": rng.normal(size=(length, 3)),
        "proprio": rng.normal(size=(length, 2)).astype(np.float32),
        "action": rng.normal(size=(length, 2)).astype(np.float32),
        "reward": rng.normal(size=length).astype(np.float32),
        "success": np.arange(length) == length - 1,
    }


def row(task: str, index: int) -> dict:
    return {"task": task, "task_id": ["a", "b"].index(task), "index": index, "instruction": task,
            "seed": index, "attempts": 1, "success": True, "condition": "id",
            "condition_value": "{}"}  # fmt: skip


def write(path, episodes, stop_after=None):
    writer = StoreWriter(path, SCHEMA, SPECS, REQUEST, chunk_frames=4, shard_frames=8)
    for n, (task, index, length) in enumerate(episodes):
        if (task, index) in writer.done():
            continue
        if stop_after is not None and n >= stop_after:
            return writer
        writer.add_episode(row(task, index), episode(length, 10 * index + len(task)))
    writer.finish({"arrays": [s.name for s in SPECS]})
    return writer


EPISODES = [("a", 0, 5), ("a", 1, 7), ("b", 0, 3), ("b", 1, 9)]


def test_round_trip(tmp_path):
    write(tmp_path / "s", EPISODES)
    store = DemoStore(tmp_path / "s")
    assert store.n_episodes == 4 and store.n_frames == 24
    assert store.episodes["start"].tolist() == [0, 5, 12, 15]
    got = store.episode(1)
    want = episode(7, 11)
    for name in want:
        np.testing.assert_array_equal(got[name], want[name])
    assert store.episodes_of("b").tolist() == [2, 3]
    assert store.task_ids().tolist() == [0] * 12 + [1] * 12
    assert len(store.windows(2, 3, tasks=["a"])) == 12


def test_few_files(tmp_path):
    write(tmp_path / "s", EPISODES * 1)
    files = [p for p in (tmp_path / "s").rglob("*") if p.is_file()]
    assert len(files) < 40  # sharded: a handful of shard files per array


def test_interrupted_write_resumes_to_the_same_store(tmp_path):
    write(tmp_path / "whole", EPISODES)
    writer = write(tmp_path / "cut", EPISODES, stop_after=2)
    assert not (tmp_path / "cut").exists(), "an unfinished store must not appear at its final path"
    # a crash mid-episode leaves arrays longer than the episode table: they are cut back on resume
    frames = zarr.open_group(writer.path, mode="r+")["frames/cam"]
    frames.resize((frames.shape[0] + 3, 8, 8, 3))
    write(tmp_path / "cut", EPISODES)
    whole, cut = DemoStore(tmp_path / "whole"), DemoStore(tmp_path / "cut")
    assert cut.fingerprint == whole.fingerprint
    assert cut.episodes["digest"].tolist() == whole.episodes["digest"].tolist()
    assert not partial_path(tmp_path / "cut", REQUEST).exists()


def test_existing_store_is_not_overwritten(tmp_path):
    write(tmp_path / "s", EPISODES[:1])
    before = DemoStore(tmp_path / "s").fingerprint
    with pytest.raises(FileExistsError, match="--overwrite"):
        write(tmp_path / "s", EPISODES)
    assert DemoStore(tmp_path / "s").fingerprint == before


def test_half_written_store_is_refused(tmp_path):
    writer = write(tmp_path / "s", EPISODES, stop_after=1)
    with pytest.raises(StoreError, match="half-written"):
        DemoStore(writer.path)


def test_other_schema_is_refused(tmp_path):
    write(tmp_path / "s", EPISODES[:1])
    meta = tmp_path / "s" / "zarr.json"
    doc = json.loads(meta.read_text())
    doc["attributes"][ATTRS_KEY]["schema"] = "manirep.demos/0"
    meta.write_text(json.dumps(doc))
    with pytest.raises(StoreError, match="schema 'manirep.demos/0'"):
        DemoStore(tmp_path / "s")


def test_not_a_store(tmp_path):
    (tmp_path / "x").mkdir()
    with pytest.raises(StoreError, match="not a store"):
        DemoStore(tmp_path / "x")


def test_expectation_mismatch_names_the_key(tmp_path):
    write(tmp_path / "s", EPISODES[:1])
    with pytest.raises(StoreError, match="cameras is \\['cam'\\], expected \\['front'\\]"):
        DemoStore(tmp_path / "s", expect={"cameras": ["front"]})


def test_wrong_episode_shape_is_refused(tmp_path):
    writer = StoreWriter(tmp_path / "s", SCHEMA, SPECS, REQUEST, 4, 8)
    bad = episode(4, 0)
    bad["action"] = bad["action"][:, :1]
    with pytest.raises(ValueError, match="array action"):
        writer.add_episode(row("a", 0), bad)
