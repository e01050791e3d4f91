"""LIBERO-90's tasks by their BDDL names, short aliases, cameras and bundled init states.

A task is named by its BDDL file (`KITCHEN_SCENE3_turn_on_the_stove`) or by its alias, the scene
shortened and the rest in kebab case (`k3-turn-on-the-stove`; `l2-...` for LIVING_ROOM_SCENE2,
`s1-...` for STUDY_SCENE1). Init states: the benchmark ships 100 per task (`<task>.init.npz`) and
evaluates on 50 of them (`<task>.pruned_init.npz`); rollouts start from those 50 and
demonstrations from the other 50, so the two never share a start.
Shape legend: N init states, D = 1 + nq + nv flattened sim state.
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path
from typing import Literal

import numpy as np

from pipeline.errors import InputError

CAMERAS: tuple[str, ...] = ("agentview", "robot0_eye_in_hand")
BENCHMARK = "libero_90"
EpisodeSplit = Literal["demo", "rollout"]
SPLITS: tuple[str, ...] = ("demo", "rollout")
_SCENE = re.compile(r"^(KITCHEN|LIVING_ROOM|STUDY)_SCENE(\d+)_(.+)$")
_PREFIX = {"KITCHEN": "k", "LIVING_ROOM": "l", "STUDY": "s"}


def libero_path(key: str) -> Path:
    """A folder of the installed LIBERO package ('bddl_files', 'init_states', 'assets')."""
    from libero.libero import get_libero_path

    return Path(get_libero_path(key))


@cache
def libero_tasks() -> tuple[str, ...]:
    """The 90 LIBERO-90 task names (BDDL file stems), sorted."""
    folder = libero_path("bddl_files") / BENCHMARK
    return tuple(sorted(p.stem for p in folder.glob("*.bddl")))


def alias(task: str) -> str:
    """'KITCHEN_SCENE3_turn_on_the_stove' -> 'k3-turn-on-the-stove'."""
    match = _SCENE.match(task)
    if match is None:
        raise InputError(f"{task!r} is not a LIBERO-90 task name (SCENE_n_words)")
    scene, number, words = match.groups()
    return f"{_PREFIX[scene]}{number}-{words.replace('_', '-')}"


@cache
def _by_alias() -> dict[str, str]:
    return {alias(task): task for task in libero_tasks()}


def canonical_task(name: str) -> str:
    """The BDDL name of `name` (a BDDL name or an alias); unknown names are kept as they are."""
    return _by_alias().get(name, name)


def bddl_file(task: str) -> Path:
    """The task's BDDL file."""
    return libero_path("bddl_files") / BENCHMARK / f"{task}.bddl"


def scene_of(task: str) -> str:
    """'KITCHEN_SCENE3_turn_on_the_stove' -> 'KITCHEN_SCENE3'."""
    match = _SCENE.match(task)
    if match is None:
        raise InputError(f"{task!r} is not a LIBERO-90 task name")
    return f"{match.group(1)}_SCENE{match.group(2)}"


@cache
def init_states(task: str, split: EpisodeSplit) -> np.ndarray:
    """(N, D) the task's bundled start states of `split` ('rollout': the benchmark's 50,
    'demo': the other 50)."""
    if split not in SPLITS:
        raise InputError(f"unknown episode split {split!r}; allowed: {list(SPLITS)}")
    folder = libero_path("init_states") / BENCHMARK
    evaluated = np.load(folder / f"{task}.pruned_init.npz", allow_pickle=False)["states"]
    if split == "rollout":
        return evaluated
    every = np.load(folder / f"{task}.init.npz", allow_pickle=False)["states"]
    used = np.array([np.any(np.all(np.isclose(row, evaluated), axis=1)) for row in every])
    return every[~used]
