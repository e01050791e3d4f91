"""The `light` render quality: decimated visual meshes, the physics of `fast`, nearly its pixels.

Parametrized over the suites that build their scenes with `light` apart from `fast` (LIBERO's
`fast` is already light; tests/envs/test_libero.py checks it against the full meshes).
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from pipeline.envs import SUITES
from pipeline.envs.base import RenderSettings
from pipeline.envs.conditions import make_env
from pipeline.envs.mesh_lod import asset_path

CASES = {"metaworld": ("hammer", "corner2"), "so100": ("lift-cube", "side")}


def model_of(env) -> mujoco.MjModel:
    return env.raw.model if hasattr(env, "raw") else env.model


def expert_episode(env, seed: int, steps: int, camera: str) -> tuple[np.ndarray, np.ndarray]:
    """(T+1, S) states and (T, H, W, 3) frames of the expert's first `steps` steps."""
    state = env.reset(seed)
    states, frames = [state], []
    for _ in range(steps):
        state = env.step(env.expert_action(state)).state
        states.append(state)
        frames.append(env.render()[camera])
    return np.stack(states), np.stack(frames)


@pytest.fixture(scope="module", params=sorted(CASES))
def pair(request):
    """(suite, camera, fast env, light env) for the same task."""
    suite = request.param
    task, camera = CASES[suite]
    make = SUITES.get(suite).make
    fast = make(task, RenderSettings((camera,), 64, 64, "fast"))
    light = make(task, RenderSettings((camera,), 64, 64, "light"))
    yield suite, camera, fast, light
    fast.close()
    light.close()


def test_light_draws_fewer_faces_with_the_same_physics(pair):
    _, camera, fast, light = pair
    assert model_of(light).nmeshface < 0.7 * model_of(fast).nmeshface
    fast_states, fast_frames = expert_episode(fast, 3, 25, camera)
    light_states, light_frames = expert_episode(light, 3, 25, camera)
    np.testing.assert_array_equal(light_states, fast_states)
    difference = np.abs(light_frames.astype(np.int16) - fast_frames).mean()
    assert 0 < difference < 4, f"mean pixel difference {difference:.2f} (of 255)"


def test_a_condition_still_applies_under_light(pair):
    suite, camera, _, light = pair
    task, _ = CASES[suite]
    settings = RenderSettings((camera,), 64, 64, "light")
    changed, _ = make_env(task, settings, "textures", "eval", 1, suite=suite)
    try:
        assert model_of(changed).nmeshface == model_of(light).nmeshface
        changed.reset(1)
        light.reset(1)
        assert not np.array_equal(changed.render()[camera], light.render()[camera])
    finally:
        changed.close()


def test_relative_asset_files_resolve_against_the_model_folder(tmp_path):
    spec = mujoco.MjSpec()
    spec.meshdir = "meshes"
    assert asset_path(spec, "/abs/a.stl", spec.meshdir) == "/abs/a.stl"
    root = str(tmp_path)
    assert asset_path(spec, "a.stl", spec.meshdir, root) == f"{root}/meshes/a.stl"


def test_a_shrunk_texture_is_decoded_once_per_process_and_again_when_its_file_changes(
    tmp_path, monkeypatch
):
    from PIL import Image

    from pipeline.envs import mesh_lod

    picture = tmp_path / "wood.png"
    Image.new("RGB", (1024, 768), (120, 80, 40)).save(picture)
    spec = mujoco.MjSpec()
    opened = []
    real_open = Image.open
    monkeypatch.setattr(Image, "open", lambda path: opened.append(path) or real_open(path))
    textures = [spec.add_texture(name=f"t{i}", file=str(picture)) for i in range(2)]
    for texture in textures:
        texture.type = mujoco.mjtTexture.mjTEXTURE_2D
        mesh_lod._shrink_texture(texture, str(picture))
    assert len(opened) == 1
    assert [(t.width, t.height, t.file) for t in textures] == [(mesh_lod.MAX_TEXTURE, 384, "")] * 2
    before = mesh_lod._shrunk(str(picture), os.stat(picture).st_mtime_ns)[2]
    Image.new("RGB", (1024, 768), (0, 0, 255)).save(picture)
    os.utime(picture, ns=(1, 1))  # another modification time
    mesh_lod._shrink_texture(spec.add_texture(name="t2", file=str(picture)), str(picture))
    assert len(opened) == 2 and mesh_lod._shrunk(str(picture), 1)[2] != before
