"""Read a local LeRobot dataset (v3) into a demo store, through `lerobot.datasets`.

Cameras are the dataset's image and video features, named by the key without its
`observation.images.` prefix; all cameras of one store share one size. The store schema asks for
arrays that a LeRobot recording may lack; they are filled as follows:

    state      `observation.environment_state` if present, else `observation.state` (float64)
    reward     `next.reward` if present, else 0
    success    `next.success` if present, else True on the last frame only (a recorded
               demonstration is taken to end once its task is done)
    seg        not written (the schema allows stores without segmentation)

The episode table's `success` is True (demonstrations); `task` is a slug of the task string,
`instruction` the string itself; seed and attempts are -1 (not recorded), condition 'recorded'.
Shape legend: L episode length, H, W image size, S state, P proprio, A action.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from pipeline import storage
from pipeline.demos.schema import SCHEMA, demo_arrays
from pipeline.demos.writer import StoreWriter
from pipeline.errors import InputError, MissingInputError, UnknownNameError

IMAGE_PREFIX = "observation.images."


def camera_name(key: str) -> str:
    """The camera name of a LeRobot image key ('observation.images.laptop' -> 'laptop')."""
    return key.removeprefix(IMAGE_PREFIX).replace("/", "_")


def read_info(src: Path) -> dict[str, Any]:
    """`meta/info.json` of the dataset at `src`; a folder that is not a v3 dataset is an error."""
    info_path = Path(src) / "meta" / "info.json"
    if not Path(src).is_dir():
        raise MissingInputError(f"{src} does not exist or is not a folder")
    if not info_path.is_file():
        raise InputError(f"{src} is not a LeRobot dataset: it has no meta/info.json")
    try:
        info = json.loads(info_path.read_text())
    except json.JSONDecodeError as error:
        raise InputError(f"{info_path} is not valid JSON: {error}") from None
    version = str(info.get("codebase_version", "?"))
    if not version.startswith("v3"):
        raise InputError(
            f"{src} is a LeRobot dataset of format {version}; only v3 is read "
            f"(convert it with lerobot's convert_dataset_v21_to_v30)"
        )
    return info


def dataset_cameras(info: dict[str, Any]) -> dict[str, str]:
    """Camera name -> feature key of every image or video feature."""
    return {
        camera_name(key): key
        for key, ft in info["features"].items()
        if ft.get("dtype") in ("image", "video")
    }


def slug(text: str) -> str:
    """A task name made from a task string ('Pick the cube.' -> 'pick-the-cube')."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "task"


