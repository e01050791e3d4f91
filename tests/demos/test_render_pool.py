"""Rendering in worker processes writes the store a single process writes, in every suite."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from pipeline.config import RenderConfig
from pipeline.demos.reader import DemoStore
from pipeline.demos.render import render_demos
from pipeline.envs import SUITES
from pipeline.envs.scenes import CleanScene

# suite -> (two tasks with an expert, camera, horizon): small, so each suite renders in seconds
SMALL = {
    "metaworld": (("button-press", "drawer-open"), "corner2", 500),
    "so100": (("lift-cube", "cube-on-square"), "side", 150),
    "libero": (("k10-close-the-top-drawer-of-the-cabinet", "k1-put-the-black-bowl-on-the-plate"),
               "agentview", 300),
}  # fmt: skip


def test_every_suite_has_a_small_render_here():
    assert set(SMALL) == set(SUITES.names())


@pytest.mark.parametrize("suite", sorted(SMALL))
def test_two_workers_write_the_same_store_as_one(suite, tmp_path):
    tasks, camera, horizon = SMALL[suite]
    cfg = RenderConfig(tasks=tasks, demos_per_task=2, cameras=(camera,), resolution=(32, 32),
                       quality="fast", horizon=horizon, chunk_frames=16,
                       shard_frames=64)  # fmt: skip
    render_demos(suite, cfg, tmp_path / "one", progress=False)
    summary = render_demos(suite, dataclasses.replace(cfg, workers=2), tmp_path / "two",
                           progress=False)  # fmt: skip
    one, two = DemoStore(tmp_path / "one"), DemoStore(tmp_path / "two")
    assert summary.rendered_episodes == 4
    assert two.fingerprint == one.fingerprint
    assert two.episodes["digest"].tolist() == one.episodes["digest"].tolist()
    assert two.attrs["entities"] == one.attrs["entities"]
    for name in (f"frames/{camera}", f"seg/{camera}", "action", "state"):
        np.testing.assert_array_equal(two.array(name)[:], one.array(name)[:])


class CrashesOnDrawerOpen(CleanScene):
    """Builds the first task's envs and crashes on the second task's, in every worker."""

    def build(self, task, value):
        if task == "drawer-open":
            raise RuntimeError("simulated crash")
        return super().build(task, value)


def test_workers_resume_an_interrupted_store(tiny_store, tiny_render_cfg, tmp_path):
    from pipeline.envs.base import RenderSettings

    cfg = dataclasses.replace(tiny_render_cfg, workers=2)
    settings = RenderSettings(cfg.cameras, *cfg.resolution, segmentation=True)
    with pytest.raises(RuntimeError, match="simulated crash"):
        render_demos("metaworld", cfg, tmp_path / "s", CrashesOnDrawerOpen("metaworld", settings),
                     progress=False)  # fmt: skip
    assert not (tmp_path / "s").exists()
    summary = render_demos("metaworld", cfg, tmp_path / "s", progress=False)
    assert summary.rendered_episodes == 2, "the first task's two demos were kept"
    assert DemoStore(tmp_path / "s").fingerprint == DemoStore(tiny_store).fingerprint


def test_workers_must_be_positive():
    from pipeline.errors import InputError

    with pytest.raises(InputError, match="workers must be positive, got 0"):
        RenderConfig(workers=0)


@pytest.mark.parametrize("suite", sorted(SMALL))
def test_a_suite_is_pickled_by_name(suite):
    assert pickle.loads(pickle.dumps(SUITES.get(suite))) is SUITES.get(suite)
