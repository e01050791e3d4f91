"""Contract tests of the visual generalization suite, parametrized over every registered condition.

Shape legend: T steps, S = 39 state dims, A = 4 action dims, H, W image size.
"""

from __future__ import annotations

import colorsys
import functools
import json
import os
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
from PIL import Image

from pipeline.envs.base import RenderSettings
from pipeline.envs.conditions import CONDITIONS, build_condition, describe, make_env
from pipeline.envs.conditions.distractors import PREFIX
from pipeline.envs.conditions.lighting import LightingValue
from pipeline.envs.metaworld import MetaWorldEnv
from pipeline.envs.metaworld_tasks import PAPER_TASKS
from pipeline.report.gallery import condition_gallery

SETTINGS = RenderSettings(cameras=("corner",), height=64, width=64)
SEED = 11
FIRST_STEPS = 20
NAMES = CONDITIONS.names()
CHANGED = tuple(n for n in NAMES if n != "id")
MOVABLE = tuple(n for n in NAMES if n.endswith("-movable"))
BIT_IDENTICAL = tuple(n for n in NAMES if n not in MOVABLE)  # lighting, textures, static
DISTRACTORS = tuple(n for n in NAMES if n.startswith("distractors-"))
FULL_TASKS = ("button-press", "hammer", "stick-push")


@dataclass(frozen=True)
class Rollout:
    """An expert episode: states (T+1, S), actions (T, A), success, first frame (H, W, 3)."""

    states: np.ndarray
    actions: np.ndarray
    success: bool
    frame: np.ndarray


def expert_rollout(env: MetaWorldEnv, seed: int, max_steps: int) -> Rollout:
    """Run the scripted expert from `reset(seed)` until success or `max_steps`."""
    state = env.reset(seed)
    frame = env.render()["corner"]
    states, actions, success = [state], [], False
    for _ in range(max_steps):
        action = env.expert_action(state)
        step = env.step(action)
        state, success = step.state, step.success
        states.append(state)
        actions.append(action)
        if success:
            break
    return Rollout(np.array(states), np.array(actions), success, frame)


@functools.cache
def clean_rollout(task: str, seed: int, max_steps: int) -> Rollout:
    """The clean env's expert episode (cached: every condition compares with it)."""
    env = MetaWorldEnv(task, SETTINGS)
    try:
        return expert_rollout(env, seed, max_steps)
    finally:
        env.close()


def conditioned_rollout(task: str, name: str, seed: int, max_steps: int) -> Rollout:
    """The expert episode of `seed` under the condition's eval value for `seed`."""
    env, _ = make_env(task, SETTINGS, name, "eval", seed)
    try:
        return expert_rollout(env, seed, max_steps)
    finally:
        env.close()


def test_the_suite_is_registered() -> None:
    expected = {
        "id",
        "distractors-easy",
        "distractors-easy-movable",
        "distractors-hard",
        "distractors-hard-movable",
        "textures",
        "lighting",
    }
    assert set(NAMES) == expected


@pytest.mark.parametrize("name", NAMES)
def test_build_condition_returns_the_registered_one(name: str) -> None:
    assert build_condition(name) is CONDITIONS.get(name)
    assert build_condition(name).name == name


def test_unknown_condition_lists_known_ones() -> None:
    with pytest.raises(KeyError) as error:
        build_condition("fog")
    assert all(name in str(error.value) for name in NAMES)


@pytest.mark.parametrize("name", ["distractors-medium", "distractors-medium-movable"])
def test_unknown_distractor_level_lists_known_levels(name: str) -> None:
    with pytest.raises(KeyError) as error:
        build_condition(name)
    message = str(error.value)
    assert "'medium'" in message and "easy" in message and "hard" in message


@pytest.mark.parametrize("name", NAMES)
def test_unknown_pool_is_an_error(name: str) -> None:
    with pytest.raises(ValueError, match="train"):
        build_condition(name).draw("test", 0)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", NAMES)
