"""Read a finished feature store, checking that it is what the reader expects.

Shape legend: T frames, N tokens per view, D dim, V views.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import zarr

from pipeline import storage
from pipeline.demos.windows import WindowSampler
from pipeline.errors import UnknownNameError
from pipeline.features.schema import SCHEMA
from pipeline.integrity import CheckedArray, StoreContext, check_shards_present

ENCODER_KEYS = ("name", "kind", "token_shape", "weights_sha256")


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple | list) else value


class FeatureStore:
    """A complete feature store.

    Args:
        path: the store folder.
        expect_encoder: encoder attributes the caller relies on (name, kind, token_shape,
            weights_sha256); a mismatch is an error that says which differs and how.
        expect_source: the fingerprint of the demo store it must have been computed from.
    """

    def __init__(
        self,
        path: str | Path,
        expect_encoder: dict[str, Any] | None = None,
        expect_source: str | None = None,
    ) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise storage.StoreError(
                f"feature store {self.path} does not exist; run the encode stage"
            )
        self.attrs = storage.read_attrs(self.path, SCHEMA)
        self.encoder: dict[str, Any] = self.attrs["request"]["encoder"]
        for key, want in (expect_encoder or {}).items():
            have = self.encoder.get(key)
            if _plain(have) != _plain(want):
                raise storage.StoreError(
                    f"{self.path} was made by encoder {key}={have!r}, but {want!r} is expected"
                )
        if expect_source is not None and self.source != expect_source:
            raise storage.StoreError(
                f"{self.path} was computed from demo store {self.source[:12]}, "
                f"not from the expected {expect_source[:12]}; re-run the encode stage"
            )
        self._group = zarr.open_group(self.path, mode="r")
        table = pq.read_table(self.path / "episodes.parquet")
        self.episodes = {
            n: table.column(n).to_numpy(zero_copy_only=False) for n in table.column_names
        }
        self._context = StoreContext.of(self.path, self.attrs, self.episodes)
        check_shards_present(self._group, list(self.attrs["arrays"]), self._context)

    @property
    def source(self) -> str:
        """Fingerprint of the demo store the features were computed from."""
        return self.attrs["request"]["source"]

    @property
    def fingerprint(self) -> str:
        """Content fingerprint of the feature store (its request and every episode's digest)."""
        return self.attrs["fingerprint"]

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.attrs["request"]["cameras"])

    @property
    def kind(self) -> str:
        return self.encoder["kind"]

    @property
    def token_shape(self) -> tuple[int, int]:
        return tuple(self.encoder["token_shape"])  # type: ignore[return-value]

    @property
    def n_frames(self) -> int:
        return int(self.attrs["frames"])

    def tokens(self, camera: str) -> CheckedArray:
        """The (T, N, D) float16 tokens of `camera`; reads check checksums."""
        if camera not in self.cameras:
            raise UnknownNameError(
                f"{self.path} has no camera {camera!r}; it has {list(self.cameras)}"
            )
        name = f"tokens/{camera}"
        return CheckedArray(self._group[name], name, self._context)

    def load(self) -> np.ndarray:
        """All views in RAM: (T, V, N, D) float16."""
        return np.stack([self.tokens(c)[:] for c in self.cameras], axis=1)

    def windows(self, history: int, chunk: int, episodes: Any = None) -> WindowSampler:
        """Windows over the store's episodes (see `WindowSampler`)."""
        return WindowSampler(
            self.episodes["start"], self.episodes["length"], history, chunk, episodes
        )
