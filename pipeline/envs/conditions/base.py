"""The `Condition` contract, its registry, seeded value draws and JSON descriptions.

A condition is a named family of scene changes with two disjoint pools of values (train, eval),
as in Factor World: one value is drawn per episode from the episode seed, then turned into a
model edit applied before compile (`scene_edit`) and an adjustment made after each reset
(`on_reset`), both through the suite's `Tabletop`, so that one value changes any suite's scene.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Callable
from dataclasses import asdict, is_dataclass
from typing import Any, Literal, Protocol

import mujoco
import numpy as np

from pipeline.envs.tabletop import Tabletop
from pipeline.errors import InputError
from pipeline.registry import Registry

SceneEdit = Callable[[mujoco.MjSpec], None]
ResetHook = Callable[[Any, int], None]  # (the env the suite's tabletop reads, episode seed)
PoolName = Literal["train", "eval"]
POOLS: tuple[str, ...] = ("train", "eval")


class Condition(Protocol):
    """A named, seeded scene condition; values are small frozen dataclasses."""

    name: str

    def draw(self, pool: PoolName, seed: int) -> Any:
        """The value of the episode `seed`, drawn from `pool`; a pure function of its arguments."""
        ...

    def scene_edit(self, value: Any, tabletop: Tabletop) -> SceneEdit | None:
        """The model edit for `value`, applied to the spec before compile (None: no edit)."""
        ...

    def on_reset(self, value: Any, tabletop: Tabletop) -> ResetHook | None:
        """The adjustment made after each reset for `value` (None: nothing to do)."""
        ...


CONDITIONS: Registry[Condition] = Registry("condition")


def check_pool(pool: str) -> None:
    """An unknown pool name is an error listing the allowed ones."""
    if pool not in POOLS:
        raise InputError(f"unknown condition pool {pool!r}; allowed: {list(POOLS)}")


def condition_rng(*words: str | int) -> np.random.Generator:
    """A generator determined by `words` (strings hashed, ints taken as they are)."""
    ints = [zlib.crc32(w.encode()) if isinstance(w, str) else int(w) for w in words]
    return np.random.default_rng(np.random.SeedSequence(ints))


def draw_rng(name: str, pool: PoolName, seed: int) -> np.random.Generator:
    """The generator a condition draws its value from: independent of the task's own RNG."""
    check_pool(pool)
    return condition_rng("condition", name, pool, seed)


def uniform(rng: np.random.Generator, bounds: tuple[float, float], digits: int = 4) -> float:
    """A float drawn uniformly from `bounds`, rounded so that it survives JSON unchanged."""
    return round(float(rng.uniform(*bounds)), digits)


def pick(rng: np.random.Generator, options: tuple[Any, ...]) -> Any:
    """One of `options`, uniformly."""
    return options[int(rng.integers(len(options)))]


def describe(value: Any) -> str:
    """The value as a compact, key-sorted JSON string (for an episodes table)."""
    if not is_dataclass(value) or isinstance(value, type):
        raise TypeError(f"a condition value is a dataclass instance, got {type(value).__name__}")
    return json.dumps(asdict(value), sort_keys=True, separators=(",", ":"))
