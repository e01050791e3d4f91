"""`id`: the clean scene, the reference every other condition is compared with."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.envs.conditions.base import PoolName, ResetHook, SceneEdit, check_pool
from pipeline.envs.tabletop import Tabletop


@dataclass(frozen=True)
class NoChange:
    """The value of `id`: nothing to change."""


@dataclass(frozen=True)
class IdentityCondition:
    """No change to the scene; both pools hold the single value `NoChange()`."""

    name: str = "id"

    def draw(self, pool: PoolName, seed: int) -> NoChange:
        """Always `NoChange()`."""
        check_pool(pool)
        return NoChange()

    def scene_edit(self, value: NoChange, tabletop: Tabletop) -> SceneEdit | None:
        """No edit: the task's own model is loaded as it is."""
        return None

    def on_reset(self, value: NoChange, tabletop: Tabletop) -> ResetHook | None:
        """Nothing to do after reset."""
        return None


IDENTITY = IdentityCondition()