def test_draw_is_deterministic_and_serialisable(name: str) -> None:
    condition = build_condition(name)
    for pool in ("train", "eval"):
        first, again = condition.draw(pool, 123), condition.draw(pool, 123)
        assert first == again
        text = describe(first)
        assert text == describe(again)
        assert isinstance(json.loads(text), dict)
        assert json.dumps(json.loads(text), sort_keys=True, separators=(",", ":")) == text


@pytest.mark.parametrize("name", CHANGED)
def test_different_seeds_draw_different_values(name: str) -> None:
    condition = build_condition(name)
    for pool in ("train", "eval"):
        values = {describe(condition.draw(pool, seed)) for seed in range(8)}
        assert len(values) == 8


@pytest.mark.parametrize("name", CHANGED)
def test_train_and_eval_draws_differ(name: str) -> None:
    condition = build_condition(name)
    train = {describe(condition.draw("train", seed)) for seed in range(32)}
    evaluation = {describe(condition.draw("eval", seed)) for seed in range(32)}
    assert not train & evaluation


def _far_apart(a: list[tuple[float, ...]], b: list[tuple[float, ...]], gap: float) -> bool:
    """Every colour of `a` differs from every colour of `b` by more than `gap` in some channel."""
    return bool(np.abs(np.array(a)[:, None] - np.array(b)[None]).max(axis=2).min() > gap)


def test_texture_pools_use_disjoint_patterns_and_colours() -> None:
    condition = build_condition("textures")
    draws = {p: [condition.draw(p, s) for s in range(64)] for p in ("train", "eval")}
    surfaces = {p: [s for v in vs for s in (v.table, v.floor)] for p, vs in draws.items()}
    patterns = {p: {(s.pattern, s.mark) for s in ss} for p, ss in surfaces.items()}
    assert not patterns["train"] & patterns["eval"]
    colours = {p: [c for s in ss for c in (s.rgb1, s.rgb2)] for p, ss in surfaces.items()}
    assert _far_apart(colours["train"], colours["eval"], gap=0.05)


@pytest.mark.parametrize("name", DISTRACTORS)
def test_distractor_pools_use_disjoint_colours(name: str) -> None:
    condition = build_condition(name)
    colours = {
        p: [o.rgb for s in range(64) for o in condition.draw(p, s).objects]
        for p in ("train", "eval")
    }
    assert _far_apart(colours["train"], colours["eval"], gap=0.05)


def _lighting_parameter(value: LightingValue) -> float:
    """The parameter that a lighting value's kind varies: scale, tint hue or key-light height."""
    if value.kind in ("brighter", "darker"):
        return value.scale
    if value.kind == "tinted":
        return colorsys.rgb_to_hsv(*value.tint)[0]
    return value.key_pos[2]


def test_lighting_pools_use_disjoint_parameters() -> None:
    condition = build_condition("lighting")
    for kind in ("brighter", "darker", "tinted", "cast-left", "cast-right"):
        found = {}
        for pool in ("train", "eval"):
            values = [condition.draw(pool, s) for s in range(200)]
            found[pool] = {round(_lighting_parameter(v), 2) for v in values if v.kind == kind}
            assert found[pool], f"no {kind} value in 200 {pool} draws"
        assert not found["train"] & found["eval"], kind


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("task", PAPER_TASKS)
def test_builds_renders_and_starts_like_the_clean_scene(task: str, name: str) -> None:
    clean = clean_rollout(task, SEED, 500)
    run = conditioned_rollout(task, name, SEED, FIRST_STEPS)
    assert run.states.shape[1:] == (39,)
    assert run.frame.shape == (64, 64, 3) and run.frame.dtype == np.uint8
    assert run.frame.std() > 0
    assert np.all(np.isfinite(run.states))
    if name != "id":
        assert not np.array_equal(run.frame, clean.frame), "the condition is not visible"
    if name in BIT_IDENTICAL:
        steps = len(run.actions)
        np.testing.assert_array_equal(run.states, clean.states[: steps + 1])
        np.testing.assert_array_equal(run.actions, clean.actions[:steps])


