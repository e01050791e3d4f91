"""Render stage throughput against a bare MuJoCo render loop of the same env and settings.

Run: `pytest tests/bench/bench_render.py -s -m bench`. Prints the median steps/s of each and their
ratio (goal >= 0.8). Both sides run the same seeds, cameras, size, quality and segmentation; the
stage also probes each seed without rendering, writes the Zarr store and builds its envs.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from pipeline.config import RenderConfig
from pipeline.demos.render import render_demos
from pipeline.envs.metaworld_tasks import ROTATED_CAMERAS
from pipeline.seeding import seed_for

CFG = RenderConfig(
    tasks=("button-press", "drawer-open"),
    demos_per_task=3,
    cameras=("corner2", "gripperPOV"),
    resolution=(128, 128),
    quality="fast",
    segmentation=True,
)
LIMIT = 0.8


def bare_loop(cfg: RenderConfig) -> tuple[int, float]:
    """Raw MetaWorld + mujoco.Renderer: expert steps with every camera (and segmentation) drawn."""
    import metaworld.policies
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    frames, started = 0, time.perf_counter()
    for task in cfg.tasks:
        env = ALL_V3_ENVIRONMENTS[f"{task}-v3"]()
        env._partially_observable, env._freeze_rand_vec = False, False
        env.seeded_rand_vec, env._set_task_called = True, True
        env.model.vis.quality.offsamples = 0
        color = mujoco.Renderer(env.model, *cfg.resolution)
        seg = mujoco.Renderer(env.model, *cfg.resolution)
        seg.enable_segmentation_rendering()
        for r in (color, seg):
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        policy = metaworld.policies.ENV_POLICY_MAP[f"{task}-v3"]()
        for index in range(cfg.demos_per_task):
            env.seed(seed_for("demo", cfg.seed, task, index))
            state, _ = env.reset()
            for _ in range(cfg.horizon):
                for camera in cfg.cameras:
                    for r in (color, seg):
                        r.update_scene(env.data, camera=camera)
                        image = r.render()
                        if camera in ROTATED_CAMERAS:
                            image = np.ascontiguousarray(image[::-1, ::-1])
                state, _, _, _, info = env.step(policy.get_action(state))
                frames += 1
                if info["success"]:
                    break
        color.close(), seg.close(), env.close()
    return frames, time.perf_counter() - started


def stage_run(cfg: RenderConfig) -> tuple[int, float]:
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        summary = render_demos("metaworld", cfg, Path(tmp) / "demos", progress=False)
        return summary.frames, time.perf_counter() - started


@pytest.mark.bench
def test_render_stage_vs_bare_loop():
    import warnings

    warnings.simplefilter("ignore", UserWarning)
    bare, stage = [], []
    for _ in range(3):  # interleaved, so machine noise hits both sides alike
        n, s = bare_loop(CFG)
        bare.append(n / s)
        n, s = stage_run(CFG)
        stage.append(n / s)
    ratio = statistics.median(stage) / statistics.median(bare)
    print(
        f"\nrender stage {statistics.median(stage):.1f} steps/s vs bare loop "
        f"{statistics.median(bare):.1f} steps/s ({len(CFG.cameras)} cameras + segmentation, "
        f"{CFG.resolution[0]} px, {CFG.quality}): ratio {ratio:.2f} (limit {LIMIT})"
    )
    assert ratio >= LIMIT
