"""LIBERO's tables as the visual conditions see them: the `Tabletop` of the LIBERO suite.

Each scene has one table, a top-level body whose name ends in 'table' (`table`,
`living_room_table`, `study_table`); the robot stands at its -x edge facing +x, so the robot's
right is -y. The layout after reset: the hand, then the objects of interest of the BDDL problem
(the path a policy's hand takes), the origins of every BDDL object and fixture, and the
footprints of their collision geoms; distractors go on the part of the table top the agentview
camera frames.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from pipeline.envs.tabletop import Layout, Range, footprints, frame_to_world, top_level_roots
from pipeline.errors import InputError

MARGIN = 0.06  # metres kept free along the table's edge
CLEARANCE = 0.07  # from the hand and the objects' origins (LIBERO's tables are crowded)
FRAMED = ((0.36, 0.96), (-0.4, 0.4))  # x, y offsets from the robot's base agentview frames
REACH = 0.66  # metres from the robot's base to the middle of its workspace
ROBOT_BASE = "robot0_base"
RIGHT = np.array([0.0, -1.0, 0.0])
FORWARD = np.array([1.0, 0.0, 0.0])


def table_body_name(names: list[str]) -> str:
    """The one top-level body name ending in 'table'."""
    tables = [n for n in names if n.endswith("table")]
    if len(tables) != 1:
        raise InputError(f"expected one table body among {names}, found {tables}")
    return tables[0]


def _spec_table(spec: mujoco.MjSpec) -> Any:
    return spec.body(table_body_name([b.name for b in spec.worldbody.bodies]))


def _subtree_geoms(body: Any) -> list[Any]:
    return [*body.geoms, *(g for child in body.bodies for g in _subtree_geoms(child))]


def _visual(geom: Any) -> bool:
    return geom.contype == 0 and geom.conaffinity == 0


def _model_table(model: mujoco.MjModel) -> int:
    tops = [b for b in range(1, model.nbody) if model.body_parentid[b] == 0]
    name = table_body_name([model.body(b).name for b in tops])
    return model.body(name).id


def table_top(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """(xy centre, xy half-extent) and the top height of the table's widest collision geom."""
    body = _model_table(model)
    solid = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    geoms = np.flatnonzero((top_level_roots(model)[model.geom_bodyid] == body) & solid)
    if len(geoms) == 0:
        raise InputError("the table body has no collision geom")
    boxes = footprints(model, data, geoms)
    widest = int(np.argmax(boxes[:, 1, 0] * boxes[:, 1, 1]))
    geom = geoms[widest]
    rot = data.geom_xmat[geom].reshape(3, 3)
    top = data.geom_xpos[geom][2] + (np.abs(rot) @ model.geom_aabb[geom, 3:])[2]
    return boxes[widest], np.array(top)


def _top(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    return float(table_top(model, data)[1])


def _open_area(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[Range, Range]:
    """The part of the table top the agentview camera frames (`FRAMED` from the robot's base),
    `MARGIN` in from the table's edge."""
    (centre, half), _ = table_top(model, data)
    base = data.body(ROBOT_BASE).xpos[:2]
    lo = np.maximum(centre - half + MARGIN, base + np.array([FRAMED[0][0], FRAMED[1][0]]))
    hi = np.minimum(centre + half - MARGIN, base + np.array([FRAMED[0][1], FRAMED[1][1]]))
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


class LiberoTabletop:
    """The `Tabletop` of LIBERO scenes (the reset hook gets the `LiberoEnv`)."""

    def table_geoms(self, spec: mujoco.MjSpec) -> list[Any]:
        geoms = [g for g in _subtree_geoms(_spec_table(spec)) if _visual(g)]
        if not geoms:
            raise InputError("the table body has no visual geom to retexture")
        return geoms

    def floor_geoms(self, spec: mujoco.MjSpec) -> list[Any]:
        named = [g for g in spec.worldbody.geoms if g.name == "floor"]
        bodies = [b for b in spec.worldbody.bodies if b.name == "floor"]
        return named + [
            g for b in bodies for g in _subtree_geoms(b)
        ]  # materials only: physics unchanged

    def centre(self, spec: mujoco.MjSpec) -> np.ndarray:
        """`REACH` ahead of the robot's base, at its height (the robot stands at table height;
        within 3 cm in LIBERO-90's three arenas)."""
        base = np.asarray(spec.body(ROBOT_BASE).pos, dtype=np.float64)
        return base + REACH * FORWARD

    def to_world(self, spec: mujoco.MjSpec, offset: np.ndarray) -> np.ndarray:
        return frame_to_world(self.centre(spec), RIGHT, FORWARD, offset)

    def parking(self, index: int, half_height: float) -> list[float]:
        return [2.5 + 0.2 * index, 2.5, half_height + 1e-3]

    def model_data(self, env: Any) -> tuple[mujoco.MjModel, mujoco.MjData]:
        return env.model, env.data

    def layout(self, env: Any, prefix: str) -> Layout:
        model, data, raw = env.model, env.data, env.raw
        named = [*raw.fixtures_dict, *raw.objects_dict]
        roots = top_level_roots(model)
        main = {model.body(f"{n}_main").id for n in named}
        task = np.array([int(r) in main for r in roots])
        interest = [n for n in raw.obj_of_interest if n in named]
        points = [raw.robots[0].eef_site_id]
        path = [data.site_xpos[points[0]][:2]] + [data.body(f"{n}_main").xpos[:2] for n in interest]
        solid = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        geoms = np.flatnonzero(task[model.geom_bodyid] & solid)
        bodies = np.array([data.body(b).xpos[:2] for b in main]).reshape(-1, 2)
        return Layout(np.array(path), bodies, footprints(model, data, geoms),
                      _open_area(model, data), _top(model, data), CLEARANCE)  # fmt: skip


LIBERO_TABLETOP = LiberoTabletop()
