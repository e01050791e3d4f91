"""The simulated SO-100 suite: env contract, seeding, the scripted experts, cameras and
segmentation, the visual conditions, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.envs import SUITES
from pipeline.envs.base import RenderSettings
from pipeline.envs.conditions import make_env
from pipeline.envs.so100 import ACTION_DIM, PROPRIO_DIM, STATE_DIM, SO100Env, check_cameras
from pipeline.envs.so100_tasks import so100_tasks, task_spec
from pipeline.errors import InputError

SETTINGS = RenderSettings(("side", "top"), 48, 48, "fast", segmentation=True)


def rollout(env, seed: int, steps: int = 150) -> tuple[np.ndarray, int | None]:
    """States of the expert's episode of `seed`, and the step it first succeeded at."""
    state, states = env.reset(seed), []
    for t in range(steps):
        step = env.step(env.expert_action(state))
        states.append(step.state)
        state = step.state
        if step.success:
            return np.stack(states), t
    return np.stack(states), None


@pytest.fixture(scope="module")
def bowl_env():
    env = SO100Env("cube-in-bowl", SETTINGS)
    yield env
    env.close()


def test_the_suite_is_registered_with_its_shapes(bowl_env):
    suite = SUITES.get("so100")
    assert suite.tasks() == so100_tasks() == ("lift-cube", "cube-in-bowl", "cube-on-square")
    state = bowl_env.reset(0)
    assert state.shape == (suite.state_dim,) == (STATE_DIM,)
    assert bowl_env.proprio().shape == (suite.proprio_dim,) == (PROPRIO_DIM,)
    assert bowl_env.expert_action(state).shape == (suite.action_dim,) == (ACTION_DIM,)
    assert bowl_env.instruction == "put the red cube into the blue bowl"


@pytest.mark.parametrize("task", so100_tasks())
def test_each_expert_succeeds_on_every_seed_tried(task):
    env = SO100Env(task, SETTINGS)
    try:
        steps = [rollout(env, seed)[1] for seed in range(4)]
    finally:
        env.close()
    assert all(s is not None for s in steps), steps


def test_a_seed_gives_the_same_episode_and_frames(bowl_env):
    a, _ = rollout(bowl_env, 3, 40)
    frame_a = bowl_env.render()["side"]
    b, _ = rollout(bowl_env, 3, 40)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(frame_a, bowl_env.render()["side"])
    c, _ = rollout(bowl_env, 4, 40)
    assert not np.allclose(a[0, 4:7], c[0, 4:7]), "another seed puts the cube elsewhere"


def test_an_unheld_cube_is_not_a_success(bowl_env):
    bowl_env.reset(0)
    spec = task_spec("cube-in-bowl")
    goal = bowl_env.goal()
    inside = np.array([goal[0], goal[1], goal[2] + 0.02])
    assert spec.succeeded(inside, goal, gap=0.08)
    assert not spec.succeeded(inside, goal, gap=0.03), "still in the shut jaws"
    assert not spec.succeeded(inside + [0.1, 0, 0], goal, gap=0.08)
    assert not task_spec("lift-cube").succeeded(np.array([0.1, 0.6, 0.016]), goal, 0.03)


def test_frames_and_segmentation_show_the_task_objects(bowl_env):
    bowl_env.reset(1)
    frames, maps = bowl_env.render(), bowl_env.segment()
    assert set(frames) == set(maps) == {"side", "top"}
    assert frames["side"].shape == (48, 48, 3) and frames["side"].dtype == np.uint8
    assert not np.array_equal(frames["side"], frames["top"])
    assert bowl_env.entities[:5] == ("background", "table", "robot", "cube", "bowl")
    for camera in ("side", "top"):
        seen = set(np.unique(maps[camera]).tolist())
        assert {1, 2, 4} <= seen, (camera, seen)  # the table, the arm and the bowl


@pytest.mark.parametrize("name", ["distractors-hard", "textures", "lighting"])
def test_conditions_change_the_frames_and_keep_the_expert_working(bowl_env, name):
    env, value = make_env("cube-in-bowl", SETTINGS, name, "eval", 3, suite="so100")
    try:
        _, success_at = rollout(env, 3)
        changed = env.render()["side"]
        rollout(bowl_env, 3)
        assert success_at is not None
        assert not np.array_equal(changed, bowl_env.render()["side"])
        if name.startswith("distractors"):
            extra = [n for n in env.entities if n.startswith("distractor_")]
            assert len(extra) == len(value.objects)
            on_table = [n for n in extra if abs(env.data.body(n).xpos[2]) < 0.1]
            assert on_table, "at least one distractor should be on the table top"
    finally:
        env.close()


def test_unknown_task_and_camera_are_errors_that_list_the_valid_ones():
    with pytest.raises(InputError, match=r"unknown so100 task\(s\) \['fly'\].*lift-cube"):
        SO100Env("fly", SETTINGS)
    with pytest.raises(InputError, match=r"unknown so100 camera\(s\) \['corner2'\].*side"):
        check_cameras(("corner2",))


def test_actions_outside_the_unit_box_are_clipped(bowl_env):
    bowl_env.reset(2)
    big = bowl_env.step(np.array([50.0, 0.0, 0.0, 0.0])).state[:3]
    bowl_env.reset(2)
    unit = bowl_env.step(np.array([1.0, 0.0, 0.0, 0.0])).state[:3]
    np.testing.assert_allclose(big, unit)


@pytest.fixture(scope="module")
def so100_store(tmp_path_factory):
    from pipeline.config import RenderConfig
    from pipeline.demos.render import render_demos

    cfg = RenderConfig(tasks=("lift-cube", "cube-on-square"), demos_per_task=1,
                       cameras=("side", "front"), resolution=(32, 40), segmentation=True,
                       horizon=150, chunk_frames=16, shard_frames=64)  # fmt: skip
    out = tmp_path_factory.mktemp("demos") / "so100"
    render_demos("so100", cfg, out, progress=False)
    return out


def test_the_render_stage_writes_so100_demonstrations(so100_store):
    from pipeline.demos.reader import DemoStore

    store = DemoStore(so100_store)
    assert store.tasks == ("lift-cube", "cube-on-square") and bool(store.episodes["success"].all())
    assert store.array("frames/side").shape[1:] == (32, 40, 3)
    assert store.array("action").shape[1:] == (ACTION_DIM,)
    assert store.array("proprio").shape[1:] == (PROPRIO_DIM,)
    assert store.attrs["instructions"]["cube-on-square"] == "put the red cube on the green square"
    assert store.attrs["entities"]["cube-on-square"][:5] == [
        "background", "table", "robot", "cube", "target"]  # fmt: skip


def test_the_experts_succeed_through_the_evaluate_stage_in_worker_processes(so100_store, tmp_path):
    from pipeline.config import EvalConfig, Params
    from pipeline.eval.actors import EXPERT
    from pipeline.eval.evaluate import evaluate

    conditions = ("id", "distractors-hard", "lighting")
    params = Params(evaluate=EvalConfig(conditions=conditions, episodes_per_task=2, horizon=150,
                                        workers=2, envs=4, videos_per_condition=0))  # fmt: skip
    summary = evaluate(params, EXPERT, 0, tmp_path / "e", so100_store, progress=False)
    assert {c: summary["conditions"][c]["success"] for c in conditions} == dict.fromkeys(
        conditions, 1.0)  # fmt: skip
