"""The render job on real MetaWorld: content, determinism, resume, refusals."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from pipeline.demos.reader import DemoStore
from pipeline.demos.render import render_demos
from pipeline.demos.writer import partial_path
from pipeline.envs.scenes import CleanScene
from pipeline.storage import StoreError


def test_store_holds_what_was_asked(tiny_store, tiny_render_cfg):
    store = DemoStore(tiny_store)
    assert store.tasks == ("button-press", "drawer-open")
    assert store.n_episodes == 4 and bool(store.episodes["success"].all())
    assert set(store.array_names()) >= {
        "frames/corner2",
        "frames/gripperPOV",
        "seg/corner2",
        "action",
    }
    assert store.array("frames/corner2").shape[1:] == (48, 64, 3)
    for e in range(store.n_episodes):  # each episode ends at its first success
        success = store.episode(e, ["success"])["success"]
        assert success[-1] and not success[:-1].any()
    assert store.attrs["instructions"]["drawer-open"] == "open the drawer"
    assert store.attrs["entities"]["button-press"][:3] == ["background", "table", "robot"]
    assert set(store.episodes["instruction"]) == {"press the button", "open the drawer"}


def test_same_params_give_identical_arrays(tiny_store, tiny_render_cfg, tmp_path):
    cfg = dataclasses.replace(tiny_render_cfg, tasks=("button-press",))
    render_demos("metaworld", cfg, tmp_path / "again", progress=False)
    again, first = DemoStore(tmp_path / "again"), DemoStore(tiny_store)
    picks = first.episodes_of("button-press")
    assert again.episodes["digest"].tolist() == first.episodes["digest"][picks].tolist()
    np.testing.assert_array_equal(
        again.array("frames/corner2")[:], first.array("frames/corner2")[: again.n_frames]
    )


class CrashAfter(CleanScene):
    """A scene factory that fails on the n-th build, like a killed process."""

    def __init__(self, n: int, *args) -> None:
        super().__init__(*args)
        self.left = n

    def build(self, task, value):
        self.left -= 1
        if self.left < 0:
            raise KeyboardInterrupt
        return super().build(task, value)


def test_interrupted_run_resumes(tiny_store, tiny_render_cfg, tmp_path):
    out = tmp_path / "demos"
    from pipeline.demos.render import render_request
    from pipeline.envs.base import RenderSettings

    settings = RenderSettings(
        tiny_render_cfg.cameras, *tiny_render_cfg.resolution, segmentation=True
    )
    with pytest.raises(KeyboardInterrupt):
        render_demos(
            "metaworld", tiny_render_cfg, out, CrashAfter(1, "metaworld", settings), progress=False
        )
    assert not out.exists()
    partial = partial_path(out, render_request("metaworld", tiny_render_cfg, tiny_render_cfg.tasks))
    assert partial.exists()
    summary = render_demos("metaworld", tiny_render_cfg, out, progress=False)
    assert summary.rendered_episodes == 2, "the two button-press demos were kept"
    assert DemoStore(out).fingerprint == DemoStore(tiny_store).fingerprint


@pytest.mark.parametrize(
    "change,match",
    [
        ({"tasks": ("button-press", "no-such-task")}, "valid: .*drawer-open"),
        ({"cameras": ("corner2", "front")}, "valid: .*topview"),
        ({"horizon": 800}, "exceeds metaworld's limit of 500"),
    ],
)
def test_bad_requests_fail_before_work(tiny_render_cfg, tmp_path, change, match):
    cfg = dataclasses.replace(tiny_render_cfg, **change)
    with pytest.raises(ValueError, match=match):
        render_demos("metaworld", cfg, tmp_path / "s", progress=False)
    assert not any(tmp_path.iterdir())


def test_existing_output_is_kept(tiny_store, tiny_render_cfg):
    before = DemoStore(tiny_store).fingerprint
    with pytest.raises(FileExistsError):
        render_demos("metaworld", tiny_render_cfg, tiny_store, progress=False)
    assert DemoStore(tiny_store).fingerprint == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_output(tiny_render_cfg, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    with pytest.raises(StoreError, match="cannot write"):
        render_demos("metaworld", tiny_render_cfg, locked / "s", progress=False)


def test_output_under_a_file_is_refused(tiny_render_cfg, tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(StoreError, match="cannot write"):
        render_demos("metaworld", tiny_render_cfg, tmp_path / "file" / "s", progress=False)


def test_unknown_suite(tiny_render_cfg, tmp_path):
    with pytest.raises(KeyError, match="known: libero, metaworld"):
        render_demos("metaworlds", tiny_render_cfg, tmp_path / "s", progress=False)
