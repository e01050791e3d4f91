"""A labelled PNG grid of tasks (rows) x conditions (columns), one first frame per cell.

Row `task` shows the task's first episode of the seed split that goes with `pool` (demo seeds for
train values, eval seeds for eval values); each cell is built with `make_env` under the
condition's value for that episode, so the grid shows what those episodes start from.
Shape legend: H, W image height and width.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from pipeline.envs.base import SUITES, RenderSettings
from pipeline.envs.conditions import PoolName, make_env
from pipeline.errors import InputError
from pipeline.seeding import seed_for

CELL_INCHES = 1.8
SPLIT_OF_POOL = {"train": "demo", "eval": "eval"}


def first_frame(
    task: str,
    condition: str,
    settings: RenderSettings,
    pool: PoolName,
    seed: int,
    suite: str = "metaworld",
) -> np.ndarray:
    """The (H, W, 3) uint8 frame of the first camera of `settings` right after reset."""
    episodes = "demo" if pool == "train" else "rollout"
    env, _ = make_env(task, settings, condition, pool, seed, suite=suite, episodes=episodes)
    try:
        env.reset(seed)
        return env.render()[settings.cameras[0]]
    finally:
        env.close()


def save_grid(
    frames: list[list[np.ndarray]], rows: Sequence[str], columns: Sequence[str], out_png: Path
) -> Path:
    """Write `frames` (rows x columns of (H, W, 3)) as a labelled PNG grid."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(CELL_INCHES * len(columns), CELL_INCHES * len(rows)))
    FigureCanvasAgg(figure)
    axes = figure.subplots(len(rows), len(columns), squeeze=False)
    for r, row in enumerate(frames):
        for c, frame in enumerate(row):
            ax = axes[r][c]
            ax.imshow(frame)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(columns[c], fontsize=9)
            if c == 0:
                ax.set_ylabel(rows[r], fontsize=9)
    figure.tight_layout(pad=0.3)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out_png, dpi=100)
    return out_png


def condition_gallery(
    tasks: Sequence[str],
    conditions: Sequence[str],
    settings: RenderSettings,
    camera: str,
    out_png: str | Path,
    pool: PoolName = "eval",
    seed: int = 0,
    suite: str = "metaworld",
) -> Path:
    """Render a tasks x conditions grid of first frames from `camera` and save it as a PNG.

    Args:
        tasks: task names of `suite`, one row each (labelled by their alias where the suite
            has short ones).
        conditions: condition names (see `CONDITIONS.names()`), one column each.
        settings: image size and render quality; its camera list is replaced by `camera`.
        camera: the camera every cell is rendered from.
        out_png: where the PNG goes (parent folders are created).
        pool: which pool the condition values are drawn from.
        seed: base seed; row `task` shows episode `seed_for(SPLIT_OF_POOL[pool], seed, task, 0)`.
        suite: the registered suite the tasks belong to.

    Returns:
        The path of the written PNG.
    """
    if not tasks or not conditions:
        raise InputError(f"a gallery needs tasks and conditions, got {tasks!r} x {conditions!r}")
    single = replace(settings, cameras=(camera,), segmentation=False)
    rollout = {"policy_seed": 0} if SPLIT_OF_POOL[pool] == "eval" else {}  # as policy seed 0's
    seeds = {t: seed_for(SPLIT_OF_POOL[pool], seed, t, 0, **rollout) for t in tasks}
    frames = [[first_frame(t, c, single, pool, seeds[t], suite) for c in conditions] for t in tasks]
    found = SUITES.get(suite)
    labels = [found.aliases(found.canonical_task(t)) if found.aliases else t for t in tasks]
    return save_grid(frames, labels, list(conditions), Path(out_png))
