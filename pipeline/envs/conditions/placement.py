"""Where distractors may go: the task's layout after reset, and seeded rejection sampling.

The layout is read from the raw MetaWorld env: the hand (tcp), the object's and the goal's
positions, the origin of every task body, and the world-frame footprint of every geom of the
task's own bodies. A spot is accepted when it keeps clear of all of them and of the distractors
already placed. Shape legend: G task geoms, K task bodies, 2 = xy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from pipeline.envs.metaworld_tasks import ROBOT_ROOT, TABLE_BODIES

# Table-top area where distractors are placed (the table spans x +-0.7, y 0.2..1.0, top at z 0).
TABLE_X = (-0.5, 0.5)
TABLE_Y = (0.35, 0.92)
KEY_POINT_CLEARANCE = 0.12  # from hand, object, goal and task bodies, in xy, beyond the radius
GEOM_CLEARANCE = 0.04  # from the footprint of any task geom, beyond the distractor's radius
GAP = 0.02  # between two distractors, beyond their radii
NOT_TASK_BODIES = TABLE_BODIES | {ROBOT_ROOT, "mocap"}


@dataclass(frozen=True)
class Layout:
    """The task's layout in the table plane."""

    path: np.ndarray  # (3, 2) hand -> object -> goal polyline
    bodies: np.ndarray  # (K, 2) origins of the task's top-level bodies
    boxes: np.ndarray  # (G, 2, 2) per task geom: xy centre, xy half-extent


def _task_bodies(model: mujoco.MjModel, prefix: str) -> np.ndarray:
    """(nbody,) whether each body's top-level body belongs to the task (not table, robot or
    distractor)."""
    roots = np.arange(model.nbody)
    while np.any(model.body_parentid[roots] != 0):
        roots = np.where(model.body_parentid[roots] != 0, model.body_parentid[roots], roots)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(r)) or "" for r in roots]
    return np.array(
        [
            root != 0 and name not in NOT_TASK_BODIES and not name.startswith(prefix)
            for root, name in zip(roots, names, strict=True)
        ]
    )


def _footprints(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray) -> np.ndarray:
    """(G, 2, 2) world-frame xy centre and half-extent of each geom's bounding box."""
    rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
    centre = data.geom_xpos[geoms] + np.einsum("gij,gj->gi", rot, model.geom_aabb[geoms, :3])
    half = np.einsum("gij,gj->gi", np.abs(rot), model.geom_aabb[geoms, 3:])
    return np.stack([centre[:, :2], half[:, :2]], axis=1)


def read_layout(raw_env: Any, prefix: str) -> Layout:
    """The layout of the episode just reset in `raw_env` (distractors named `prefix*` excluded)."""
    model, data = raw_env.model, raw_env.data
    points = [raw_env.tcp_center, raw_env.obj_init_pos, raw_env._target_pos]
    path = np.array([np.asarray(p, dtype=np.float64)[:2] for p in points if p is not None])
    task = _task_bodies(model, prefix)
    top_level = task & (model.body_parentid == 0)
    geoms = np.flatnonzero(task[model.geom_bodyid])
    return Layout(path, data.xpos[top_level, :2].copy(), _footprints(model, data, geoms))


def path_distance(xy: np.ndarray, path: np.ndarray) -> float:
    """Distance in the plane from `xy` (2,) to the polyline `path` (P, 2)."""
    best = float(np.min(np.linalg.norm(path - xy, axis=1)))
    for a, b in zip(path[:-1], path[1:], strict=True):
        ab = b - a
        t = float(np.clip(np.dot(xy - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
        best = min(best, float(np.linalg.norm(a + t * ab - xy)))
    return best


def point_distance(xy: np.ndarray, points: np.ndarray) -> float:
    """Distance in the plane from `xy` (2,) to the nearest of `points` (K, 2); inf if none."""
    return float(np.min(np.linalg.norm(points - xy, axis=1))) if len(points) else float("inf")


def box_distance(xy: np.ndarray, boxes: np.ndarray) -> float:
    """Distance in the plane from `xy` (2,) to the nearest of `boxes` (G, 2, 2); inf if none."""
    if len(boxes) == 0:
        return float("inf")
    outside = np.maximum(np.abs(xy - boxes[:, 0]) - boxes[:, 1], 0.0)
    return float(np.min(np.linalg.norm(outside, axis=1)))


def accepts(
    xy: np.ndarray,
    radius: float,
    layout: Layout,
    band: tuple[float, float],
    placed: list[tuple[np.ndarray, float]],
) -> bool:
    """Whether a distractor of `radius` fits at `xy`, `band` (low, high) away from the task path."""
    to_path = path_distance(xy, layout.path) - radius
    if not max(band[0], KEY_POINT_CLEARANCE) <= to_path <= band[1]:
        return False
    if point_distance(xy, layout.bodies) < radius + KEY_POINT_CLEARANCE:
        return False
    if box_distance(xy, layout.boxes) < radius + GEOM_CLEARANCE:
        return False
    return all(np.linalg.norm(xy - p) >= radius + r + GAP for p, r in placed)


def sample_spots(
    rng: np.random.Generator,
    radii: tuple[float, ...],
    layout: Layout,
    band: tuple[float, float],
    tries: int = 1000,
) -> list[np.ndarray | None]:
    """An xy spot per radius, in order, by rejection sampling; None where none was found."""
    placed: list[tuple[np.ndarray, float]] = []
    spots: list[np.ndarray | None] = []
    for radius in radii:
        candidates = rng.uniform((TABLE_X[0], TABLE_Y[0]), (TABLE_X[1], TABLE_Y[1]), (tries, 2))
        spot = next((c for c in candidates if accepts(c, radius, layout, band, placed)), None)
        if spot is not None:
            placed.append((spot, radius))
        spots.append(spot)
    return spots
