"""Checksums on every stored chunk, checked on every read, and whole-store verification.

Zarr stores carry a crc32c after each chunk's compressed bytes (`storage.CHECKSUM`) and zarr's shard
index carries its own; a read whose bytes do not match raises here as one `StoreIntegrityError` that
names the store, the array, the frames and episodes it covers and the command that rebuilds it. A
shard file that is missing would read back as zeros, so readers also check on open that every shard
is there. The slot feature cache (`.npy`) keeps a crc32 per block in a sidecar `.crc.json`.

Shape legend: T frames (the store's time axis).
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import zarr

from pipeline.errors import StoreIntegrityError
from pipeline.storage import ATTRS_KEY

# What zarr says when stored bytes do not match (a flipped bit, or a shard cut short).
DAMAGE_MESSAGES = ("checksum do not match", "shard is too short", "truncated or corrupt")
MISSING = "is missing the shard file of"
NPY_BLOCK_BYTES = 1 << 22  # 4 MiB per crc32 block of a cache file


def is_damage(error: BaseException) -> bool:
    """Whether `error` is zarr's report of bytes that do not match their checksum."""
    return isinstance(error, ValueError) and any(m in str(error) for m in DAMAGE_MESSAGES)


def rebuild_command(path: Path, attrs: dict[str, Any]) -> str:
    """The command that rebuilds the store at `path`, from what its attributes say made it."""
    request = attrs.get("request", {})
    if "encoder" in request:
        name = request["encoder"]["name"]
        return (
            f"manirep encode --encoder {name} --out {path} --overwrite (or dvc repro -f its stage)"
        )
    suite = request.get("suite", "<suite>")
    return (
        f"manirep render --suite {suite} --out {path} --overwrite (or dvc repro -f render@{suite})"
    )


def episodes_in(starts: np.ndarray, lengths: np.ndarray, frames: range) -> list[int]:
    """Positions of the episodes whose frames overlap `frames`."""
    ends = starts + lengths
    return np.flatnonzero((starts < frames.stop) & (ends > frames.start)).tolist()


@dataclass
class StoreContext:
    """What a damage message says about a store: its path, what made it, its episode table."""

    path: Path
    attrs: dict[str, Any]
    starts: np.ndarray
    lengths: np.ndarray
    tasks: np.ndarray

    @classmethod
    def of(cls, path: Path, attrs: dict[str, Any], episodes: dict[str, np.ndarray]) -> StoreContext:
        """The context of a store whose episode table is already read."""
        return cls(path, attrs, episodes["start"], episodes["length"], episodes["task"])

    @classmethod
    def open(cls, path: Path, attrs: dict[str, Any]) -> StoreContext:
        """The context of a store, reading its episode table."""
        table = pq.read_table(path / "episodes.parquet", columns=["start", "length", "task"])
        columns = {n: table.column(n).to_numpy(zero_copy_only=False) for n in table.column_names}
        return cls.of(path, attrs, columns)

    def describe(self, array: str, frames: range, problem: str = "is damaged in") -> str:
        """'<store>: array <name> is damaged in frames a-b (episodes, tasks); rebuild: <cmd>'."""
        picks = episodes_in(self.starts, self.lengths, frames)
        tasks = sorted({str(self.tasks[i]) for i in picks})
        return (
            f"{self.path}: array {array!r} {problem} frames {frames.start}-{frames.stop - 1} "
            f"(episodes {picks} of tasks {tasks}); rebuild it with: "
            f"{rebuild_command(self.path, self.attrs)}"
        )


class CheckedArray:
    """A (T, ...) Zarr array whose reads turn a checksum mismatch into a `StoreIntegrityError`."""

    def __init__(self, array: zarr.Array, name: str, context: StoreContext) -> None:
        self._array = array
        self._name = name
        self._context = context

    def __getitem__(self, index: Any) -> np.ndarray:
        try:
            return self._array[index]
        except ValueError as error:
            if not is_damage(error):
                raise
            frames = _time_range(index, self._array.shape[0])
            raise StoreIntegrityError(self._context.describe(self._name, frames)) from error

    def __len__(self) -> int:
        return self._array.shape[0]

    def __getattr__(self, name: str) -> Any:
        return getattr(self._array, name)


def _time_range(index: Any, length: int) -> range:
    """The frames along time that `index` reads (the whole axis when it cannot tell)."""
    first = index[0] if isinstance(index, tuple) else index
    if isinstance(first, slice):
        return range(*first.indices(length))
    if isinstance(first, int | np.integer):
        return range(int(first), int(first) + 1)
    picks = np.asarray(first).ravel()
    return range(int(picks.min()), int(picks.max()) + 1) if picks.size else range(0)


