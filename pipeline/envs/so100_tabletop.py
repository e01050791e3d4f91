"""The SO-100 bench's table as the visual conditions see it, its entity table, and the grip's
orientation.

The arm stands at the table's +x edge facing -x, so the robot's right is +y and forward is -x.
Condition values that hold positions (a key light) are offsets from the table-top centre in the
MetaWorld frame, mapped through `to_world`. Layout after reset: grip point -> cube -> goal.
Shape legend: K task bodies, G task geoms, 2 = xy, 3 = xyz.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from pipeline.envs.so100_scene import ARM, ARM_BASE, FLOOR_Z, TABLE_CENTRE
from pipeline.envs.tabletop import Layout, footprints, frame_to_world, top_level_roots
from pipeline.errors import InputError

RIGHT = np.array([0.0, 1.0, 0.0])
FORWARD = np.array([-1.0, 0.0, 0.0])
OPEN_AREA = ((-0.08, 0.24), (0.38, 0.82))  # x, y of the table top open to extra objects
CLEARANCE = 0.06
BACKGROUND_BODIES = frozenset({"workspace", "mocap"})
TASK_BODIES = ("cube", "bowl", "target")


def grip_quat(grip: np.ndarray) -> np.ndarray:
    """(4,) the fixed jaw's orientation with the fingers pointing down and its closing axis
    across the line from the arm's base to `grip` (columns: jaw x, y, z in the world)."""
    reach = np.asarray(grip[:2], dtype=np.float64) - ARM_BASE[:2]
    reach = reach / max(float(np.linalg.norm(reach)), 1e-9)
    z_axis = np.array([reach[0], reach[1], 0.0])
    x_axis = np.array([-reach[1], reach[0], 0.0])  # the reach turned 90 degrees about up
    rot = np.stack([x_axis, np.array([0.0, 0.0, 1.0]), z_axis], axis=1)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    return quat


def entity_table(model: mujoco.MjModel) -> tuple[tuple[str, ...], np.ndarray]:
    """Entity names (0 background, 1 table, 2 robot, then one per other top-level body with
    geoms) and the (G,) entity id of every geom."""
    names = ["background", "table", "robot"]
    roots = top_level_roots(model)
    body_entity = np.zeros(model.nbody, dtype=np.int64)
    for body in range(1, model.nbody):
        if roots[body] != body:
            continue
        name = model.body(body).name
        if name == "table":
            body_entity[body] = 1
        elif name == ARM:
            body_entity[body] = 2
        elif name not in BACKGROUND_BODIES:
            names.append(name)
            body_entity[body] = len(names) - 1
    if len(names) > 255:
        raise InputError(f"{len(names)} entities do not fit a uint8 segmentation map")
    entity = body_entity[roots][model.geom_bodyid]
    return tuple(names), entity.astype(np.uint8)


class SO100Tabletop:
    """The `Tabletop` of the SO-100 bench (the reset hook gets the `SO100Env`)."""

    def table_geoms(self, spec: mujoco.MjSpec) -> list[Any]:
        return [spec.geom("table_top")]

    def floor_geoms(self, spec: mujoco.MjSpec) -> list[Any]:
        return [spec.geom("floor")]

    def centre(self, spec: mujoco.MjSpec) -> np.ndarray:
        return TABLE_CENTRE.copy()

    def to_world(self, spec: mujoco.MjSpec, offset: np.ndarray) -> np.ndarray:
        return frame_to_world(TABLE_CENTRE, RIGHT, FORWARD, offset)

    def parking(self, index: int, half_height: float) -> list[float]:
        return [2.0 + 0.2 * index, 2.0, FLOOR_Z + half_height + 1e-3]

    def model_data(self, env: Any) -> tuple[mujoco.MjModel, mujoco.MjData]:
        return env.model, env.data

    def layout(self, env: Any, prefix: str) -> Layout:
        model, data = env.model, env.data
        bodies = [model.body(n).id for n in TASK_BODIES if _has_body(model, n)]
        task = np.isin(top_level_roots(model), bodies)
        geoms = np.flatnonzero(task[model.geom_bodyid])
        path = np.array([env.grip()[:2], env.cube()[:2], env.goal()[:2]])
        return Layout(path, data.xpos[bodies, :2].copy(), footprints(model, data, geoms),
                      OPEN_AREA, 0.0, CLEARANCE)  # fmt: skip


def _has_body(model: mujoco.MjModel, name: str) -> bool:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0


SO100_TABLETOP = SO100Tabletop()
