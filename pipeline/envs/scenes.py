"""Scene factories: the visual condition of each episode, drawn from its seed, and its env.

The render stage and the evaluate stage both build their envs through a `ConditionScene` (or the
suite's own `CleanScene`) kept in an `EnvCache`, so a demonstration and a rollout under the same
condition, pool and seed see the same scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from pipeline.envs.base import SUITES, Env, RenderSettings
from pipeline.envs.conditions import PoolName, build_condition, describe


@dataclass(frozen=True)
class SceneSpec:
    """What an env host builds: a suite's envs under one condition, drawn from one pool, seen
    through `settings`, with episodes from one split ('demo' for demonstrations and their
    replays, 'rollout' for evaluation; a suite with bundled start states keeps them apart)."""

    suite: str
    condition: str
    pool: PoolName
    settings: RenderSettings
    episodes: str = "rollout"


class SceneFactory(Protocol):
    """How the scene of an episode is chosen and built (the visual condition plugs in here)."""

    def draw(self, task: str, seed: int) -> str:
        """The condition value of the episode of `seed`, as JSON text."""
        ...

    def build(self, task: str, value: str) -> Env:
        """An env of `task` whose scene shows `value`."""
        ...


class ConditionScene:
    """Draws one value of `condition` per episode seed from `pool` and builds envs showing it."""

    def __init__(
        self,
        condition: str,
        pool: PoolName,
        settings: RenderSettings,
        suite: str = "metaworld",
        episodes: str = "demo",
    ) -> None:
        self.name = condition
        self.condition = build_condition(condition)
        self.pool = pool
        self.settings = settings
        self.suite = SUITES.get(suite)
        self.episodes = episodes
        self._values: dict[str, Any] = {}

    @classmethod
    def of(cls, spec: SceneSpec) -> ConditionScene:
        """The scene factory a `SceneSpec` describes."""
        return cls(spec.condition, spec.pool, spec.settings, spec.suite, spec.episodes)

    def draw(self, task: str, seed: int) -> str:
        """The episode's value, as JSON text (what the episode tables record)."""
        value = self.condition.draw(self.pool, seed)
        key = describe(value)
        self._values[key] = value
        return key

    def build(self, task: str, value: str) -> Env:
        """An env of `task` under the drawn `value` (a key returned by `draw`)."""
        drawn, tabletop = self._values[value], self.suite.tabletop
        return self.suite.make(task, self.settings,
                               scene_edit=self.condition.scene_edit(drawn, tabletop),
                               on_reset=self.condition.on_reset(drawn, tabletop),
                               episodes=self.episodes)  # fmt: skip


class CleanScene:
    """The suite's own scene, unchanged."""

    def __init__(self, suite_name: str, settings: RenderSettings, episodes: str = "demo") -> None:
        self.suite = SUITES.get(suite_name)
        self.settings = settings
        self.episodes = episodes

    def draw(self, task: str, seed: int) -> str:
        return "{}"

    def build(self, task: str, value: str) -> Env:
        return self.suite.make(task, self.settings, episodes=self.episodes)


class EnvCache:
    """Keeps the last env built and reuses it while task and scene value stay the same."""

    def __init__(self, scenes: SceneFactory) -> None:
        self.scenes = scenes
        self._key: tuple[str, str] | None = None
        self._env: Env | None = None

    def get(self, task: str, value: str) -> Env:
        if self._key != (task, value):
            self.close()
            self._env, self._key = self.scenes.build(task, value), (task, value)
        return self._env

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
        self._env, self._key = None, None
