"""Zarr v3 helpers shared by every store: appendable arrays, atomic finalisation, fingerprints.

A store is built under a temporary name and renamed into place when complete, so a crash never
leaves something that looks finished. Arrays have one concatenated time axis, fixed-size chunks
along time, the "." chunk-key separator and sharding, so a store stays at a few hundred files.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec, Crc32cCodec, ZstdCodec

from pipeline.errors import InputError, OutputExistsError, StoreError

ATTRS_KEY = "manirep"
CHUNK_KEYS = {"name": "default", "separator": "."}
CHECKSUM = Crc32cCodec()  # after each chunk's bytes; zarr checks it on every read


def compressor(name: str) -> Any:
    """The Zarr codec for `name`: 'zstd' (frames), 'lz4' (features), or 'none'."""
    if name == "zstd":
        return ZstdCodec(level=3)
    if name == "lz4":
        return BloscCodec(cname="lz4", clevel=5, shuffle="shuffle")
    if name == "none":
        return None
    raise InputError(f"unknown compressor {name!r}; allowed: zstd, lz4, none")


def create_time_array(
    group: zarr.Group,
    name: str,
    frame_shape: tuple[int, ...],
    dtype: str,
    chunk_frames: int,
    shard_frames: int,
    codec: str,
) -> zarr.Array:
    """An empty (0, *frame_shape) array that grows along time, chunked and sharded along time."""
    if shard_frames % chunk_frames:
        raise InputError(
            f"shard_frames {shard_frames} must be a multiple of chunk_frames {chunk_frames}"
        )
    codec_obj = compressor(codec)
    return group.create_array(
        name,
        shape=(0, *frame_shape),
        dtype=dtype,
        chunks=(chunk_frames, *frame_shape),
        shards=(shard_frames, *frame_shape),
        # every chunk's bytes end with their crc32c, checked on every read
        compressors=[c for c in (codec_obj, CHECKSUM) if c is not None],
        chunk_key_encoding=CHUNK_KEYS,
        fill_value=0,
    )


def append(array: zarr.Array, values: np.ndarray) -> None:
    """Append `values` (T, *frame_shape) along time."""
    start = array.shape[0]
    array.resize((start + len(values), *array.shape[1:]))
    # chunks of fill values are written too, so that a missing shard file is always damage
    array.with_config({"write_empty_chunks": True})[start:] = values


def truncate(array: zarr.Array, length: int) -> None:
    """Cut `array` back to `length` frames (used when resuming after a crash mid-episode)."""
    if array.shape[0] != length:
        array.resize((length, *array.shape[1:]))


def digest_arrays(arrays: list[np.ndarray]) -> str:
    """A sha256 over the bytes, dtypes and shapes of `arrays`, in order."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def digest_json(obj: Any) -> str:
    """A sha256 of `obj` as canonical JSON."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def code_digest() -> str:
    """A sha256 over every source file of the `pipeline` package (path and bytes): resumable
    state made by other code is not resumed."""
    root = Path(__file__).parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def changed_parts(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """The keys whose values differ between two requests' parts (sorted)."""
    return sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k))


def read_attrs(path: Path, schema: str) -> dict[str, Any]:
    """The store's own attributes, after checking that it is complete and of `schema`."""
    if not (path / "zarr.json").is_file():
        raise StoreError(f"{path} is not a store (no zarr.json); was it produced by manirep?")
    group = zarr.open_group(path, mode="r")
    attrs = dict(group.attrs.get(ATTRS_KEY, {}))
    found = attrs.get("schema")
    if found != schema:
        raise StoreError(f"{path} has schema {found!r}; this version of manirep reads {schema!r}")
    if not attrs.get("complete", False):
        raise StoreError(
            f"{path} is half-written (not marked complete); rerun the stage that makes it"
        )
    return attrs


def read_any_attrs(path: Path) -> dict[str, Any]:
    """The attributes of a complete store of any schema (for tools that read every kind)."""
    if not (Path(path) / "zarr.json").is_file():
        raise StoreError(f"{path} is not a store (no zarr.json); was it produced by manirep?")
    attrs = dict(zarr.open_group(path, mode="r").attrs.get(ATTRS_KEY, {}))
    if not attrs.get("complete", False):
        raise StoreError(f"{path} is half-written or not a manirep store (not marked complete)")
    return attrs


def finalise(partial: Path, final: Path, overwrite: bool) -> None:
    """Move a finished store from its temporary name to `final`, atomically.

    An existing `final` is an error unless `overwrite`; then it is replaced only after the new store
    is complete, so at every moment one whole store is there.
    """
    final.parent.mkdir(parents=True, exist_ok=True)
    if final.exists():
        if not overwrite:
            raise OutputExistsError(
                f"{final} already exists; pass --overwrite to replace it (or move it away first)"
            )
        old = final.with_name(final.name + ".replaced")
        if old.exists():
            shutil.rmtree(old)
        final.rename(old)
        partial.rename(final)
        shutil.rmtree(old)
    else:
        partial.rename(final)


def check_writable(path: Path) -> None:
    """Fail early, before any work, when `path`'s folder cannot be written."""
    parent = path.parent
    probe = parent / f".write-probe-{path.name}"
    try:
        parent.mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise StoreError(f"cannot write to {parent}: {error.strerror or error}") from error


def atomic_write_text(path: Path, text: str) -> None:
    """Write `text` to `path` through a temporary file and a rename (no half-written file)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
