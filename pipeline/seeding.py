"""Stable seeds: (split, suite, task, index, attempt) always maps to the same 31-bit seed.

Demonstration and evaluation seeds come from different `split` streams, so they are disjoint in
practice; `seed_for` is a pure function, so a run can be resumed or reproduced in any order.
"""

from __future__ import annotations

import zlib

import numpy as np

from pipeline.errors import InputError

SPLITS = ("demo", "eval", "scene")


def seed_for(
    split: str,
    base_seed: int,
    task: str,
    index: int,
    attempt: int = 0,
    policy_seed: int | None = None,
) -> int:
    """The seed of episode `index` (try `attempt`) of `task` in `split`; an evaluation's
    rollouts also name the `policy_seed` they roll out, so each training run gets its own scenes."""
    if split not in SPLITS:
        raise InputError(f"unknown seed split {split!r}; allowed: {list(SPLITS)}")
    words = [zlib.crc32(split.encode()), base_seed, zlib.crc32(task.encode()), index, attempt]
    if policy_seed is not None:
        words.append(policy_seed)
    return int(np.random.SeedSequence(words).generate_state(1)[0] >> 1)