def ingest_lerobot(
    src: Path,
    out: Path,
    cameras: list[str] | None = None,
    overwrite: bool = False,
    chunk_frames: int = 32,
    shard_frames: int = 512,
) -> Path:
    """Write the LeRobot dataset at `src` as a demo store at `out`; returns `out`.

    Args:
        src: the dataset's local root (holding meta/info.json).
        out: the store path; refused if it exists unless `overwrite`.
        cameras: cameras to keep (see `camera_name`); all by default.
        overwrite: replace an existing store once the new one is complete.
        chunk_frames / shard_frames: time chunking of the store's arrays.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    src = Path(src)
    info = read_info(src)
    have = dataset_cameras(info)
    if not have:
        raise InputError(f"{src} has no image or video features")
    wanted = list(cameras) if cameras else list(have)
    missing = [c for c in wanted if c not in have]
    if missing:
        raise UnknownNameError(f"{src} has no camera(s) {missing}; it has {list(have)}")
    features = info["features"]
    sizes = {c: tuple(_hwc(features[have[c]])[:2]) for c in wanted}
    if len(set(sizes.values())) > 1:
        raise InputError(
            f"cameras {wanted} differ in size {sizes}; a store has one size: pick with --camera"
        )
    for key in ("observation.state", "action"):
        if key not in features:
            raise InputError(f"{src} has no {key!r} feature; it has {sorted(features)}")
    state_key = "observation.environment_state"
    state_key = state_key if state_key in features else "observation.state"
    height, width = next(iter(sizes.values()))
    dims = {key: int(np.prod(features[key]["shape"])) for key in (state_key, "observation.state",
                                                                   "action")}  # fmt: skip
    dataset = LeRobotDataset(src.name, root=src, video_backend="pyav")
    meta = dataset.meta
    texts = [_episode_task(meta.episodes[e]) for e in range(meta.total_episodes)]
    names = list(dict.fromkeys(slug(t) for t in texts))
    arrays = demo_arrays(tuple(wanted), height, width, False, dims[state_key],
                         dims["observation.state"], dims["action"])  # fmt: skip
    request = {
        "suite": "lerobot", "source": str(src.resolve()), "source_info": storage.digest_json(info),
        "cameras": wanted, "tasks": names, "resolution": [height, width], "fps": int(info["fps"]),
        "quality": "recorded", "condition": "recorded", "segmentation": False, "schema": SCHEMA,
    }  # fmt: skip
    writer = StoreWriter(out, SCHEMA, arrays, request, chunk_frames, shard_frames, overwrite)
    done = writer.done()
    counts: dict[str, int] = {}
    for episode, text in enumerate(texts):
        task = slug(text)
        index = counts[task] = counts.get(task, -1) + 1
        if (task, index) in done:
            continue
        row = {
            "task": task, "task_id": names.index(task), "index": index, "instruction": text,
            "seed": -1, "attempts": -1, "success": True,
            "condition": "recorded", "condition_value": str(episode),
        }  # fmt: skip
        data = _episode_arrays(dataset, episode, {c: have[c] for c in wanted}, state_key)
        writer.add_episode(row, data)
    writer.finish(
        {
            "instructions": {slug(t): t for t in texts},
            "producer": {"lerobot": _version("lerobot"), "manirep": _version("manirep")},
            "arrays": [spec.name for spec in arrays],
        }
    )
    return Path(out)


def _episode_arrays(
    dataset: Any, episode: int, keys: dict[str, str], state_key: str
) -> dict[str, np.ndarray]:
    """The store arrays of one episode of `dataset` (camera -> feature key in `keys`)."""
    meta = dataset.meta
    ep = meta.episodes[episode]
    start, stop = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
    table = dataset.hf_dataset.with_format("arrow")[start:stop]
    length = stop - start
    out: dict[str, np.ndarray] = {}
    for camera, key in keys.items():
        if meta.features[key]["dtype"] == "video":
            out[f"frames/{camera}"] = _video_frames(
                dataset, episode, key, _column(table, "timestamp").reshape(length)
            )
        else:
            images = dataset.hf_dataset.with_format("numpy", columns=[key])[start:stop][key]
            out[f"frames/{camera}"] = _to_hwc(np.asarray(images))
    out["state"] = _column(table, state_key).reshape(length, -1).astype(np.float64)
    out["proprio"] = _column(table, "observation.state").reshape(length, -1)
    out["action"] = _column(table, "action").reshape(length, -1)
    names = table.column_names
    out["reward"] = (
        _column(table, "next.reward").reshape(length)
        if "next.reward" in names else np.zeros(length, np.float32)
    )  # fmt: skip
    if "next.success" in names:
        out["success"] = _column(table, "next.success").reshape(length).astype(bool)
    else:
        out["success"] = np.arange(length) == length - 1
    return out


def _video_frames(dataset: Any, episode: int, key: str, timestamps: np.ndarray) -> np.ndarray:
    """(L, H, W, 3) uint8 frames of one episode's video `key`, decoded in one pass."""
    from lerobot.datasets.video_utils import decode_video_frames

    ep = dataset.meta.episodes[episode]
    offset = float(ep[f"videos/{key}/from_timestamp"])
    path = dataset.root / dataset.meta.get_video_file_path(episode, key)
    frames = decode_video_frames(
        path, [offset + float(t) for t in timestamps], dataset.tolerance_s, "pyav",
        return_uint8=True,
    )  # fmt: skip
    return _to_hwc(frames.numpy())


def _column(table: Any, name: str) -> np.ndarray:
    """A numeric column of an arrow table as numpy (L, ...), nested lists flattened per row."""
    import pyarrow as pa

    column = table.column(name).combine_chunks()
    values = column
    while pa.types.is_list(values.type) or pa.types.is_fixed_size_list(values.type):
        values = values.flatten()
    flat = values.to_numpy(zero_copy_only=False)
    return flat.reshape(len(column), -1) if len(column) else flat


def _to_hwc(frames: np.ndarray) -> np.ndarray:
    """(L, H, W, 3) uint8 from (L, 3, H, W) or (L, H, W, 3), uint8 or float in [0, 1]."""
    if frames.ndim == 4 and frames.shape[1] == 3 and frames.shape[-1] != 3:
        frames = frames.transpose(0, 2, 3, 1)
    if frames.dtype != np.uint8:
        frames = (np.clip(frames.astype(np.float32), 0, 1) * 255).round().astype(np.uint8)
    return np.ascontiguousarray(frames)


def _hwc(feature: dict[str, Any]) -> tuple[int, int, int]:
    """(H, W, C) of an image or video feature, whichever order its shape is in."""
    shape = tuple(int(s) for s in feature["shape"])
    names = feature.get("names") or []
    if len(shape) == 3 and (list(names[:1]) == ["channels"] or (shape[0] == 3 and shape[2] != 3)):
        return shape[1], shape[2], shape[0]
    return shape  # type: ignore[return-value]


def _episode_task(episode: dict[str, Any]) -> str:
    tasks = episode.get("tasks")
    if isinstance(tasks, str):
        return tasks
    return str(tasks[0]) if tasks is not None and len(tasks) else ""


def _version(package: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown"
