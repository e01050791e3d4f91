"""Scene factories: the visual condition of each episode, drawn from its seed, and its env.

The render stage and the evaluate stage both build their envs through a `ConditionScene`, so a
demonstration and a rollout under the same condition, pool and seed see the same scene.
"""

from __future__ import annotations

from typing import Any

from pipeline.envs.base import Env, RenderSettings
from pipeline.envs.conditions import PoolName, build_condition, describe
from pipeline.envs.metaworld import MetaWorldEnv


class ConditionScene:
    """Draws one value of `condition` per episode seed from `pool` and builds envs showing it."""

    def __init__(self, condition: str, pool: PoolName, settings: RenderSettings) -> None:
        self.name = condition
        self.condition = build_condition(condition)
        self.pool = pool
        self.settings = settings
        self._values: dict[str, Any] = {}

    def draw(self, task: str, seed: int) -> str:
        """The episode's value, as JSON text (what the episode tables record)."""
        value = self.condition.draw(self.pool, seed)
        key = describe(value)
        self._values[key] = value
        return key

    def build(self, task: str, value: str) -> Env:
        """An env of `task` under the drawn `value` (a key returned by `draw`)."""
        drawn = self._values[value]
        return MetaWorldEnv(task, self.settings, scene_edit=self.condition.scene_edit(drawn),
                            on_reset=self.condition.on_reset(drawn))  # fmt: skip
