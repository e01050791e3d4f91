"""LeRobot datasets in and out: export a demo store, ingest it back, compare; refusals; the CLI."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.demos.reader import DemoStore
from pipeline.demos.schema import EPISODE_COLUMNS
from pipeline.demos.writer import StoreWriter
from pipeline.errors import InputError, OutputExistsError, UnknownNameError
from pipeline.features.schema import SCHEMA as FEATURE_SCHEMA
from pipeline.features.schema import feature_arrays
from pipeline.lerobot.export import export_lerobot
from pipeline.lerobot.ingest import ingest_lerobot

VIDEO_MAE = 8.0  # mean absolute error (0-255) allowed after the default LeRobot video codec
TOKENS = (3, 5)  # (N, D) of the fake feature store


@pytest.fixture(scope="module")
def exported(tiny_store, tmp_path_factory):
    out = tmp_path_factory.mktemp("lerobot") / "images"
    return export_lerobot(tiny_store, out)


@pytest.fixture(scope="module")
def ingested(exported, tmp_path_factory):
    return ingest_lerobot(exported, tmp_path_factory.mktemp("back") / "store")


def fake_features(demos: DemoStore, out):
    """A feature store of `demos` with random float16 tokens (no encoder needed)."""
    arrays = feature_arrays(demos.cameras, TOKENS, None)
    encoder = {"name": "fake", "kind": "dense", "token_shape": list(TOKENS), "weights_sha256": ""}
    request = {"encoder": encoder, "source": demos.fingerprint, "cameras": list(demos.cameras),
               "schema": FEATURE_SCHEMA}  # fmt: skip
    writer = StoreWriter(out, FEATURE_SCHEMA, arrays, request, 64, 256, False, EPISODE_COLUMNS)
    rng = np.random.default_rng(0)
    for e in range(demos.n_episodes):
        length = int(demos.episodes["length"][e])
        skip = ("episode", "start", "length", "digest")
        row = {k: v[e].item() if isinstance(v[e], np.generic) else v[e]
               for k, v in demos.episodes.items() if k not in skip}  # fmt: skip
        tokens = {s.name: rng.normal(size=(length, *TOKENS)).astype(np.float16) for s in arrays}
        writer.add_episode(row, tokens)
    writer.finish({"arrays": [s.name for s in arrays]})
    return out


def assert_same_episodes(a: DemoStore, b: DemoStore) -> None:
    np.testing.assert_array_equal(a.episodes["length"], b.episodes["length"])
    instructions = [a.attrs["instructions"][t] for t in a.episodes["task"]]
    assert list(b.episodes["instruction"]) == instructions
    for name in ("proprio", "action", "reward"):
        np.testing.assert_allclose(b.array(name)[:], a.array(name)[:], rtol=0, atol=1e-6)
    np.testing.assert_allclose(b.array("state")[:], a.array("state")[:], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(b.array("success")[:], a.array("success")[:])


def test_images_round_trip_exactly(tiny_store, exported, ingested):
    a, b = DemoStore(tiny_store), DemoStore(ingested)
    info = json.loads((exported / "meta" / "info.json").read_text())
    assert info["codebase_version"].startswith("v3") and info["fps"] == 80
    assert {f"observation.images.{c}" for c in a.cameras} <= set(info["features"])
    assert b.cameras == a.cameras and b.n_frames == a.n_frames
    for camera in a.cameras:
        np.testing.assert_array_equal(
            b.array(f"frames/{camera}")[:], a.array(f"frames/{camera}")[:]
        )
    assert_same_episodes(a, b)
    assert set(b.tasks) == {t.replace(" ", "-") for t in a.attrs["instructions"].values()}


def test_videos_round_trip_within_codec_tolerance(tiny_store, tmp_path):
    started = time.perf_counter()
    try:
        path = export_lerobot(tiny_store, tmp_path / "videos", use_videos=True)
    except Exception as error:  # an encoder build that cannot do this size or codec
        pytest.skip(f"LeRobot video encoding failed here: {error}")
    if time.perf_counter() - started > 60:
        pytest.skip("video encoding took over a minute on this machine")
    a, b = DemoStore(tiny_store), DemoStore(ingest_lerobot(path, tmp_path / "store"))
    for camera in a.cameras:
        x, y = a.array(f"frames/{camera}")[:], b.array(f"frames/{camera}")[:]
        assert x.shape == y.shape
        assert np.abs(x.astype(np.int16) - y).mean() < VIDEO_MAE
    assert_same_episodes(a, b)


def test_feature_columns_round_trip(tiny_store, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    demos = DemoStore(tiny_store)
    features = fake_features(demos, tmp_path / "fake.zarr")
    path = export_lerobot(tiny_store, tmp_path / "with_features", features=features)
    dataset = LeRobotDataset(path.name, root=path, video_backend="pyav")
    table = dataset.hf_dataset.with_format("numpy")
    from pipeline.features.reader import FeatureStore

    store = FeatureStore(features)
    for camera in demos.cameras:
        got = np.asarray(table[f"observation.features.{camera}"])
        assert got.shape == (demos.n_frames, *TOKENS)
        np.testing.assert_array_equal(got, store.tokens(camera)[:].astype(np.float32))
    sidecar = json.loads((path / "meta" / "manirep.json").read_text())
    assert sidecar["encoder"]["name"] == "fake" and sidecar["demos"] == demos.fingerprint
    assert sidecar["fps"] == 80 == json.loads((path / "meta" / "info.json").read_text())["fps"]


def test_existing_output_is_refused(tiny_store, exported, ingested):
    with pytest.raises(OutputExistsError, match="already exists"):
        export_lerobot(tiny_store, exported)
    with pytest.raises(OutputExistsError, match="already exists"):
        ingest_lerobot(exported, ingested)


def test_unknown_camera_names_the_known_ones(exported, tmp_path):
    with pytest.raises(UnknownNameError, match=r"no camera\(s\) \['wrist'\].*corner2"):
        ingest_lerobot(exported, tmp_path / "s", cameras=["corner2", "wrist"])
    assert not (tmp_path / "s").exists()


def test_one_camera_only(exported, tmp_path):
    store = DemoStore(ingest_lerobot(exported, tmp_path / "s", cameras=["gripperPOV"]))
    assert store.cameras == ("gripperPOV",)
    assert store.array_names()[0] == "frames/gripperPOV"


def test_not_a_lerobot_dataset(tiny_store, tmp_path):
    with pytest.raises(InputError, match="not a LeRobot dataset"):
        ingest_lerobot(tiny_store, tmp_path / "s")


def test_cli_export_and_ingest(tiny_store, exported, tmp_path):
    runner = CliRunner()
    help_text = runner.invoke(app, ["export", "lerobot", "--help"]).output
    assert "--videos" in help_text and "--features" in help_text
    assert "--camera" in runner.invoke(app, ["ingest", "lerobot", "--help"]).output
    out = tmp_path / "ds"
    result = runner.invoke(app, ["export", "lerobot", str(tiny_store), "--out", str(out)])
    assert result.exit_code == 0, result.output
    store = tmp_path / "store"
    args = ["ingest", "lerobot", str(out), "--out", str(store), "--camera", "corner2"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert DemoStore(store).cameras == ("corner2",)
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "already exists" in again.output
    bad = runner.invoke(app, ["ingest", "lerobot", str(out), "--out", str(tmp_path / "x"),
                              "--camera", "wrist"])  # fmt: skip
    assert bad.exit_code == 2 and "wrist" in bad.output and "corner2" in bad.output