def shard_files(array: zarr.Array) -> list[tuple[range, str]]:
    """(frames, key) of every shard file a (T, ...) array of its shape must have."""
    step = (array.shards or array.chunks)[0]
    tail = ".0" * (array.ndim - 1)
    return [(range(s, min(s + step, array.shape[0])), f"c.{s // step}{tail}")
            for s in range(0, array.shape[0], step)]  # fmt: skip


def missing_shards(group: zarr.Group, path: Path, names: list[str]) -> list[tuple[str, range]]:
    """(array, frames) of every shard file that an array of its shape must have and lacks."""
    return [(name, frames) for name in names for frames, key in shard_files(group[name])
            if not (path / name / key).is_file()]  # fmt: skip


def check_shards_present(group: zarr.Group, names: list[str], context: StoreContext) -> None:
    """Fail on open when a shard file of any array is missing (it would read back as zeros)."""
    missing = missing_shards(group, context.path, names)
    if missing:
        name, frames = missing[0]
        raise StoreIntegrityError(context.describe(name, frames, MISSING))


@dataclass
class VerifyReport:
    """What `verify_store` found: arrays and chunks checked, and each damage message."""

    path: Path
    arrays: int = 0
    chunks: int = 0
    damaged: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.damaged


def verify_store(path: str | Path, progress: bool = False) -> VerifyReport:
    """Read every chunk of every array of a store and check its checksum and its shard files."""
    from tqdm.auto import tqdm

    path = Path(path)
    group = zarr.open_group(path, mode="r")
    attrs = dict(group.attrs.get(ATTRS_KEY, {}))
    context = StoreContext.open(path, attrs)
    report = VerifyReport(path)
    names = list(attrs.get("arrays", []))
    missing = missing_shards(group, path, names)
    for name in tqdm(names, desc=f"verify {path.name}", disable=not progress):
        array = group[name]
        report.arrays += 1
        lost = [frames for lost_name, frames in missing if lost_name == name]
        report.damaged += [context.describe(name, frames, MISSING) for frames in lost]
        bad: list[range] = []
        for frames, _ in shard_files(array):
            if frames in lost:
                continue
            for start in range(frames.start, frames.stop, array.chunks[0]):
                chunk = range(start, min(start + array.chunks[0], frames.stop))
                report.chunks += 1
                if not _chunk_reads(array, chunk):
                    bad.append(chunk)
        report.damaged += [context.describe(name, frames) for frames in _merged(bad)]
    return report


def _chunk_reads(array: zarr.Array, chunk: range) -> bool:
    """Whether the frames of one chunk read back with matching checksums."""
    try:
        array[chunk.start : chunk.stop]
    except ValueError as error:
        if not is_damage(error):
            raise
        return False
    return True


def _merged(ranges: list[range]) -> list[range]:
    """Adjacent frame ranges joined into one."""
    out: list[range] = []
    for r in ranges:
        if out and out[-1].stop == r.start:
            out[-1] = range(out[-1].start, r.stop)
        else:
            out.append(r)
    return out


def npy_sidecar(npy: Path) -> Path:
    """The checksum file of a cache file: `<npy>.crc.json`."""
    return npy.with_name(npy.name + ".crc.json")


def has_checksums(npy: Path) -> bool:
    """Whether a cache file has its checksum file (caches from before checksums have none)."""
    return npy_sidecar(npy).is_file()


def write_npy_checksums(written: Path, npy: Path) -> Path:
    """Write `<npy>.crc.json`: a crc32 of every 4 MiB block of `written` (to be renamed `npy`)."""
    sidecar = npy_sidecar(npy)
    tmp = sidecar.with_name(sidecar.name + ".tmp")
    tmp.write_text(json.dumps({"block_bytes": NPY_BLOCK_BYTES, "crc32": _npy_crcs(written)}))
    tmp.replace(sidecar)
    return sidecar


def load_checked_npy(npy: Path, rebuild: str) -> np.ndarray:
    """`np.load(npy, mmap_mode="r")` after checking every block against `<npy>.crc.json`."""
    sidecar = npy_sidecar(npy)
    if not sidecar.is_file():
        raise StoreIntegrityError(f"{npy} has no checksum file {sidecar.name}; {rebuild}")
    want = json.loads(sidecar.read_text())["crc32"]
    have = _npy_crcs(npy)
    bad = [i for i, (a, b) in enumerate(zip(want, have, strict=False)) if a != b]
    if bad or len(want) != len(have):
        where = f"blocks {bad[:5]} of {len(want)}" if bad else "its length"
        raise StoreIntegrityError(
            f"{npy} is damaged ({where} differ from its checksums); {rebuild}"
        )
    return np.load(npy, mmap_mode="r")


def _npy_crcs(npy: Path) -> list[int]:
    crcs = []
    with open(npy, "rb") as f:
        while block := f.read(NPY_BLOCK_BYTES):
            crcs.append(zlib.crc32(block))
    return crcs
