"""Renderers share one GL context per process and thread, and draw what separate contexts draw.

Parametrized over every registered suite: envs of two tasks are built, rendered and closed in one
shared context, and their colour frames and segmentation maps are compared with envs whose
renderers each make their own context (`mujoco.Renderer` as it is).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from pipeline.envs import SUITES, render, shared_gl
from pipeline.envs.base import RenderSettings


def two_tasks(suite: str) -> tuple[str, str]:
    """Two tasks of the suite (one twice where it has only one)."""
    tasks = SUITES.get(suite).tasks()
    return tasks[0], tasks[min(1, len(tasks) - 1)]


def camera_of(suite: str) -> str:
    return SUITES.get(suite).cameras[0]


def observe(suite: str, task: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) frame and (H, W) segmentation of `task`'s start state, env closed after."""
    camera = camera_of(suite)
    env = SUITES.get(suite).make(task, RenderSettings((camera,), 48, 48, "fast", segmentation=True))
    try:
        env.reset(seed)
        return env.render()[camera], env.segment()[camera]
    finally:
        env.close()


@pytest.fixture(scope="module", params=sorted(SUITES))
def suite(request) -> str:
    return request.param


def test_envs_built_one_after_another_draw_in_one_context(suite):
    first, second = two_tasks(suite)
    observe(suite, first, 0)
    contexts = dict(shared_gl._contexts)
    observe(suite, second, 1)
    assert shared_gl._contexts == contexts, "a second env made a GL context of its own"


def test_shared_context_draws_the_pixels_of_separate_ones(suite, monkeypatch):
    first, second = two_tasks(suite)
    shared = [observe(suite, first, 0), observe(suite, second, 1), observe(suite, first, 0)]
    monkeypatch.setattr(render, "make_renderer", mujoco.Renderer)
    separate = [observe(suite, first, 0), observe(suite, second, 1)]
    for (frame, seg), (want_frame, want_seg) in zip(shared, [*separate, separate[0]], strict=True):
        np.testing.assert_array_equal(frame, want_frame)
        np.testing.assert_array_equal(seg, want_seg)
    assert len(np.unique(shared[0][1])) > 2, "the segmentation map shows too few entities"


def test_a_rig_outlives_the_closing_of_another():
    camera = camera_of("metaworld")
    settings = RenderSettings((camera,), 48, 48, "fast")
    make = SUITES.get("metaworld").make
    kept, closed = make("hammer", settings), make("button-press", settings)
    kept.reset(2)
    before = kept.render()[camera]
    closed.reset(0)
    closed.render()
    closed.close()
    np.testing.assert_array_equal(kept.render()[camera], before)
    kept.close()
