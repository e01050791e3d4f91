"""Robot-video sources, the feature cache and the clip sampler."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.slots.data import (
    ClipSampler,
    DemoSource,
    FeatureCache,
    build_backbone,
    split_episodes,
    written_atomically,
)


@pytest.fixture(scope="module")
def backbone():
    return build_backbone("efficientnet_lite0", 16, 64, random_init=True)


def test_demo_source_and_cache_is_built_once(tiny_store, backbone, tmp_path):
    source = DemoSource(tiny_store, "corner2")
    assert source.has_seg and source.lengths.sum() == source.store.n_frames
    cache = FeatureCache.build([source], backbone, tmp_path, batch=16, progress=False)
    assert cache.features.shape == (source.store.n_frames, 16, 112)
    expected = backbone(source.frames(slice(3, 5))).numpy().astype(np.float16)
    # batched (16) against 2 frames: equal up to the order of float sums, then float16 rounding
    np.testing.assert_allclose(
        cache.features[3:5].astype(np.float32), expected.astype(np.float32), rtol=1e-2, atol=1e-2
    )
    again = FeatureCache.build([source], backbone, tmp_path, progress=False)
    assert again.meta == cache.meta and len(list(tmp_path.glob("*.npy"))) == 1
    other = DemoSource(tiny_store, "gripperPOV")
    assert FeatureCache.key([other], backbone) != FeatureCache.key([source], backbone)


def test_clip_sampler_stays_inside_episodes_and_follows_weights(tiny_store, backbone, tmp_path):
    a, b = DemoSource(tiny_store, "corner2"), DemoSource(tiny_store, "gripperPOV")
    cache = FeatureCache.build([a, b], backbone, tmp_path, progress=False)
    eps = [np.arange(len(a.starts))] * 2
    sampler = ClipSampler(cache, [a, b], eps, [3.0, 1.0], clip_len=3, step=2, seed=0)
    rows = sampler.rows(400)
    assert (np.diff(rows, axis=1) == 2).all()
    n = int(a.lengths.sum())
    from_a = rows[:, 0] < n
    assert 0.65 < from_a.mean() < 0.85  # weight 3:1
    episode_of = np.searchsorted(np.concatenate([a.starts, n + b.starts]), rows, side="right")
    assert (episode_of == episode_of[:, :1]).all()  # a clip never crosses an episode boundary
    assert sampler.sample(4).shape == (4, 3, 16, 112)


def test_crop_views_are_cached_per_episode_and_sampled(tiny_store, backbone, tmp_path):
    from pipeline.slots.augment import CropViews, crop

    source = DemoSource(tiny_store, "corner2")
    crops = CropViews(2, 0.5, seed=0)
    cache = FeatureCache.build([source], backbone, tmp_path, batch=16, progress=False, crops=crops)
    assert cache.views.shape == (2, *cache.features.shape)
    first = int(source.starts[1])
    frames = source.frames(slice(first, first + 2))
    box = crops.box(0, 1, 1, *frames.shape[1:3])
    assert box == crops.box(0, 1, 1, *frames.shape[1:3]) and box[2] >= 0.5 * min(frames.shape[1:3])
    expected = backbone(crop(frames, box)).numpy().astype(np.float16)
    np.testing.assert_allclose(cache.views[1, first : first + 2], expected, rtol=1e-2, atol=1e-2)
    again = FeatureCache.build([source], backbone, tmp_path, progress=False, crops=crops)
    assert len(list(tmp_path.glob("*.npy"))) == 2 and again.views.shape == cache.views.shape
    sampler = ClipSampler(cache, [source], [np.arange(len(source.starts))], [1.0], 1, 1, seed=0)
    batch = sampler.sample(64).numpy()[:, 0].astype(np.float16)  # (B, N, D)
    rows = ClipSampler(cache, [source], [np.arange(len(source.starts))], [1.0], 1, 1, 0).rows(64)
    plain = (batch == np.asarray(cache.features)[rows[:, 0]]).all((1, 2))
    assert 0 < plain.sum() < 64  # some clips come from the frames as they are, the rest from crops
    with pytest.raises(ValueError, match="min_scale"):
        CropViews(1, 0.0)


def test_flipped_crop_views_mirror_some_views_and_keep_the_boxes(tiny_store, backbone, tmp_path):
    from pipeline.slots.augment import CropViews, crop

    plain, flipped = CropViews(6, 0.5, seed=0), CropViews(6, 0.5, seed=0, flip=True)
    frames = DemoSource(tiny_store, "corner2").frames(slice(0, 2))
    shape = frames.shape[1:3]
    assert all(plain.box(0, 0, v, *shape) == flipped.box(0, 0, v, *shape) for v in range(6))
    mirrored = [flipped.mirrored(0, 0, v) for v in range(6)]
    assert any(mirrored) and not all(mirrored)
    assert not any(plain.mirrored(0, 0, v) for v in range(6))
    for v in range(6):
        cropped = crop(frames, plain.box(0, 0, v, *shape))
        seen = flipped.view(frames, 0, 0, v)
        np.testing.assert_array_equal(seen, cropped[:, :, ::-1] if mirrored[v] else cropped)
    assert plain.describe() != flipped.describe() == {**plain.describe(), "flip": True}
    sources = [DemoSource(tiny_store, "corner2")]
    cache = FeatureCache.build(sources, backbone, tmp_path, batch=16, progress=False,
                               crops=CropViews(2, 0.5, 0, True))  # fmt: skip
    other = FeatureCache.build(sources, backbone, tmp_path, batch=16, progress=False,
                               crops=CropViews(2, 0.5, 0))  # fmt: skip
    assert len(list(tmp_path.glob("*-views-*.npy"))) == 2  # a flipped cache of its own
    assert cache.views.shape == other.views.shape


def test_an_interrupted_cache_write_leaves_no_cache(tmp_path):
    npy = tmp_path / "features.npy"
    with pytest.raises(KeyboardInterrupt):
        with written_atomically(npy, (4, 2)) as out:
            out[:2] = 1.0
            raise KeyboardInterrupt
    assert not npy.exists() and len(list(tmp_path.glob("features.npy.*.part"))) == 1
    with written_atomically(npy, (4, 2)) as out:
        out[:] = 2.0
    assert np.load(npy).tolist() == [[2.0, 2.0]] * 4
    assert not list(tmp_path.glob("*.part"))


def test_a_dead_writers_part_file_is_removed_and_a_live_ones_kept(tmp_path):
    import os
    import subprocess

    done = subprocess.Popen(["true"])
    done.wait()
    npy = tmp_path / "features.npy"
    dead, live = (tmp_path / f"features.npy.{pid}.part" for pid in (done.pid, os.getppid()))
    dead.write_bytes(b"x")
    live.write_bytes(b"x")
    with written_atomically(npy, (2, 2)) as out:
        out[:] = 1.0
    assert not dead.exists() and live.exists() and npy.exists()


def test_split_holds_out_whole_episodes():
    train, held = split_episodes(10, 0.2, seed=0)
    assert len(held) == 2 and not set(train) & set(held) and len(train) + len(held) == 10


@pytest.mark.parametrize("storage", ["image", "video"])
def test_lerobot_source_reads_frames_and_episodes(tmp_path, storage):
    """Frames come back exactly from images, and within codec error from video (decoded by PyAV,
    with no system FFmpeg)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from pipeline.slots.data import LeRobotSource

    root = tmp_path / "lr_tiny"
    features = {
        "observation.images.cam": {
            "dtype": storage,
            "shape": (64, 64, 3),
            "names": ["height", "width", "channels"],
        },
        "action": {"dtype": "float32", "shape": (2,), "names": None},
    }
    ds = LeRobotDataset.create(
        "local/lr_tiny",
        fps=10,
        root=root,
        robot_type="test",
        use_videos=storage == "video",
        features=features,
    )
    rng = np.random.default_rng(0)
    written = []
    for length in (4, 3):
        for _ in range(length):
            frame = np.repeat(rng.integers(0, 255, (1, 64, 3), dtype=np.uint8), 64, axis=0)
            written.append(frame)
            ds.add_frame(
                {"observation.images.cam": frame, "action": np.zeros(2, np.float32), "task": "t"}
            )
        ds.save_episode()
    ds.finalize()
    source = LeRobotSource(root)
    assert list(source.starts) == [0, 4] and list(source.lengths) == [4, 3]
    got = source.frames(slice(2, 6)).astype(int)
    error = np.abs(got - np.stack(written[2:6])).mean()
    assert got.shape == (4, 64, 64, 3) and error <= (0 if storage == "image" else 40)
    assert source.seg(slice(0, 1)) is None


