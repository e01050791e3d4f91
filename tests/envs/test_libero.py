"""The LIBERO-90 suite: task names, start-state splits, env contract, seeding, render quality,
visual conditions, scripted experts and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.demos.render import expert_succeeds as first_success
from pipeline.envs import SUITES
from pipeline.envs.base import RenderSettings
from pipeline.envs.conditions import make_env
from pipeline.envs.libero import STATE_DIM, LiberoEnv, check_cameras, check_tasks
from pipeline.envs.libero_experts import (
    EXPERT_TASKS,
    CrackDoorOpen,
    PickAndPlace,
    PullDrawerOpen,
    PushDoorOpen,
    PushDrawerClosed,
    Upright,
    planner_for,
)
from pipeline.envs.libero_tasks import alias, canonical_task, init_states, libero_tasks, scene_of
from pipeline.errors import InputError

DRAWER = "KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet"
SETTINGS = RenderSettings(("agentview", "robot0_eye_in_hand"), 32, 32, "fast", segmentation=True)


def rollout(env, seed: int, steps: int) -> tuple[np.ndarray, bool]:
    state, states, success = env.reset(seed), [], False
    for _ in range(steps):
        step = env.step(env.expert_action(state))
        states.append(step.state)
        state, success = step.state, success or step.success
        if success:
            break
    return np.stack(states), success


@pytest.fixture(scope="module")
def drawer_env():
    env = LiberoEnv(DRAWER, SETTINGS)
    yield env
    env.close()


def test_ninety_tasks_with_aliases_that_map_back():
    tasks = libero_tasks()
    assert len(tasks) == 90
    assert {scene_of(t).split("_SCENE")[0] for t in tasks} == {"KITCHEN", "LIVING_ROOM", "STUDY"}
    assert alias(DRAWER) == "k10-close-the-top-drawer-of-the-cabinet"
    assert all(canonical_task(alias(t)) == t for t in tasks)
    assert check_tasks(("k10-close-the-top-drawer-of-the-cabinet",)) == (DRAWER,)


def test_unknown_task_and_camera_are_errors_that_list_the_valid_ones():
    with pytest.raises(
        InputError, match=r"unknown LIBERO-90 task\(s\) \['k99-fly'\].*KITCHEN_SCENE1_"
    ):
        check_tasks(("k99-fly",))
    with pytest.raises(InputError, match=r"unknown LIBERO camera\(s\) \['corner2'\].*agentview"):
        check_cameras(("corner2",))


def test_demo_and_rollout_start_states_are_disjoint_halves():
    demo, rollout_states = init_states(DRAWER, "demo"), init_states(DRAWER, "rollout")
    assert demo.shape == rollout_states.shape == (50, demo.shape[1])
    distances = np.abs(demo[:, None] - rollout_states[None]).max(axis=-1)
    assert distances.min() > 0, "a demonstration may not start where a rollout starts"
    with pytest.raises(InputError, match="unknown episode split"):
        init_states(DRAWER, "test")


def test_the_suite_is_registered_with_its_experts():
    suite = SUITES.get("libero")
    assert suite.action_dim == 7 and suite.state_dim == STATE_DIM and suite.proprio_dim == 9
    assert len(EXPERT_TASKS) >= 8
    assert len({scene_of(t) for t in EXPERT_TASKS}) >= 3
    assert all(suite.has_expert(t) for t in EXPERT_TASKS)
    assert not suite.has_expert(
        "STUDY_SCENE4_pick_up_the_book_on_the_left_and_place_it_on_top_of_the_shelf"
    )


def test_contract_shapes_and_entities(drawer_env):
    env = drawer_env
    state = env.reset(0)
    assert state.shape == (STATE_DIM,) and state.dtype == np.float64
    assert env.instruction == "close the top drawer of the cabinet"
    frames, seg = env.render(), env.segment()
    for camera in SETTINGS.cameras:
        assert frames[camera].shape == (32, 32, 3) and frames[camera].dtype == np.uint8
        assert seg[camera].shape == (32, 32) and seg[camera].max() < len(env.entities)
    assert env.entities[:3] == ("background", "table", "robot")
    assert "wooden_cabinet_1" in env.entities
    ids = {i for c in SETTINGS.cameras for i in np.unique(seg[c])}
    assert {1, 2, env.entities.index("wooden_cabinet_1")} <= ids
    assert env.proprio().shape == (9,)
    with pytest.raises(InputError, match="7 values"):
        env.step(np.zeros(4))


def test_an_episode_is_a_function_of_its_seed(drawer_env):
    first, _ = rollout(drawer_env, 5, 15)
    rollout(drawer_env, 6, 5)  # an episode in between must not leak into the next
    again, _ = rollout(drawer_env, 5, 15)
    np.testing.assert_array_equal(first, again)
    other, _ = rollout(drawer_env, 6, 1)
    assert not np.array_equal(other[0], first[0])


def test_the_expert_closes_the_drawer_by_libero_predicates(drawer_env):
    _, success = rollout(drawer_env, 0, 150)
    assert success


def expert_succeeds(task: str, seed: int, steps: int) -> bool:
    """Whether the task's expert meets LIBERO's goal within `steps` from start state `seed`."""
    env = LiberoEnv(task, SETTINGS)
    try:
        return first_success(env, seed, steps) is not None
    finally:
        env.close()


def test_the_expert_swings_the_microwave_door_shut():
    assert expert_succeeds("KITCHEN_SCENE6_close_the_microwave", 3, 120)


@pytest.mark.parametrize(
    ("task", "seed", "steps"),
    [
        ("KITCHEN_SCENE1_open_the_top_drawer_of_the_cabinet", 1, 150),
        ("KITCHEN_SCENE1_open_the_bottom_drawer_of_the_cabinet", 3, 250),  # a handle 7 cm above
    ],
)
def test_the_expert_pulls_a_drawer_open_by_its_handle(task, seed, steps):
    assert isinstance(planner_for([["open", "wooden_cabinet_1_top_region"]], task), PullDrawerOpen)
    assert expert_succeeds(task, seed, steps)


def test_the_expert_cracks_the_microwave_open_then_pushes_its_door_round():
    sequence = planner_for([["open", "microwave_1"]], "k7")
    assert [type(stage) for stage in sequence.stages] == [CrackDoorOpen, Upright, PushDoorOpen]
    assert expert_succeeds("KITCHEN_SCENE7_open_the_microwave", 2, 260)


def test_a_two_predicate_goal_is_planned_stage_by_stage():
    goal = [
        ["in", "butter_1", "wooden_cabinet_1_top_region"],
        ["close", "wooden_cabinet_1_top_region"],
    ]
    sequence = planner_for(goal, "k10")
    assert [type(stage) for stage in sequence.stages] == [PickAndPlace, Upright, PushDrawerClosed]
    with pytest.raises(InputError, match="no scripted expert for the goal"):
        planner_for([*goal, ["up", "plate_1", "bowl_1"]], "k10")
    task = (
        "KITCHEN_SCENE10_put_the_butter_at_the_front_in_the_top_drawer_of_the_cabinet_and_close_it"
    )
    assert expert_succeeds(task, 1, 350)


def test_a_bowl_crowded_by_the_drawer_just_opened_is_slid_out_before_it_is_lifted():
    """The open drawer overhangs the bowl's rim on this start state: lifted straight up, the bowl
    tipped off the fingers. Approached at carry height and slid out first, it goes in."""
    env = LiberoEnv("KITCHEN_SCENE1_open_the_top_drawer_of_the_cabinet_and_put_the_bowl_in_it",
                    SETTINGS)  # fmt: skip
    try:
        assert first_success(env, 5, 320) is not None
        phases = [phase.name for phase in env._expert.plan]
        assert phases[:3] == ["rise", "across", "over"] and phases.index("slide") == 5
    finally:
        env.close()
    plate = LiberoEnv("KITCHEN_SCENE1_put_the_black_bowl_on_the_plate", SETTINGS)
    try:  # nothing crowds this bowl: the plain plan
        plate.expert_action(plate.reset(0))
        assert [phase.name for phase in plate._expert.plan][:4] == ["over", "down", "close", "lift"]
    finally:
        plate.close()


def test_fast_quality_renders_lighter_meshes_with_the_same_physics(drawer_env):
    full = LiberoEnv(DRAWER, RenderSettings(("agentview",), 32, 32, "default"))
    try:
        assert drawer_env.model.nmeshvert < full.model.nmeshvert / 5
        a, _ = rollout(drawer_env, 2, 25)
        b, _ = rollout(full, 2, 25)
        np.testing.assert_array_equal(a, b)
    finally:
        full.close()


@pytest.mark.parametrize("name", ["distractors-hard", "textures", "lighting"])
def test_static_conditions_keep_the_expert_trajectory(drawer_env, name):
    env, _ = make_env(DRAWER, SETTINGS, name, "eval", 4, suite="libero")
    try:
        clean, _ = rollout(drawer_env, 4, 20)
        changed, _ = rollout(env, 4, 20)
        np.testing.assert_array_equal(changed[:, : clean.shape[1]], clean)
        assert not np.array_equal(env.render()["agentview"], drawer_env.render()["agentview"])
    finally:
        env.close()


def test_distractors_are_their_own_entities_on_the_table():
    env, value = make_env(DRAWER, SETTINGS, "distractors-hard", "eval", 4, suite="libero")
    try:
        env.reset(4)
        extra = [i for i, name in enumerate(env.entities) if name.startswith("distractor_")]
        assert len(extra) == len(value.objects)
        placed = [env.data.body(env.entities[i]).xpos for i in extra]
        on_table = [p for p in placed if abs(p[2] - 0.9) < 0.1]
        assert on_table, "at least one distractor should be on the table top"
    finally:
        env.close()


def test_render_refuses_a_task_without_an_expert_before_any_work():
    from pipeline.config import RenderConfig
    from pipeline.demos.render import check_request

    cfg = RenderConfig(tasks=("s4-pick-up-the-book-on-the-left-and-place-it-on-top-of-the-shelf",),
                       cameras=("agentview",), horizon=300)  # fmt: skip
    with pytest.raises(InputError, match="no scripted expert.*tasks with one: KITCHEN"):
        check_request("libero", cfg)
    with pytest.raises(InputError, match="exceeds libero's limit of 600"):
        check_request("libero", RenderConfig(tasks=(DRAWER,), cameras=("agentview",), horizon=601))
