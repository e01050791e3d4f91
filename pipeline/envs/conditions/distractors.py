"""`distractors-<level>[-movable]`: extra objects on the table, static or free to be pushed.

Bodies are appended at the end of the worldbody (tasks hard-code qpos indices), parked on the
floor out of sight, and placed on the suite's table (its `Tabletop`) after each reset with an
RNG of their own derived from the episode seed, clear of the hand, the object, the goal and the
task's geoms. Static
distractors never collide (contype = conaffinity = 0), so trajectories stay bit-identical to the
clean scene; movable ones are free bodies with explicit mass and inertia that do collide. After
placing, only `mj_kinematics` and `mj_camlight` run: `mj_forward` would change the solver's warm
start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from pipeline.envs.conditions.base import (
    PoolName,
    ResetHook,
    SceneEdit,
    condition_rng,
    draw_rng,
    pick,
    uniform,
)
from pipeline.envs.conditions.placement import sample_spots
from pipeline.envs.tabletop import Tabletop
from pipeline.errors import InputError

PREFIX = "distractor_"
SHAPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
}
DENSITY = 400.0  # kg / m^3, light objects the arm can push
Range = tuple[float, float]


@dataclass(frozen=True)
class Distractor:
    """One object: its shape, footprint radius and half height (metres), and colour."""

    shape: str  # a key of SHAPES
    radius: float
    half_height: float
    rgb: tuple[float, float, float]

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise InputError(f"unknown distractor shape {self.shape!r}; known: {list(SHAPES)}")
        if self.radius <= 0 or self.half_height <= 0:
            raise InputError(
                f"distractor sizes must be positive, got {self.radius}, {self.half_height}"
            )


@dataclass(frozen=True)
class DistractorValue:
    """The objects of one episode, whether they move, and how far from the task path they go."""

    objects: tuple[Distractor, ...]
    movable: bool
    band: tuple[float, float]  # (low, high) distance from the hand -> object -> goal path, metres


@dataclass(frozen=True)
class DistractorPool:
    """What one pool draws objects from."""

    shapes: tuple[str, ...]
    palette: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        unknown = [s for s in self.shapes if s not in SHAPES]
        if unknown or not self.shapes or not self.palette:
            raise InputError(f"a pool needs known shapes {list(SHAPES)} and colours, got {self}")


@dataclass(frozen=True)
class Level:
    """How many objects, how large, and how close to the task path."""

    count: tuple[int, int]  # inclusive
    radius: Range
    band: Range

    def __post_init__(self) -> None:
        if not 1 <= self.count[0] <= self.count[1]:
            raise InputError(f"distractor count {self.count} must satisfy 1 <= low <= high")


LEVELS: dict[str, Level] = {
    "easy": Level(count=(1, 3), radius=(0.02, 0.03), band=(0.2, 1.0)),
    "hard": Level(count=(4, 8), radius=(0.03, 0.045), band=(0.12, 0.22)),
}
TRAIN = DistractorPool(
    shapes=("box", "cylinder"),
    palette=((0.85, 0.15, 0.15), (0.15, 0.65, 0.2), (0.95, 0.8, 0.1), (0.6, 0.2, 0.75)),
)
EVAL = DistractorPool(
    shapes=("sphere", "ellipsoid", "box", "cylinder"),
    palette=((0.1, 0.35, 0.9), (0.95, 0.45, 0.05), (0.1, 0.8, 0.8), (0.95, 0.4, 0.7)),
)


def _half_height(rng: np.random.Generator, shape: str, radius: float) -> float:
    if shape == "sphere":
        return radius
    if shape == "ellipsoid":
        return round(0.6 * radius, 4)  # oblate, so that it rests stably on its flat side
    return uniform(rng, (0.7 * radius, 1.6 * radius))


def draw_distractor(rng: np.random.Generator, pool: DistractorPool, level: Level) -> Distractor:
    """One object from `pool` at the size of `level`."""
    shape = pick(rng, pool.shapes)
    radius = uniform(rng, level.radius)
    base = pick(rng, pool.palette)
    rgb = tuple(round(min(1.0, c + uniform(rng, (-0.04, 0.04))), 4) for c in base)
    return Distractor(shape, radius, _half_height(rng, shape, radius), rgb)  # type: ignore[arg-type]


def geom_size(obj: Distractor) -> list[float]:
    """MuJoCo's size vector of the object's geom."""
    if obj.shape == "box":
        side = obj.radius / math.sqrt(2.0)  # the footprint radius is the half diagonal
        return [side, side, obj.half_height]
    if obj.shape == "cylinder":
        return [obj.radius, obj.half_height, 0.0]
    if obj.shape == "sphere":
        return [obj.radius, 0.0, 0.0]
    return [obj.radius, 0.8 * obj.radius, obj.half_height]


def mass_and_inertia(obj: Distractor) -> tuple[float, np.ndarray]:
    """Mass (kg) and diagonal inertia (kg m^2) of the solid object at `DENSITY`."""
    a, b, c = geom_size(obj)
    if obj.shape == "box":
        mass = DENSITY * 8 * a * b * c
        return mass, mass / 3 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    if obj.shape == "cylinder":
        mass = DENSITY * math.pi * a * a * 2 * b
        side = mass * (3 * a * a + 4 * b * b) / 12
        return mass, np.array([side, side, mass * a * a / 2])
    if obj.shape == "sphere":
        mass = DENSITY * 4 / 3 * math.pi * a**3
        return mass, np.full(3, 0.4 * mass * a * a)
    mass = DENSITY * 4 / 3 * math.pi * a * b * c
    return mass, mass / 5 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


def add_distractors(spec: mujoco.MjSpec, value: DistractorValue, tabletop: Tabletop) -> None:
    """Append one body per object at the end of the worldbody, parked out of sight."""
    for index, obj in enumerate(value.objects):
        parked = tabletop.parking(index, obj.half_height)
        body = spec.worldbody.add_body(name=f"{PREFIX}{index}", pos=parked)
        geom = body.add_geom(
            name=f"{PREFIX}{index}_geom",
            type=SHAPES[obj.shape],
            size=geom_size(obj),
            rgba=[*obj.rgb, 1.0],
            group=1,
        )
        if value.movable:
            body.add_freejoint(name=f"{PREFIX}{index}_joint")
            mass, inertia = mass_and_inertia(obj)
            body.mass, body.inertia, body.explicitinertial = mass, inertia, True
            body.ipos, body.iquat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]  # unset ipos is NaN
            geom.contype, geom.conaffinity, geom.condim = 1, 1, 3
        else:
            geom.contype, geom.conaffinity = 0, 0


def _yaw_quat(rng: np.random.Generator) -> np.ndarray:
    half = rng.uniform(0.0, math.pi)
    return np.array([math.cos(half), 0.0, 0.0, math.sin(half)])


def _move(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    index: int,
    pos: list[float],
    quat: np.ndarray,
    movable: bool,
) -> None:
    body = model.body(f"{PREFIX}{index}").id
    if not movable:
        model.body_pos[body], model.body_quat[body] = pos, quat
        return
    joint = model.body_jntadr[body]
    qpos, dof = model.jnt_qposadr[joint], model.jnt_dofadr[joint]
    data.qpos[qpos : qpos + 7] = [*pos, *quat]
    data.qvel[dof : dof + 6] = 0.0


def place_distractors(env: Any, seed: int, value: DistractorValue, tabletop: Tabletop) -> None:
    """Put the objects on the table for the episode `seed`; unplaceable ones stay parked."""
    rng = condition_rng("distractor-placement", seed)
    model, data = tabletop.model_data(env)
    layout = tabletop.layout(env, PREFIX)
    spots = sample_spots(rng, tuple(o.radius for o in value.objects), layout, value.band)
    for index, (obj, spot) in enumerate(zip(value.objects, spots, strict=True)):
        quat = _yaw_quat(rng)
        if spot is None:
            pos = tabletop.parking(index, obj.half_height)
        else:
            pos = [*spot.tolist(), layout.top + obj.half_height + 1e-4]
        _move(model, data, index, pos, quat, value.movable)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)


@dataclass(frozen=True)
class DistractorCondition:
    """Extra objects at one level of difficulty, static or movable."""

    name: str
    level: Level
    movable: bool
    train: DistractorPool
    eval: DistractorPool

    def draw(self, pool: PoolName, seed: int) -> DistractorValue:
        """The objects of the episode `seed` from `pool`."""
        rng = draw_rng(self.name, pool, seed)
        source = self.train if pool == "train" else self.eval
        count = int(rng.integers(self.level.count[0], self.level.count[1] + 1))
        objects = tuple(draw_distractor(rng, source, self.level) for _ in range(count))
        return DistractorValue(objects, self.movable, self.level.band)

    def scene_edit(self, value: DistractorValue, tabletop: Tabletop) -> SceneEdit | None:
        """Append the objects to the spec before compile."""
        return lambda spec: add_distractors(spec, value, tabletop)

    def on_reset(self, value: DistractorValue, tabletop: Tabletop) -> ResetHook | None:
        """Place the objects on the table after each reset."""
        return lambda env, seed: place_distractors(env, seed, value, tabletop)


def condition_name(level: str, movable: bool) -> str:
    """'distractors-easy', 'distractors-hard-movable', ..."""
    return f"distractors-{level}" + ("-movable" if movable else "")


DISTRACTORS: tuple[DistractorCondition, ...] = tuple(
    DistractorCondition(condition_name(level, movable), spec, movable, TRAIN, EVAL)
    for level, spec in LEVELS.items()
    for movable in (False, True)
)