def test_a_cache_is_reused_only_when_its_metadata_names_the_same_inputs(
    tiny_store, backbone, tmp_path
):
    import json

    source = DemoSource(tiny_store, "corner2")
    FeatureCache.build([source], backbone, tmp_path, batch=16, progress=False)
    npy = next(tmp_path.glob("*.npy"))
    built = npy.stat().st_mtime_ns
    FeatureCache.build([source], backbone, tmp_path, progress=False)
    assert npy.stat().st_mtime_ns == built  # a hit: nothing recomputed
    meta_path = npy.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "backbone": {**meta["backbone"], "grid": [1, 1]}}))
    rebuilt = FeatureCache.build([source], backbone, tmp_path, progress=False)
    assert npy.stat().st_mtime_ns != built and rebuilt.meta["backbone"] == meta["backbone"]


def test_dinov2_backbone_reads_the_last_block_without_the_final_norm():
    """final_norm=False gives the last block's output; True the same tokens through the norm,
    and only False is named in the description (caches and checkpoints record it)."""
    import torch

    from pipeline.slots.data import build_backbone

    frames = np.random.default_rng(0).integers(0, 255, (2, 64, 64, 3), dtype=np.uint8)
    torch.manual_seed(0)
    plain = build_backbone("dinov2_vitb14", 14, 56, random_init=True, final_norm=False)
    torch.manual_seed(0)
    normed = build_backbone("dinov2_vitb14", 14, 56, random_init=True)
    block = plain(frames)
    with torch.no_grad():
        torch.testing.assert_close(normed(frames), normed.network.vit.norm(block))
    assert plain.describe()["final_norm"] is False and "final_norm" not in normed.describe()
    with pytest.raises(ValueError, match="final norm"):
        build_backbone("efficientnet_lite0", 16, 64, random_init=True, final_norm=False)
