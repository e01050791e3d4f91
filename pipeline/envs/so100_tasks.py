"""The simulated SO-100 bench's tasks: their objects, seeded layouts, instructions and success.

Every task has the red cube; `cube-in-bowl` adds a blue bowl (a floor and four low walls) and
`cube-on-square` a green square painted on the table (it has no collision). Positions are drawn
from the episode seed inside the arm's reach, the goal at least `MIN_GAP` from the cube.
Shape legend: 2 = table-plane xy, 3 = world xyz.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from pipeline.envs.base import require_known
from pipeline.envs.so100_scene import ARM_BASE

CUBE_HALF = 0.016
BOWL_INNER = 0.045  # half width inside the walls
BOWL_WALL = (0.006, 0.018)  # wall half thickness, half height
TARGET_HALF = 0.03
CUBE_AREA = ((0.06, 0.2), (0.47, 0.73))  # x, y ranges of the cube's start
GOAL_AREA = ((0.02, 0.2), (0.45, 0.75))
MIN_GAP = 0.1
LIFT_HEIGHT = 0.05  # cube bottom above the table for `lift-cube`
PLACE_TOLERANCE = 0.02
YAW_JITTER = 0.2  # radians
RELEASED_GAP = 0.05  # jaw pads further apart than this have let the cube go


@dataclass(frozen=True)
class TaskSpec:
    """One task: its instruction, the goal body it adds (or none) and its success test."""

    name: str
    instruction: str
    goal: str | None  # the goal body's name
    succeeded: Callable[[np.ndarray, np.ndarray, float], bool]  # (cube xyz, goal xyz, grip gap)


def _lifted(cube: np.ndarray, goal: np.ndarray, gap: float) -> bool:
    return bool(cube[2] - CUBE_HALF > LIFT_HEIGHT)


def _in_bowl(cube: np.ndarray, goal: np.ndarray, gap: float) -> bool:
    inside = np.all(np.abs(cube[:2] - goal[:2]) < BOWL_INNER - CUBE_HALF * 0.5)
    return bool(inside and cube[2] < goal[2] + 0.04 and gap > RELEASED_GAP)


def _on_square(cube: np.ndarray, goal: np.ndarray, gap: float) -> bool:
    on = np.linalg.norm(cube[:2] - goal[:2]) < PLACE_TOLERANCE and cube[2] < CUBE_HALF + 0.004
    return bool(on and gap > RELEASED_GAP)


TASKS: dict[str, TaskSpec] = {
    t.name: t
    for t in (
        TaskSpec("lift-cube", "pick up the red cube", None, _lifted),
        TaskSpec("cube-in-bowl", "put the red cube into the blue bowl", "bowl", _in_bowl),
        TaskSpec("cube-on-square", "put the red cube on the green square", "target", _on_square),
    )
}


def so100_tasks() -> tuple[str, ...]:
    """The task names of the so100 suite."""
    return tuple(TASKS)


def task_spec(name: str) -> TaskSpec:
    """The task `name`; an unknown one is an error listing the valid ones."""
    require_known("so100 task", (name,), so100_tasks())
    return TASKS[name]


def add_objects(spec: mujoco.MjSpec, task: TaskSpec) -> None:
    """Add the cube and the task's goal body to the bench (placed at reset)."""
    cube = spec.worldbody.add_body(name="cube", pos=[0.12, 0.6, CUBE_HALF])
    cube.add_freejoint(name="cube_joint")
    cube.add_geom(name="cube", type=mujoco.mjtGeom.mjGEOM_BOX, size=[CUBE_HALF] * 3,
                  material="cube_red", condim=4, friction=[1.0, 0.005, 0.0001], mass=0.03,
                  solref=[0.01, 1])  # fmt: skip
    if task.goal == "bowl":
        _add_bowl(spec)
    elif task.goal == "target":
        target = spec.worldbody.add_body(name="target", pos=[0.1, 0.5, 0.0], mocap=True)
        target.add_geom(name="target", type=mujoco.mjtGeom.mjGEOM_BOX,
                        size=[TARGET_HALF, TARGET_HALF, 0.0005], pos=[0, 0, 0.0005],
                        material="target_green", contype=0, conaffinity=0)  # fmt: skip


def _add_bowl(spec: mujoco.MjSpec) -> None:
    bowl = spec.worldbody.add_body(name="bowl", pos=[0.1, 0.5, 0.0], mocap=True)
    outer = BOWL_INNER + BOWL_WALL[0]
    box = mujoco.mjtGeom.mjGEOM_BOX
    bowl.add_geom(name="bowl_floor", type=box, size=[outer, outer, 0.002], pos=[0, 0, 0.002],
                  material="bowl_blue")  # fmt: skip
    for index, (dx, dy) in enumerate(((1, 0), (-1, 0), (0, 1), (0, -1))):
        half = [BOWL_WALL[0], outer, BOWL_WALL[1]] if dx else [outer, BOWL_WALL[0], BOWL_WALL[1]]
        bowl.add_geom(name=f"bowl_wall{index}", type=box, size=half,
                      pos=[dx * outer, dy * outer, BOWL_WALL[1]], material="bowl_blue")  # fmt: skip


def draw_layout(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """(cube xy, goal xy, cube yaw) of one episode; the cube faces the arm's base within
    `YAW_JITTER` (the jaw closes across the reach and cannot turn)."""
    cube = np.array([rng.uniform(*CUBE_AREA[0]), rng.uniform(*CUBE_AREA[1])])
    while True:
        goal = np.array([rng.uniform(*GOAL_AREA[0]), rng.uniform(*GOAL_AREA[1])])
        if np.linalg.norm(goal - cube) >= MIN_GAP:
            break
    facing = np.arctan2(cube[1] - ARM_BASE[1], cube[0] - ARM_BASE[0])
    return cube, goal, float(facing + rng.uniform(-YAW_JITTER, YAW_JITTER))
