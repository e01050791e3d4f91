"""Checksums on every chunk: a flipped byte, a cut shard or a lost shard file is named on read,
by `manirep verify`, and in the slot feature cache."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.demos.reader import DemoStore
from pipeline.errors import StoreIntegrityError
from pipeline.integrity import load_checked_npy, shard_files, verify_store, write_npy_checksums
from tests.demos.test_store import EPISODES, write

runner = CliRunner()


@pytest.fixture
def store(tmp_path) -> Path:
    """A demo store of 4 episodes (24 frames: 5, 7, 3, 9), chunks of 4 frames, shards of 8."""
    write(tmp_path / "s", EPISODES)
    return tmp_path / "s"


def shard(store: Path, array: str, index: int) -> Path:
    return store / array / shard_files(zarr.open_group(store)[array])[index][1]


def flip_byte(path: Path, at: int) -> None:
    data = bytearray(path.read_bytes())
    data[at] ^= 0x10
    path.write_bytes(bytes(data))


def test_intact_store_verifies(store):
    report = verify_store(store)
    assert report.ok and report.arrays == 7 and report.chunks == 7 * 6
    result = runner.invoke(app, ["verify", str(store), "--no-progress"])
    assert result.exit_code == 0 and "ok" in result.output


def test_flipped_byte_is_named_on_read(store):
    flip_byte(shard(store, "frames/cam", 1), 10)  # frames 8-15: in the first chunk (8-11)
    frames = DemoStore(store).array("frames/cam")
    with pytest.raises(StoreIntegrityError) as caught:
        frames[6:10]
    message = str(caught.value)
    assert str(store) in message and "'frames/cam'" in message and "frames 6-9" in message
    assert "episodes [1]" in message and "manirep render --suite fake" in message
    assert DemoStore(store).array("frames/cam")[16:24].shape == (8, 8, 8, 3)  # the rest reads


def test_verify_finds_a_flipped_byte_and_a_truncated_shard(store):
    flip_byte(shard(store, "action", 0), 10)
    cut = shard(store, "frames/cam", 2)
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    report = verify_store(store)
    assert len(report.damaged) == 2
    action, frames = sorted(report.damaged, key=lambda m: "frames/cam" in m)
    assert "'action' is damaged in frames 0-3" in action and "episodes [0]" in action
    assert "'frames/cam' is damaged in frames 16-23" in frames and "episodes [3]" in frames
    result = runner.invoke(app, ["verify", str(store), "--no-progress"])
    assert result.exit_code == 2 and "2 damaged range(s)" in result.output
    assert "frames 16-23" in result.output and "rebuild it with" in result.output


def test_lost_shard_file_is_refused_on_open(store):
    shard(store, "reward", 1).unlink()
    with pytest.raises(
        StoreIntegrityError, match="'reward' is missing the shard file of frames 8-15"
    ):
        DemoStore(store)
    assert any("missing the shard file" in m for m in verify_store(store).damaged)


def test_cache_file_checksums(tmp_path):
    npy = tmp_path / "cache.npy"
    np.save(npy, np.arange(3_000_000, dtype=np.float16).reshape(-1, 100))
    write_npy_checksums(npy, npy)
    assert load_checked_npy(npy, "rebuild").shape == (30_000, 100)
    flip_byte(npy, 5_000_123)  # in the second of two 4 MiB blocks
    with pytest.raises(StoreIntegrityError, match=r"cache.npy is damaged \(blocks \[1\] of 2"):
        load_checked_npy(npy, "delete it")


def test_shards_of_fill_values_are_written(tmp_path):
    """A shard whose frames are all zero is still a file, so a missing file is always damage."""
    from pipeline.storage import append, create_time_array

    group = zarr.open_group(tmp_path / "z", mode="w")
    array = create_time_array(group, "zeros", (2,), "float32", 4, 8, "none")
    append(array, np.zeros((20, 2), np.float32))
    assert [(tmp_path / "z/zeros" / key).is_file() for _, key in shard_files(array)] == [True] * 3
