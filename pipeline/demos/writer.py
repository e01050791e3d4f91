"""A demo store writer that is atomic and resumable.

The store is built at a hidden temporary path beside its final place, named after a digest of
what was asked for; each finished episode is appended and recorded in `episodes.parquet`. A run
that was interrupted finds the temporary store of the same request, cuts arrays back to the last
recorded episode, and goes on. `finish()` marks it complete and renames it into place.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import zarr

from pipeline import storage
from pipeline.demos.schema import EPISODE_COLUMNS, ArraySpec
from pipeline.errors import InputError, OutputExistsError


def partial_path(final: Path, request: dict[str, Any]) -> Path:
    """The temporary path of the store that `request` describes."""
    return final.parent / f".{final.name}.partial-{storage.digest_json(request)[:12]}"


def write_table(path: Path, rows: list[dict[str, Any]], schema: pa.Schema) -> None:
    """Write `rows` as parquet atomically (temporary file, then rename)."""
    table = pa.Table.from_pylist(rows, schema=schema)
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)


class StoreWriter:
    """Appends whole episodes to a store; resumes a matching unfinished one.

    Args:
        final: where the finished store will be.
        schema: the store's schema id, e.g. "manirep.demos/1".
        arrays: the per-frame arrays every episode provides.
        request: everything that determines the content (written into the attributes).
        chunk_frames / shard_frames: time chunking of every array.
        overwrite: replace an existing finished store at `final`.
    """

    def __init__(
        self,
        final: Path,
        schema: str,
        arrays: tuple[ArraySpec, ...],
        request: dict[str, Any],
        chunk_frames: int,
        shard_frames: int,
        overwrite: bool = False,
        episode_schema: pa.Schema = EPISODE_COLUMNS,
    ) -> None:
        self.final = Path(final)
        if self.final.exists() and not overwrite:
            raise OutputExistsError(
                f"{self.final} already exists; pass --overwrite to replace it (or move it away)"
            )
        storage.check_writable(self.final)
        self.overwrite = overwrite
        self.specs = arrays
        self.episode_schema = episode_schema
        self.path = partial_path(self.final, request)
        self.rows: list[dict[str, Any]] = []
        if (self.path / "zarr.json").is_file():
            self._resume()
        else:
            self._create(schema, request, chunk_frames, shard_frames)

    def _create(self, schema: str, request: dict, chunk_frames: int, shard_frames: int) -> None:
        if self.path.exists():
            shutil.rmtree(self.path)
        group = zarr.open_group(self.path, mode="w", zarr_format=3)
        for spec in self.specs:
            storage.create_time_array(
                group,
                spec.name,
                spec.frame_shape,
                spec.dtype,
                chunk_frames,
                shard_frames,
                spec.codec,
            )
        group.attrs[storage.ATTRS_KEY] = {"schema": schema, "complete": False, "request": request}
        self.group = group

    def _resume(self) -> None:
        self.group = zarr.open_group(self.path, mode="r+")
        table_path = self.path / "episodes.parquet"
        if table_path.is_file():
            self.rows = pq.read_table(table_path).to_pylist()
        length = self.frames
        for spec in self.specs:
            storage.truncate(self.group[spec.name], length)

    @property
    def frames(self) -> int:
        """Frames recorded so far (all finished episodes)."""
        return sum(row["length"] for row in self.rows)

    def done(self) -> set[tuple[str, int]]:
        """(task, index) of every episode already recorded."""
        return {(row["task"], row["index"]) for row in self.rows}

    def add_episode(self, row: dict[str, Any], arrays: dict[str, np.ndarray]) -> str:
        """Append one episode's arrays (each (L, *frame_shape)); returns its content digest."""
        missing = sorted({s.name for s in self.specs} - set(arrays))
        if missing:
            raise InputError(f"episode is missing arrays {missing}")
        length = len(arrays[self.specs[0].name])
        ordered = []
        for spec in self.specs:
            values = np.asarray(arrays[spec.name], dtype=spec.dtype)
            if values.shape != (length, *spec.frame_shape):
                raise InputError(
                    f"array {spec.name}: shape {values.shape}, "
                    f"expected {(length, *spec.frame_shape)}"
                )
            ordered.append(values)
        start = self.frames
        for spec, values in zip(self.specs, ordered, strict=True):
            storage.append(self.group[spec.name], values)
        digest = storage.digest_arrays(ordered)
        full = {
            **row,
            "episode": len(self.rows),
            "start": start,
            "length": length,
            "digest": digest,
        }
        self.rows.append(full)
        write_table(self.path / "episodes.parquet", self.rows, self.episode_schema)
        return digest

    def finish(self, extra_attrs: dict[str, Any]) -> Path:
        """Mark the store complete with its fingerprint and move it into place."""
        attrs = dict(self.group.attrs[storage.ATTRS_KEY])
        attrs.update(extra_attrs)
        attrs["fingerprint"] = storage.digest_json(
            {"request": attrs["request"], "episodes": [r["digest"] for r in self.rows]}
        )
        attrs["complete"] = True
        attrs["frames"] = self.frames
        attrs["episodes"] = len(self.rows)
        self.group.attrs[storage.ATTRS_KEY] = attrs
        storage.finalise(self.path, self.final, self.overwrite)
        return self.final
