"""`lighting`: brighter, darker, tinted, or a key light cast from the left or the right.

The scene's lights and the headlight are rescaled and tinted in the spec; the cast variants dim
them and add one spot light low on one side of the table, aimed at its centre and falling off
with distance, so that one side of the scene is lit and the other is in the dark. Key-light
positions are drawn in MetaWorld's frame and placed in another suite's scene through its
`Tabletop` (same side of the robot, same distance and elevation). Train and eval
pools draw every parameter from disjoint ranges (or disjoint hue sets), so no eval value is ever
seen in training.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from pipeline.envs.conditions.base import PoolName, ResetHook, SceneEdit, draw_rng, pick, uniform
from pipeline.envs.tabletop import Tabletop
from pipeline.errors import InputError

KINDS: tuple[str, ...] = ("brighter", "darker", "tinted", "cast-left", "cast-right")
TABLE_CENTRE = np.array([0.0, 0.6, 0.0])  # MetaWorld's, the frame key-light positions are in
KEY_DISTANCE = 1.0  # metres from the table centre to the key light
KEY_ATTENUATION = (0.2, 0.0, 1.2)  # constant, linear, quadratic: the near side gets ~6x the far
Range = tuple[float, float]


@dataclass(frozen=True)
class LightingValue:
    """One lighting change.

    Attributes:
        kind: one of `KINDS`.
        scale: multiplies the diffuse and specular colour of every scene light and the headlight.
        tint: (3,) multiplies those colours channel by channel (all ones: untinted).
        key_pos: position of an added key light aimed at the table centre, or None for none.
        key_diffuse: grey level of the key light's diffuse colour (0 without one).
    """

    kind: str
    scale: float
    tint: tuple[float, float, float]
    key_pos: tuple[float, float, float] | None
    key_diffuse: float


@dataclass(frozen=True)
class LightingPool:
    """Where one pool draws each parameter from."""

    brighter: Range
    darker: Range
    tint_hues: tuple[float, ...]  # hue centres in [0, 1); each draw jitters by +-0.03
    tint_saturation: Range
    cast_elevation_deg: Range  # key light's elevation above the table plane, seen from its centre
    cast_azimuth_deg: Range  # key light's swing towards +y (away from the robot)
    cast_diffuse: Range
    cast_dim: float = 0.35  # scale of the scene lights under a key light

    def __post_init__(self) -> None:
        for name in ("brighter", "darker", "tint_saturation", "cast_elevation_deg", "cast_diffuse"):
            low, high = getattr(self, name)
            if not low <= high:
                raise InputError(f"lighting pool {name}=({low}, {high}) must have low <= high")


TRAIN = LightingPool(
    brighter=(1.5, 1.8),
    darker=(0.45, 0.6),
    tint_hues=(0.05, 0.3, 0.85),  # orange, green, magenta
    tint_saturation=(0.3, 0.45),
    cast_elevation_deg=(25.0, 35.0),
    cast_azimuth_deg=(-15.0, 15.0),
    cast_diffuse=(0.6, 0.75),
)
EVAL = LightingPool(
    brighter=(1.9, 2.3),
    darker=(0.25, 0.4),
    tint_hues=(0.15, 0.55, 0.7),  # yellow, cyan, blue
    tint_saturation=(0.5, 0.65),
    cast_elevation_deg=(40.0, 50.0),
    cast_azimuth_deg=(20.0, 40.0),
    cast_diffuse=(0.8, 0.95),
)


def _tint(rng: np.random.Generator, pool: LightingPool) -> tuple[float, float, float]:
    hue = (pick(rng, pool.tint_hues) + uniform(rng, (-0.03, 0.03))) % 1.0
    rgb = colorsys.hsv_to_rgb(hue, uniform(rng, pool.tint_saturation), 1.0)
    return tuple(round(c, 4) for c in rgb)  # type: ignore[return-value]


def _key_pos(rng: np.random.Generator, pool: LightingPool, side: float) -> tuple[float, ...]:
    """Key-light position on the -x side (side=-1, the robot's left) or the +x side (+1)."""
    elevation = math.radians(uniform(rng, pool.cast_elevation_deg))
    azimuth = math.radians(uniform(rng, pool.cast_azimuth_deg))
    horizontal = KEY_DISTANCE * math.cos(elevation)
    offset = (side * horizontal * math.cos(azimuth), horizontal * math.sin(azimuth))
    pos = TABLE_CENTRE + np.array([*offset, KEY_DISTANCE * math.sin(elevation)])
    return tuple(round(float(c), 4) for c in pos)


def draw_lighting(rng: np.random.Generator, pool: LightingPool) -> LightingValue:
    """One lighting value from `pool`."""
    kind = pick(rng, KINDS)
    white = (1.0, 1.0, 1.0)
    if kind == "brighter":
        return LightingValue(kind, uniform(rng, pool.brighter), white, None, 0.0)
    if kind == "darker":
        return LightingValue(kind, uniform(rng, pool.darker), white, None, 0.0)
    if kind == "tinted":
        return LightingValue(kind, 1.0, _tint(rng, pool), None, 0.0)
    side = -1.0 if kind == "cast-left" else 1.0
    key_pos = _key_pos(rng, pool, side)
    return LightingValue(kind, pool.cast_dim, white, key_pos, uniform(rng, pool.cast_diffuse))


def relight(spec: mujoco.MjSpec, value: LightingValue, tabletop: Tabletop) -> None:
    """Apply `value` to the spec's lights and headlight."""
    factor = value.scale * np.asarray(value.tint)
    for light in spec.lights:
        light.diffuse = np.asarray(light.diffuse) * factor
        light.specular = np.asarray(light.specular) * factor
    head = spec.visual.headlight
    head.ambient = np.asarray(head.ambient) * factor
    head.diffuse = np.asarray(head.diffuse) * factor
    head.specular = np.asarray(head.specular) * factor
    if value.key_pos is not None:
        pos = tabletop.to_world(spec, np.asarray(value.key_pos) - TABLE_CENTRE)
        centre = tabletop.centre(spec)
        spec.worldbody.add_light(
            name="condition_key_light",
            directional=False,
            castshadow=True,
            pos=pos,
            dir=(centre - pos) / np.linalg.norm(centre - pos),
            cutoff=80.0,
            exponent=1.0,
            attenuation=KEY_ATTENUATION,
            diffuse=[value.key_diffuse] * 3,
            specular=[0.2 * value.key_diffuse] * 3,
        )


@dataclass(frozen=True)
class LightingCondition:
    """Scene lights rescaled, tinted, or dimmed under a key light from one side."""

    name: str
    train: LightingPool
    eval: LightingPool

    def draw(self, pool: PoolName, seed: int) -> LightingValue:
        """The lighting of the episode `seed` from `pool`."""
        rng = draw_rng(self.name, pool, seed)
        return draw_lighting(rng, self.train if pool == "train" else self.eval)

    def scene_edit(self, value: LightingValue, tabletop: Tabletop) -> SceneEdit | None:
        """Relight the spec before compile."""
        return lambda spec: relight(spec, value, tabletop)

    def on_reset(self, value: LightingValue, tabletop: Tabletop) -> ResetHook | None:
        """Nothing to do after reset: lights do not move."""
        return None


LIGHTING = LightingCondition("lighting", TRAIN, EVAL)
