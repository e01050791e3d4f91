"""The MetaWorld env: seeding, experts, cameras, segmentation, bad names."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.envs.base import RenderSettings
from pipeline.envs.metaworld import MetaWorldEnv, metaworld_tasks
from pipeline.envs.metaworld_tasks import INSTRUCTIONS, PAPER_TASKS
from pipeline.seeding import seed_for

SETTINGS = RenderSettings(("corner2", "topview"), 48, 48, "fast", segmentation=True)


def rollout(env: MetaWorldEnv, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray, bool]:
    state, states, actions, success = env.reset(seed), [], [], False
    for _ in range(steps):
        action = env.expert_action(state)
        step = env.step(action)
        states.append(state)
        actions.append(action)
        state, success = step.state, success or step.success
    return np.stack(states), np.stack(actions), success


def test_every_task_has_an_instruction():
    assert set(metaworld_tasks()) == set(INSTRUCTIONS)
    assert set(PAPER_TASKS) <= set(metaworld_tasks())


def test_same_seed_same_episode_across_instances():
    a, b = MetaWorldEnv("drawer-open", SETTINGS), MetaWorldEnv("drawer-open", SETTINGS)
    try:
        rollout(a, 999, 5)  # an earlier episode must not leak into the next one
        sa, aa, _ = rollout(a, 7, 30)
        sb, ab, _ = rollout(b, 7, 30)
        np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(aa, ab)
        a.reset(7), b.reset(7)
        np.testing.assert_array_equal(a.render()["corner2"], b.render()["corner2"])
        s_other, _, _ = rollout(a, 8, 1)
        assert not np.array_equal(s_other[0], sa[0]), "different seeds must move the objects"
    finally:
        a.close(), b.close()


def test_expert_solves_button_press():
    env = MetaWorldEnv("button-press-v3", SETTINGS)
    try:
        assert env.task == "button-press"
        assert rollout(env, seed_for("demo", 0, "button-press", 0), 150)[2]
    finally:
        env.close()


def test_frames_segmentation_and_proprio():
    env = MetaWorldEnv("hammer", SETTINGS)
    try:
        state = env.reset(3)
        frames, seg = env.render(), env.segment()
        assert set(frames) == set(seg) == {"corner2", "topview"}
        assert frames["corner2"].shape == (48, 48, 3) and frames["corner2"].dtype == np.uint8
        assert seg["corner2"].shape == (48, 48) and seg["corner2"].dtype == np.uint8
        assert env.entities[:3] == ("background", "table", "robot") and len(env.entities) >= 4
        seen = np.unique(seg["topview"])
        assert {1, 2} <= set(seen.tolist()) and seen.max() < len(env.entities)
        np.testing.assert_allclose(env.proprio(), state[:4].astype(np.float32))
        assert state.shape == (39,)
    finally:
        env.close()


def test_corner_cameras_are_made_upright():
    """The raw corner image is rotated 180 degrees; the env's frame is that image turned back."""
    import mujoco

    env = MetaWorldEnv("button-press", RenderSettings(("corner",), 32, 32))
    try:
        env.reset(1)
        raw = mujoco.Renderer(env.raw.model, 32, 32)
        raw.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        raw.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        raw.update_scene(env.raw.data, camera="corner")
        np.testing.assert_array_equal(env.render()["corner"], raw.render()[::-1, ::-1])
        raw.close()
    finally:
        env.close()


def test_unknown_task_and_camera_list_the_valid_ones():
    with pytest.raises(ValueError, match="valid: .*button-press"):
        MetaWorldEnv("button-pres", SETTINGS)
    with pytest.raises(ValueError, match="valid: .*gripperPOV"):
        MetaWorldEnv("button-press", RenderSettings(("front",), 32, 32))


def test_seeds_are_stable_and_split_apart():
    assert seed_for("demo", 0, "hammer", 3) == seed_for("demo", 0, "hammer", 3)
    demo = {seed_for("demo", 0, "hammer", i, a) for i in range(50) for a in range(3)}
    evals = {seed_for("eval", 0, "hammer", i) for i in range(50)}
    assert len(demo) == 150 and not demo & evals
    with pytest.raises(ValueError, match="allowed"):
        seed_for("test", 0, "hammer", 0)


def test_goal_is_observed_and_goal_tasks_are_solved():
    """The goal (state[36:39]) must be visible: with it zeroed, assembly's expert never succeeds."""
    env = MetaWorldEnv("assembly", SETTINGS)
    try:
        states, _, success = rollout(env, seed_for("demo", 0, "assembly", 0), 200)
        assert np.abs(states[:, 36:39]).sum(1).min() > 0
        assert success
    finally:
        env.close()


@pytest.mark.parametrize("quality", ["fast", "balanced"])
def test_no_shadow_map_without_shadows_and_the_same_pixels(quality, monkeypatch):
    """Qualities without shadows build no shadow map; the frames equal those rendered with one."""
    import pipeline.envs.render as render

    settings = RenderSettings(("corner2",), 64, 64, quality)

    def frames() -> tuple[int, np.ndarray]:
        env = MetaWorldEnv("drawer-open", settings)
        env.reset(5)
        shots = [env.render()["corner2"]]
        for _ in range(3):
            env.step(np.full(4, 0.5))
            shots.append(env.render()["corner2"])
        size = int(env.raw.model.vis.quality.shadowsize)
        env.close()
        return size, np.stack(shots)

    size, lean = frames()
    monkeypatch.setattr(render, "SHADOWLESS", ())  # build the shadow map, switch shadows off
    monkeypatch.setattr(render, "_scene_flags", _flags_without_shadows)
    full_size, full = frames()
    assert size == 0 and full_size > 0
    np.testing.assert_array_equal(lean, full)


def _flags_without_shadows(renderer, settings) -> None:
    import mujoco

    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    if settings.quality == "fast":
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
