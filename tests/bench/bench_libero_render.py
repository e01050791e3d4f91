"""LIBERO frame cost per render quality, and what `fast` (decimated visual meshes) looks like.

    MUJOCO_GL=egl python tests/bench/bench_libero_render.py [--tasks a,b] [--picture F.png]

For each task and quality: median milliseconds to render one frame of both cameras at 128 px,
beside the median physics step of the same env, and the ratio default / fast. With --picture, a
grid of the first frame under each quality (rows: tasks; columns: default, balanced, fast).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pipeline.envs.base import QUALITIES, RenderSettings
from pipeline.envs.libero import LiberoEnv

TASKS = "k10-close-the-top-drawer-of-the-cabinet,l2-pick-up-the-milk-and-put-it-in-the-basket"
CAMERAS = ("agentview", "robot0_eye_in_hand")
FRAMES = 15


def measure(task: str, quality: str) -> tuple[float, float, np.ndarray, int]:
    """Median ms per two-camera frame and per physics step, the first frame, mesh vertices."""
    env = LiberoEnv(task, RenderSettings(CAMERAS, 128, 128, quality))
    env.reset(0)
    first = env.render()
    render, physics = [], []
    for _ in range(FRAMES):
        started = time.perf_counter()
        env.render()
        render.append(time.perf_counter() - started)
        started = time.perf_counter()
        env.step(np.zeros(7))
        physics.append(time.perf_counter() - started)
    vertices = int(env.model.nmeshvert)
    env.close()
    picture = np.concatenate([first[c] for c in CAMERAS], axis=0)
    return 1000 * float(np.median(render)), 1000 * float(np.median(physics)), picture, vertices


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default=TASKS)
    parser.add_argument("--picture", default=None)
    args = parser.parse_args()
    rows = []
    for task in args.tasks.split(","):
        ms, row = {}, []
        for quality in ("default", "balanced", "fast"):
            assert quality in QUALITIES
            frame, step, picture, vertices = measure(task, quality)
            ms[quality] = frame
            row.append(picture)
            print(f"{task:<48} {quality:<9} {frame:7.1f} ms/frame (2 cameras)  "
                  f"physics {step:5.1f} ms/step  {vertices:>9,} mesh vertices",
                  flush=True)  # fmt: skip
        print(f"{task:<48} default / fast = {ms['default'] / ms['fast']:.1f}x", flush=True)
        rows.append(np.concatenate(row, axis=1))
    if args.picture:
        from PIL import Image

        Image.fromarray(np.concatenate(rows, axis=0)).save(args.picture)
        print(f"picture -> {args.picture}")


if __name__ == "__main__":
    main()
