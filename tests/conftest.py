"""Shared fixtures: tiny render settings and a tiny demo store rendered once per session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def tiny_render_cfg():
    from pipeline.config import RenderConfig

    return RenderConfig(
        tasks=("button-press", "drawer-open"),
        demos_per_task=2,
        cameras=("corner2", "gripperPOV"),
        resolution=(48, 64),
        chunk_frames=16,
        shard_frames=64,
    )


@pytest.fixture(scope="session")
def tiny_store(tmp_path_factory, tiny_render_cfg) -> Path:
    from pipeline.demos.render import render_demos

    out = tmp_path_factory.mktemp("demos") / "metaworld"
    render_demos("metaworld", tiny_render_cfg, out, progress=False)
    return out