@pytest.mark.parametrize("name", BIT_IDENTICAL)
@pytest.mark.parametrize("task", FULL_TASKS)
def test_expert_trajectory_is_bit_identical(task: str, name: str) -> None:
    clean = clean_rollout(task, SEED, 500)
    run = conditioned_rollout(task, name, SEED, 500)
    assert clean.success and run.success
    np.testing.assert_array_equal(run.states, clean.states)
    np.testing.assert_array_equal(run.actions, clean.actions)


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_scene(name: str) -> None:
    frames = []
    for seed in (SEED, SEED, SEED + 1):
        env, value = make_env("pick-place-wall", SETTINGS, name, "eval", seed)
        env.reset(seed)
        frames.append((describe(value), env.render()["corner"]))
        env.close()
    assert frames[0][0] == frames[1][0]
    np.testing.assert_array_equal(frames[0][1], frames[1][1])
    if name != "id":
        assert frames[0][0] != frames[2][0]
        assert not np.array_equal(frames[0][1], frames[2][1])


def _distractor_xy(env: MetaWorldEnv, count: int) -> np.ndarray:
    model, data = env.raw.model, env.raw.data
    return np.array([data.xpos[model.body(f"{PREFIX}{i}").id] for i in range(count)])


@pytest.mark.parametrize("name", DISTRACTORS)
@pytest.mark.parametrize("task", ["bin-picking", "hammer", "stick-pull"])
def test_distractors_keep_clear_of_the_task(task: str, name: str) -> None:
    env, value = make_env(task, SETTINGS, name, "train", SEED)
    try:
        model = env.raw.model
        for i in range(len(value.objects)):
            geom = model.geom(f"{PREFIX}{i}_geom")
            assert (geom.contype[0] != 0) == value.movable
            assert (geom.conaffinity[0] != 0) == value.movable
        for seed in range(3):
            env.reset(seed)
            raw = env.raw
            task_bodies = [n for n in env.entities[3:] if not n.startswith(PREFIX)]
            origins = [raw.data.body(n).xpos for n in task_bodies]
            key_points = np.array([raw.tcp_center, raw.obj_init_pos, raw._target_pos, *origins])
            key_points = key_points[:, :2]
            pos = _distractor_xy(env, len(value.objects))
            on_table = pos[:, 0] < 1.0  # the others are parked on the floor, out of sight
            assert on_table.sum() >= 1
            radii = np.array([o.radius for o in value.objects])
            gaps = np.linalg.norm(pos[:, None, :2] - key_points[None], axis=2) - radii[:, None]
            assert gaps[on_table].min() >= 0.12
            heights = np.array([o.half_height for o in value.objects])
            assert np.all(np.abs(pos[on_table, 2] - heights[on_table]) < 1e-3)
    finally:
        env.close()


@pytest.mark.parametrize("name", MOVABLE)
def test_movable_distractors_rest_on_the_table(name: str) -> None:
    env, value = make_env("stick-push", SETTINGS, name, "eval", SEED)
    try:
        state = env.reset(SEED)
        start = _distractor_xy(env, len(value.objects))
        for _ in range(60):
            state = env.step(env.expert_action(state)).state
        end = _distractor_xy(env, len(value.objects))
        heights = np.array([o.half_height for o in value.objects])
        assert np.all(np.abs(end[:, 2] - heights) < 0.01), "a distractor left the table top"
        assert np.all(np.linalg.norm(end[:, :2] - start[:, :2], axis=1) < 0.2)
    finally:
        env.close()


def test_gallery_writes_a_labelled_grid(tmp_path) -> None:
    out = condition_gallery(
        ("button-press", "hammer"), ("id", "lighting", "textures"), SETTINGS, "corner2",
        tmp_path / "gallery.png",
    )  # fmt: skip
    with Image.open(out) as image:
        width, height = image.size
    assert out.exists() and width > height > 64


def test_gallery_needs_tasks_and_conditions(tmp_path) -> None:
    with pytest.raises(ValueError, match="tasks and conditions"):
        condition_gallery((), ("id",), SETTINGS, "corner", tmp_path / "g.png")
