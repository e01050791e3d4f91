"""Extra video for slot pretraining (`pretrain.<name>.views`): a render section of other tasks
and cameras, mixed in beside the suite's demos, one source per camera."""

from __future__ import annotations

import json
import shutil

import pytest
import yaml
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.config import Params, from_mapping
from pipeline.errors import ConfigError
from pipeline.slots.config import PretrainConfig
from pipeline.slots.pretrain import open_sources

TINY_MODEL = {"model": "dinosaur", "image_size": 64, "steps": 2, "warmup_steps": 1, "log_every": 1,
              "batch_size": 4, "eval_frames": 4, "n_slots": 4, "decoder_hidden": 32}  # fmt: skip


@pytest.fixture(scope="module")
def views_store(tiny_store, tmp_path_factory):
    """A second store with the tiny store's two cameras (corner2, gripperPOV)."""
    out = tmp_path_factory.mktemp("views") / "metaworld_views"
    shutil.copytree(tiny_store, out)
    return out


def test_each_camera_of_the_views_store_is_one_source_at_views_weight(tiny_store, views_store):
    cfg = PretrainConfig(suite="metaworld", views="metaworld_views", views_weight=0.25)
    sources, weights = open_sources(cfg, tiny_store, views_store)
    assert [s.name for s in sources] == [
        "metaworld/corner2", "metaworld_views/corner2", "metaworld_views/gripperPOV"]
    assert weights == [1.0, 0.25, 0.25]


def test_views_that_are_the_demos_add_nothing(tiny_store):
    cfg = PretrainConfig(suite="metaworld", views="metaworld")
    sources, weights = open_sources(cfg, tiny_store, tiny_store)
    assert [s.name for s in sources] == ["metaworld/corner2"] and weights == [1.0]


def test_pretrain_trains_on_the_views_and_says_so(tiny_store, views_store, tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"pretrain": {"tiny": {**TINY_MODEL,
                                                            "views": "metaworld_views"}}}))
    metrics = tmp_path / "metrics.json"
    args = ["pretrain", "--name", "tiny", "--params", str(params), "--demos", str(tiny_store),
            "--views", str(views_store), "--out", str(tmp_path / "model"), "--metrics",
            str(metrics), "--cache", str(tmp_path / "cache"), "--no-progress"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert json.loads(metrics.read_text())["sources"] == [
        "metaworld/corner2", "metaworld_views/corner2", "metaworld_views/gripperPOV"]


def test_views_must_name_a_render_section():
    with pytest.raises(ConfigError, match=r"views .elsewhere. is not a render section.*metaworld"):
        from_mapping(Params, {"pretrain": {"m": {"suite": "metaworld", "views": "elsewhere"}}})


def test_a_store_of_extra_video_cannot_be_a_policy_suite():
    views = {"suite": "metaworld", "tasks": ["push"]}
    with pytest.raises(ConfigError, match=r"\[.mw_views.\] set another `suite:`"):
        from_mapping(Params, {"render": {"metaworld": {}, "mw_views": views},
                              "sweep": {"suites": ["metaworld", "mw_views"]}})  # fmt: skip


@pytest.mark.parametrize(
    "section,match",
    [
        ({"views_weight": 0}, "views_weight must be positive, got 0"),
        ({"views": "mw_views", "sources": [{"path": "a"}]}, "would be ignored"),
    ],
)
def test_bad_views_say_what_came_in(section, match):
    with pytest.raises(ConfigError, match=match):
        from_mapping(PretrainConfig, {"suite": "metaworld", **section})


def test_a_render_section_with_another_suite_renders_that_suite(tmp_path):
    from pipeline.demos.reader import DemoStore

    views = {"suite": "metaworld", "tasks": ["drawer-close"], "demos_per_task": 1,
             "cameras": ["corner", "topview"], "resolution": [32, 32], "segmentation": False,
             "chunk_frames": 16, "shard_frames": 64}  # fmt: skip
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"render": {"metaworld": {}, "mw_views": views}}))
    out = tmp_path / "mw_views"
    args = ["render", "--suite", "mw_views", "--params", str(params), "--out", str(out),
            "--previews", str(tmp_path / "previews"), "--no-progress"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    store = DemoStore(out)
    assert store.attrs["request"]["suite"] == "metaworld"
    assert list(store.cameras) == ["corner", "topview"]
    assert "seg/corner" not in store.array_names()
