"""The feature store's layout.

Shape legend: T frames (the demo store's time axis), N tokens per view, D token dim,
K slots, h, w mask grid.

    <store>/zarr.json            attributes under "manirep": schema, encoder, source, request
    <store>/tokens/<camera>      float16 (T, N, D): global (T, 1, D) | dense (T, N, D)
                                 | slots (T, K, D)
    <store>/masks/<camera>       float16 (T, K, h, w), slot encoders only
    <store>/episodes.parquet     the demo store's episode table, as it was
"""

from __future__ import annotations

from pipeline.demos.schema import ArraySpec

SCHEMA = "manirep.features/2"  # /2: every chunk carries a crc32c


def feature_arrays(
    cameras: tuple[str, ...], token_shape: tuple[int, int], mask_shape: tuple[int, int, int] | None
) -> tuple[ArraySpec, ...]:
    """Token (and mask) arrays of a feature store; features are float16, lz4 (they barely
    compress)."""
    specs = [ArraySpec(f"tokens/{c}", token_shape, "float16", "lz4") for c in cameras]
    if mask_shape is not None:
        specs += [ArraySpec(f"masks/{c}", mask_shape, "float16", "lz4") for c in cameras]
    return tuple(specs)
