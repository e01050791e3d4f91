"""Read a finished demo store: attributes checked on open, episodes, arrays, windows.

Shape legend: T frames, E episodes, H history, C chunk, plus the per-frame shapes of the schema.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import zarr

from pipeline import storage
from pipeline.demos.schema import SCHEMA
from pipeline.demos.windows import WindowSampler
from pipeline.errors import UnknownNameError
from pipeline.integrity import CheckedArray, StoreContext, check_shards_present


class DemoStore:
    """A complete demo store. Refuses half-written stores and other schema versions.

    Args:
        path: the store folder.
        expect: attribute values the caller relies on (e.g. {"cameras": [...]}); a mismatch is an
            error that names what differs.
    """

    def __init__(self, path: str | Path, expect: dict[str, Any] | None = None) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise storage.StoreError(f"demo store {self.path} does not exist; run the render stage")
        self.attrs = storage.read_attrs(self.path, SCHEMA)
        self.request = self.attrs["request"]
        for key, want in (expect or {}).items():
            have = self.request.get(key, self.attrs.get(key))
            if have != want:
                raise storage.StoreError(f"{self.path}: {key} is {have!r}, expected {want!r}")
        self._group = zarr.open_group(self.path, mode="r")
        table = pq.read_table(self.path / "episodes.parquet")
        self.episodes: dict[str, np.ndarray] = {
            name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names
        }
        self._context = StoreContext.of(self.path, self.attrs, self.episodes)
        check_shards_present(self._group, self.array_names(), self._context)

    @property
    def fingerprint(self) -> str:
        """Content fingerprint; derived stores record it to say where they came from."""
        return self.attrs["fingerprint"]

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.request["cameras"])

    @property
    def tasks(self) -> tuple[str, ...]:
        return tuple(self.request["tasks"])

    @property
    def suite(self) -> str:
        """The suite the demonstrations come from (stores that predate the key: MetaWorld)."""
        return str(self.request.get("suite", "metaworld"))

    @property
    def n_episodes(self) -> int:
        return len(self.episodes["episode"])

    @property
    def n_frames(self) -> int:
        return int(self.attrs["frames"])

    def array(self, name: str) -> CheckedArray:
        """The (T, ...) array `name` (e.g. 'frames/corner2', 'action'); reads check checksums."""
        try:
            return CheckedArray(self._group[name], name, self._context)
        except KeyError:
            raise UnknownNameError(
                f"{self.path} has no array {name!r}; it has {self.array_names()}"
            ) from None

    def array_names(self) -> list[str]:
        """Names of all per-frame arrays."""
        return list(self.attrs["arrays"])

    def episode_slice(self, episode: int) -> slice:
        """Time-axis slice of episode position `episode`."""
        start = int(self.episodes["start"][episode])
        return slice(start, start + int(self.episodes["length"][episode]))

    def episode(self, episode: int, names: list[str] | None = None) -> dict[str, np.ndarray]:
        """All (or the named) arrays of one episode, each (L, ...)."""
        window = self.episode_slice(episode)
        return {name: self.array(name)[window] for name in names or self.array_names()}

    def episodes_of(self, task: str) -> np.ndarray:
        """Positions of the episodes of `task`."""
        if task not in self.tasks:
            raise UnknownNameError(f"{self.path} has no task {task!r}; it has {list(self.tasks)}")
        return np.flatnonzero(self.episodes["task"] == task)

    def task_ids(self) -> np.ndarray:
        """(T,) task id of every frame, derived from the episode table."""
        return np.repeat(self.episodes["task_id"], self.episodes["length"])

    def windows(
        self, history: int, chunk: int, tasks: list[str] | None = None, episodes: Any = None
    ) -> WindowSampler:
        """A window sampler over all episodes, the episodes of `tasks`, or the given positions."""
        if tasks is not None:
            episodes = np.concatenate([self.episodes_of(t) for t in tasks])
        return WindowSampler(
            self.episodes["start"], self.episodes["length"], history, chunk, episodes
        )
