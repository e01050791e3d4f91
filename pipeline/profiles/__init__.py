"""Packaged parameter profiles: `tiny` (every stage for real in minutes), `libero` (the default
comparison on LIBERO-90), `so100` (ACT beside BAKU on the simulated SO-100 bench), `paper` (the
study's protocol, for machines with GPUs and hub access), `pretraining-data` (its slot
pretraining-data ablation) and `three-suites` (the default plus a LIBERO-90 and an SO-100 slice).
The repository's params.yaml is the default."""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import InputError

PROFILES_DIR = Path(__file__).parent


def profile_names() -> tuple[str, ...]:
    """Names of the packaged profiles."""
    return tuple(sorted(p.stem for p in PROFILES_DIR.glob("*.yaml")))


def profile_path(name: str) -> Path:
    """The YAML file of profile `name`; an unknown name lists the known ones."""
    path = PROFILES_DIR / f"{name}.yaml"
    if not path.is_file():
        raise InputError(f"unknown profile {name!r}; known: {', '.join(profile_names())}")
    return path
