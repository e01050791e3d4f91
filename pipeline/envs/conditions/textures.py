"""`textures`: procedural table and floor materials (builtin checker, gradient, flat textures).

New textures and materials are added to the spec and the table top's and the floor's visual
geoms (as the suite's `Tabletop` names them) are pointed at them. Train and eval pools use
disjoint patterns and disjoint colour palettes.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from pipeline.envs.conditions.base import PoolName, ResetHook, SceneEdit, draw_rng, pick, uniform
from pipeline.envs.tabletop import Tabletop
from pipeline.errors import InputError

RGB = tuple[float, float, float]
BUILTINS = {
    "checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
    "gradient": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
    "flat": mujoco.mjtBuiltin.mjBUILTIN_FLAT,
}
MARKS = {
    "none": mujoco.mjtMark.mjMARK_NONE,
    "edge": mujoco.mjtMark.mjMARK_EDGE,
    "cross": mujoco.mjtMark.mjMARK_CROSS,
    "random": mujoco.mjtMark.mjMARK_RANDOM,
}
TEXTURE_SIZE = 256


@dataclass(frozen=True)
class Surface:
    """One procedural material: a builtin pattern, an optional mark, two colours, a repeat."""

    pattern: str  # a key of BUILTINS
    mark: str  # a key of MARKS
    rgb1: RGB
    rgb2: RGB
    repeat: float  # texture repeats per metre

    def __post_init__(self) -> None:
        if self.pattern not in BUILTINS:
            raise InputError(f"unknown texture pattern {self.pattern!r}; known: {list(BUILTINS)}")
        if self.mark not in MARKS:
            raise InputError(f"unknown texture mark {self.mark!r}; known: {list(MARKS)}")


@dataclass(frozen=True)
class TextureValue:
    """The table's and the floor's new materials."""

    table: Surface
    floor: Surface


@dataclass(frozen=True)
class TexturePool:
    """Patterns (pattern, mark) and colours one pool draws from."""

    patterns: tuple[tuple[str, str], ...]
    palette: tuple[RGB, ...]
    table_repeat: tuple[float, float]  # repeats per metre
    floor_repeat: tuple[float, float]

    def __post_init__(self) -> None:
        if len(self.palette) < 2:
            raise InputError(f"a texture palette needs at least 2 colours, got {len(self.palette)}")


TRAIN = TexturePool(
    patterns=(("checker", "none"), ("flat", "random")),
    palette=(
        (0.80, 0.25, 0.20), (0.25, 0.55, 0.25), (0.85, 0.75, 0.35), (0.45, 0.30, 0.60),
        (0.90, 0.90, 0.85), (0.30, 0.30, 0.32), (0.75, 0.45, 0.20), (0.20, 0.60, 0.60),
    ),
    table_repeat=(3.0, 6.0),
    floor_repeat=(1.0, 2.0),
)  # fmt: skip
EVAL = TexturePool(
    patterns=(("gradient", "none"), ("checker", "edge"), ("flat", "cross")),
    palette=(
        (0.20, 0.35, 0.80), (0.90, 0.50, 0.65), (0.55, 0.80, 0.30), (0.10, 0.10, 0.12),
        (0.95, 0.60, 0.10), (0.60, 0.15, 0.35), (0.70, 0.85, 0.95), (0.40, 0.25, 0.15),
    ),
    table_repeat=(7.0, 12.0),
    floor_repeat=(2.5, 4.0),
)  # fmt: skip


def _jitter(rng: np.random.Generator, rgb: RGB) -> RGB:
    return tuple(round(min(1.0, max(0.0, c + uniform(rng, (-0.03, 0.03)))), 4) for c in rgb)  # type: ignore[return-value]


def draw_surface(
    rng: np.random.Generator, pool: TexturePool, repeat: tuple[float, float]
) -> Surface:
    """One surface from `pool`: two distinct palette colours, slightly jittered."""
    pattern, mark = pick(rng, pool.patterns)
    first, second = rng.choice(len(pool.palette), size=2, replace=False)
    rgb1, rgb2 = _jitter(rng, pool.palette[first]), _jitter(rng, pool.palette[second])
    return Surface(pattern, mark, rgb1, rgb2, uniform(rng, repeat, digits=2))


def add_surface(spec: mujoco.MjSpec, name: str, surface: Surface) -> str:
    """Add `surface` as a 2-D texture and a material named `name`; returns the material name."""
    spec.add_texture(
        name=f"{name}_texture",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=BUILTINS[surface.pattern],
        mark=MARKS[surface.mark],
        markrgb=surface.rgb2 if surface.pattern == "flat" else (1.0, 1.0, 1.0),
        random=0.05 if surface.mark == "random" else 0.0,
        width=TEXTURE_SIZE,
        height=TEXTURE_SIZE,
        rgb1=surface.rgb1,
        rgb2=surface.rgb2,
    )
    material = spec.add_material(
        name=name,
        texrepeat=[surface.repeat, surface.repeat],
        texuniform=True,
        specular=0.3,
        shininess=0.2,
    )
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"{name}_texture"
    return name


def retexture(spec: mujoco.MjSpec, value: TextureValue, tabletop: Tabletop) -> None:
    """Point the table's visual geoms and the floor at new procedural materials."""
    table = add_surface(spec, "condition_table", value.table)
    floor = add_surface(spec, "condition_floor", value.floor)
    for geom in tabletop.table_geoms(spec):
        geom.material = table
    for geom in tabletop.floor_geoms(spec):
        geom.material = floor


@dataclass(frozen=True)
class TextureCondition:
    """New table and floor materials, drawn from disjoint train and eval pools."""

    name: str
    train: TexturePool
    eval: TexturePool

    def draw(self, pool: PoolName, seed: int) -> TextureValue:
        """The table and floor of the episode `seed` from `pool`."""
        rng = draw_rng(self.name, pool, seed)
        source = self.train if pool == "train" else self.eval
        table = draw_surface(rng, source, source.table_repeat)
        return TextureValue(table=table, floor=draw_surface(rng, source, source.floor_repeat))

    def scene_edit(self, value: TextureValue, tabletop: Tabletop) -> SceneEdit | None:
        """Retexture the spec before compile."""
        return lambda spec: retexture(spec, value, tabletop)

    def on_reset(self, value: TextureValue, tabletop: Tabletop) -> ResetHook | None:
        """Nothing to do after reset."""
        return None


TEXTURES = TextureCondition("textures", TRAIN, EVAL)
