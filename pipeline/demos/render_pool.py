"""Demonstrations rendered in worker processes, handed back in the order they were asked for.

Each demonstration depends only on its (task, index) and the render section (its seeds come from
`seed_for`), so `workers` processes can each take the next one while the caller writes them to
the store in request order: the store is byte-identical to a one-process run. Workers are spawned
(MuJoCo's GL contexts do not survive a fork) and each keeps its own `EnvCache`.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterator
from functools import partial

from pipeline.config import RenderConfig
from pipeline.envs.scenes import EnvCache, SceneFactory

Job = tuple[str, int, int]
"""(task, task_id, index) of one demonstration."""
Demo = Callable[[EnvCache, str, int, int, RenderConfig], tuple[dict, dict, int]]

_envs: EnvCache | None = None
_demo: Demo | None = None


def _start(scenes: SceneFactory, demo: Demo) -> None:
    global _envs, _demo
    _envs, _demo = EnvCache(scenes), demo


def _render(job: Job, cfg: RenderConfig) -> tuple[dict, dict, int]:
    task, task_id, index = job
    assert _envs is not None and _demo is not None
    return _demo(_envs, task, task_id, index, cfg)


def _entities(task: str, value: str) -> list[str]:
    assert _envs is not None
    return list(_envs.get(task, value).entities)


class RenderPool:
    """`workers` spawned processes that render demonstrations with `demo` on `scenes`' envs."""

    def __init__(self, scenes: SceneFactory, demo: Demo, workers: int) -> None:
        ctx = mp.get_context("spawn")
        self._pool = ctx.Pool(workers, initializer=_start, initargs=(scenes, demo))

    def demos(self, jobs: list[Job], cfg: RenderConfig) -> Iterator[tuple[dict, dict, int]]:
        """(row, arrays, failed tries) of each job, in the order of `jobs`."""
        return self._pool.imap(partial(_render, cfg=cfg), jobs, chunksize=1)

    def entities(self, keys: list[tuple[str, str]]) -> list[list[str]]:
        """The segmentation entities of the env of each (task, scene value)."""
        return self._pool.starmap(_entities, keys)

    def close(self) -> None:
        self._pool.terminate()
        self._pool.join()
