"""Write a demo store as a LeRobotDataset (v3), through `lerobot.datasets`.

Every camera becomes `observation.images.<camera>` (PNG images, or videos with `use_videos`),
the store's proprio `observation.state`, its sim state `observation.environment_state`, reward and
success `next.reward` / `next.success`, the episode's instruction its task string. A feature
store's tokens can ride along as `observation.features.<camera>`, float32 (N, D) per frame.
Shape legend: T frames, L episode length, H, W image size, S state, P proprio, A action,
N tokens per view, D token dim.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.demos.reader import DemoStore
from pipeline.envs.base import SUITES
from pipeline.errors import InputError, OutputExistsError
from pipeline.storage import atomic_write_text

IMAGE_PREFIX = "observation.images."
FEATURE_PREFIX = "observation.features."
SIDECAR = "meta/manirep.json"
"""Beside LeRobot's meta files: where the dataset came from and which encoder made its tokens."""


def lerobot_features(
    store: DemoStore, use_videos: bool, token_shapes: dict[str, tuple[int, int]]
) -> dict[str, dict[str, Any]]:
    """The LeRobot feature spec of `store` (plus token columns of the given shapes)."""
    height, width = store.array(f"frames/{store.cameras[0]}").shape[1:3]
    kind = "video" if use_videos else "image"
    features: dict[str, dict[str, Any]] = {
        f"{IMAGE_PREFIX}{camera}": {
            "dtype": kind, "shape": (height, width, 3), "names": ["height", "width", "channels"],
        }
        for camera in store.cameras
    }  # fmt: skip
    for key, name in (
        ("observation.state", "proprio"),
        ("observation.environment_state", "state"),
        ("action", "action"),
    ):
        array = store.array(name)
        features[key] = {"dtype": str(array.dtype), "shape": tuple(array.shape[1:]), "names": None}
    features["next.reward"] = {"dtype": "float32", "shape": (1,), "names": None}
    features["next.success"] = {"dtype": "bool", "shape": (1,), "names": None}
    for camera, shape in token_shapes.items():
        features[f"{FEATURE_PREFIX}{camera}"] = {
            "dtype": "float32", "shape": tuple(shape), "names": ["tokens", "dim"],
        }  # fmt: skip
    return features


def store_fps(demos: DemoStore) -> int:
    """The control rate a demo store was recorded at: its own `fps`, else its suite's."""
    if demos.request.get("fps"):
        return int(demos.request["fps"])
    suite = str(demos.request.get("suite"))
    if suite in SUITES.names() and SUITES.get(suite).fps:
        return SUITES.get(suite).fps
    raise InputError(f"{demos.path} records no control rate and its suite {suite!r} has none; "
                     "pass --fps")  # fmt: skip


def export_lerobot(
    store: Path,
    out: Path,
    use_videos: bool = False,
    features: Path | None = None,
    fps: int | None = None,
    overwrite: bool = False,
) -> Path:
    """Write the demo store at `store` as a LeRobotDataset at `out`; returns `out`.

    Args:
        store: a finished demo store.
        out: the dataset root; refused if it exists unless `overwrite`.
        use_videos: store cameras as MP4 videos (lossy) instead of PNG images (exact).
        features: a feature store computed from `store`; its tokens become extra columns.
        fps: frames per second in place of the store's own control rate (its `fps`, or for
            a store that does not record it, its suite's).
        overwrite: replace an existing `out` once the new dataset is complete.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = Path(out)
    if out.exists() and not overwrite:
        raise OutputExistsError(f"{out} already exists; pass --overwrite to replace it")
    demos = DemoStore(store)
    tokens = _feature_store(features, demos)
    shapes = {camera: tuple(array.shape[1:]) for camera, array in tokens.items()}
    spec = lerobot_features(demos, use_videos, shapes)
    fps = fps or store_fps(demos)
    if fps <= 0:
        raise InputError(f"fps must be positive, got {fps}")
    instructions = demos.attrs.get("instructions", {})
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    root = scratch / out.name
    try:
        dataset = LeRobotDataset.create(
            repo_id=f"manirep/{out.name}", fps=fps, features=spec, root=root,
            robot_type=demos.request.get("suite"), use_videos=use_videos, video_backend="pyav",
        )  # fmt: skip
        for episode in range(demos.n_episodes):
            arrays = demos.episode(episode)
            window = demos.episode_slice(episode)
            task = demos.episodes["task"][episode]
            text = instructions.get(task) or demos.episodes["instruction"][episode] or task
            for t in range(window.stop - window.start):
                frame = _frame(demos, arrays, t, text)
                for camera, array in tokens.items():
                    frame[f"{FEATURE_PREFIX}{camera}"] = array[window.start + t].astype(np.float32)
                dataset.add_frame(frame)
            dataset.save_episode(parallel_encoding=False)  # no fork from a threaded process
        dataset.finalize()
        atomic_write_text(root / SIDECAR, json.dumps(provenance(demos, features, fps), indent=2))
        if out.exists():
            shutil.rmtree(out)
        root.rename(out)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return out


def _frame(demos: DemoStore, arrays: dict[str, np.ndarray], t: int, task: str) -> dict[str, Any]:
    """Frame `t` of one episode's arrays, keyed as LeRobot features."""
    frame: dict[str, Any] = {
        f"{IMAGE_PREFIX}{camera}": arrays[f"frames/{camera}"][t] for camera in demos.cameras
    }
    frame["observation.state"] = arrays["proprio"][t]
    frame["observation.environment_state"] = arrays["state"][t]
    frame["action"] = arrays["action"][t]
    frame["next.reward"] = np.asarray([arrays["reward"][t]], dtype=np.float32)
    frame["next.success"] = np.asarray([arrays["success"][t]], dtype=bool)
    frame["task"] = task
    return frame


def provenance(demos: DemoStore, features: Path | None, fps: int) -> dict[str, Any]:
    """What `SIDECAR` says: the demo store's fingerprint and control rate, and the encoder of
    the token columns (name, options, weights digest, fingerprint), where there are any."""
    found: dict[str, Any] = {"demos": demos.fingerprint, "fps": fps}
    if features is not None:
        from pipeline.features.reader import FeatureStore

        encoder = FeatureStore(features).encoder
        found["encoder"] = {k: encoder.get(k) for k in
                            ("name", "options", "weights_sha256", "fingerprint")}  # fmt: skip
    return found


def _feature_store(path: Path | None, demos: DemoStore) -> dict[str, np.ndarray]:
    """(T, N, D) tokens per camera of the feature store at `path`, checked against `demos`."""
    if path is None:
        return {}
    from pipeline.features.reader import FeatureStore

    store = FeatureStore(path, expect_source=demos.fingerprint)
    return {camera: np.asarray(store.tokens(camera)[:]) for camera in store.cameras}
