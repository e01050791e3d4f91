"""MetaWorld's table as the visual conditions see it: the `Tabletop` of the MetaWorld suite.

The table spans x +-0.7, y 0.2..1.0 with its top at z 0; the robot stands at y ~ 0 facing +y.
The layout is read from the raw MetaWorld env after reset: the hand (tcp), the object's and the
goal's positions, the origin of every task body, and the footprint of every task geom.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from pipeline.envs.metaworld_tasks import ROBOT_ROOT, TABLE_BODIES
from pipeline.envs.tabletop import Layout, footprints, frame_to_world, top_level_roots
from pipeline.errors import InputError

TABLE_X = (-0.5, 0.5)  # where distractors are placed
TABLE_Y = (0.35, 0.92)
TABLE_CENTRE = np.array([0.0, 0.6, 0.0])
TABLE_MATERIAL = "table_wood"
FLOOR_Z = -0.913
NOT_TASK_BODIES = TABLE_BODIES | {ROBOT_ROOT, "mocap"}


def task_bodies(model: mujoco.MjModel, prefix: str) -> np.ndarray:
    """(nbody,) whether each body's top-level body belongs to the task (not table, robot or
    distractor)."""
    roots = top_level_roots(model)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(r)) or "" for r in roots]
    return np.array(
        [
            root != 0 and name not in NOT_TASK_BODIES and not name.startswith(prefix)
            for root, name in zip(roots, names, strict=True)
        ]
    )


class MetaWorldTabletop:
    """The `Tabletop` of MetaWorld scenes (the reset hook gets the raw MetaWorld env)."""

    def table_geoms(self, spec: mujoco.MjSpec) -> list[Any]:
        geoms = [g for g in spec.body("tablelink").geoms if g.material == TABLE_MATERIAL]
        if not geoms:
            raise InputError(f"body 'tablelink' has no geom with material {TABLE_MATERIAL!r}")
        return geoms

    def floor_geoms(self, spec: mujoco.MjSpec) -> list[Any]:
        return [spec.geom("floor")]

    def centre(self, spec: mujoco.MjSpec) -> np.ndarray:
        return TABLE_CENTRE.copy()

    def to_world(self, spec: mujoco.MjSpec, offset: np.ndarray) -> np.ndarray:
        return frame_to_world(TABLE_CENTRE, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), offset)

    def parking(self, index: int, half_height: float) -> list[float]:
        return [3.0 + 0.2 * index, 3.5, FLOOR_Z + half_height + 1e-3]

    def model_data(self, env: Any) -> tuple[mujoco.MjModel, mujoco.MjData]:
        return env.model, env.data

    def layout(self, env: Any, prefix: str) -> Layout:
        model, data = env.model, env.data
        points = [env.tcp_center, env.obj_init_pos, env._target_pos]
        path = np.array([np.asarray(p, dtype=np.float64)[:2] for p in points if p is not None])
        task = task_bodies(model, prefix)
        top_level = task & (model.body_parentid == 0)
        geoms = np.flatnonzero(task[model.geom_bodyid])
        return Layout(path, data.xpos[top_level, :2].copy(), footprints(model, data, geoms),
                      (TABLE_X, TABLE_Y), 0.0)  # fmt: skip


METAWORLD_TABLETOP = MetaWorldTabletop()
