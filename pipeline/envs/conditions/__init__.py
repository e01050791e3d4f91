"""The visual generalization suite: named, seeded scene conditions with train and eval pools.

    condition = build_condition("distractors-hard")
    value = condition.draw("eval", seed)          # one value per episode, a frozen dataclass
    env, value = make_env("hammer", settings, "lighting", "eval", seed)   # suite="metaworld"
    env.reset(seed)

Conditions: `id`, `distractors-{easy,hard}[-movable]`, `textures`, `lighting`.
"""

from __future__ import annotations

from typing import Any

from pipeline.envs.base import SUITES, Env, RenderSettings
from pipeline.envs.conditions.base import CONDITIONS, POOLS, Condition, PoolName, describe
from pipeline.envs.conditions.distractors import DISTRACTORS, LEVELS
from pipeline.envs.conditions.identity import IDENTITY
from pipeline.envs.conditions.lighting import LIGHTING
from pipeline.envs.conditions.textures import TEXTURES
from pipeline.registry import UnknownNameError

DISTRACTOR_FAMILY = "distractors-"

for _condition in (IDENTITY, *DISTRACTORS, TEXTURES, LIGHTING):
    CONDITIONS.add(_condition.name, _condition)


def _unknown_level(name: str) -> UnknownNameError:
    level = name.removeprefix(DISTRACTOR_FAMILY).removesuffix("-movable")
    return UnknownNameError(
        f"unknown distractor level {level!r} in condition {name!r}; known levels: "
        f"{', '.join(LEVELS)}; known conditions: {', '.join(CONDITIONS.names())}"
    )


def build_condition(name: str) -> Condition:
    """The condition registered as `name`; an unknown name or level lists the known ones."""
    if name not in CONDITIONS and name.startswith(DISTRACTOR_FAMILY):
        raise _unknown_level(name)
    return CONDITIONS.get(name)


def make_env(
    task: str,
    settings: RenderSettings,
    condition_name: str,
    pool: PoolName,
    seed: int,
    suite: str = "metaworld",
    episodes: str = "demo",
) -> tuple[Env, Any]:
    """Draw the value of episode `seed` from `pool` and build the suite's task env under it.

    Reset the returned env with the same `seed` to get the episode the value was drawn for.
    """
    condition = build_condition(condition_name)
    value = condition.draw(pool, seed)
    tabletop = SUITES.get(suite).tabletop
    env = SUITES.get(suite).make(task, settings, scene_edit=condition.scene_edit(value, tabletop),
                                 on_reset=condition.on_reset(value, tabletop),
                                 episodes=episodes)  # fmt: skip
    return env, value


__all__ = [
    "CONDITIONS",
    "POOLS",
    "Condition",
    "PoolName",
    "build_condition",
    "describe",
    "make_env",
]
