"""Streamed backbone features: the same as the cache's, read from the sources, nothing on disk."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pipeline.errors import ConfigError, InputError
from pipeline.slots.augment import CropViews
from pipeline.slots.data import ClipSampler, DemoSource, FeatureCache, build_backbone
from pipeline.slots.stream import (
    StreamedClipSampler,
    StreamedFeatures,
    cache_estimate_gb,
    use_cache,
)
from tests.slots.test_pretrain import SECTION as PRETRAIN_SECTION

F16 = {"rtol": 1e-2, "atol": 1e-2}  # float16 features of backbone passes batched differently

SECTION = {**PRETRAIN_SECTION, "crop_views": 1}  # the pretrain tests' tiny section, with a crop


@pytest.fixture(scope="module")
def backbone():
    return build_backbone("efficientnet_lite0", 16, 64, random_init=True)


@pytest.fixture(scope="module")
def lerobot_root(tmp_path_factory):
    """A LeRobot dataset of 64 x 64 image frames, 2 episodes (5 and 4 frames)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path_factory.mktemp("lerobot") / "lr_stream"
    features = {
        "observation.images.cam": {
            "dtype": "image",
            "shape": (64, 64, 3),
            "names": ["height", "width", "channels"],
        },
        "action": {"dtype": "float32", "shape": (2,), "names": None},
    }
    ds = LeRobotDataset.create(
        "local/lr_stream", fps=10, root=root, robot_type="test", use_videos=False, features=features
    )
    rng = np.random.default_rng(0)
    for length in (5, 4):
        for _ in range(length):
            frame = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
            ds.add_frame(
                {"observation.images.cam": frame, "action": np.zeros(2, np.float32), "task": "t"}
            )
        ds.save_episode()
    ds.finalize()
    return root


def mixture(tiny_store, lerobot_root):
    """A LeRobot dataset (64 x 64) and a demo-store camera (48 x 64): frames of two sizes."""
    from pipeline.slots.data import LeRobotSource

    return [LeRobotSource(lerobot_root), DemoSource(tiny_store, "corner2")]


def test_streamed_features_and_crop_views_match_the_cache(
    tiny_store, lerobot_root, backbone, tmp_path
):
    sources = mixture(tiny_store, lerobot_root)
    crops = CropViews(2, 0.5, seed=3)
    cache = FeatureCache.build(sources, backbone, tmp_path, batch=16, progress=False, crops=crops)
    streamed = StreamedFeatures(sources, backbone, batch=7, crops=crops)
    assert streamed.offsets == cache.offsets and streamed.meta["offsets"] == cache.meta["offsets"]
    assert len(streamed.features) == len(cache.features)
    assert streamed.features.shape == cache.features.shape
    assert streamed.views.shape == cache.views.shape and len(streamed.views) == 2
    total = len(cache.features)
    edges = [0, 0, cache.offsets[1], cache.offsets[1] - 1, total - 1]
    # runs of rows across episodes: each crop view's box changes there
    starts = [off + int(src.starts[1]) for src, off in zip(sources, cache.offsets, strict=True)]
    across = [start + np.arange(-3, 3) for start in starts]
    rows = np.concatenate([np.random.default_rng(0).choice(total, 40), edges, *across])
    got = streamed.features[rows]
    assert got.dtype == np.float16 and got.shape == (len(rows), *cache.features.shape[1:])
    np.testing.assert_allclose(got, cache.features[rows], **F16)
    for view in range(2):
        np.testing.assert_allclose(streamed.views[view, rows], cache.views[view, rows], **F16)
    np.testing.assert_allclose(streamed.features[5], cache.features[5], **F16)
    np.testing.assert_allclose(streamed.features[3:9], cache.features[3:9], **F16)
    np.testing.assert_allclose(streamed.views[1][-2:], cache.views[1, -2:], **F16)
    mean, std = streamed.channel_stats(rows[:20])
    want_mean, want_std = cache.channel_stats(rows[:20])
    torch.testing.assert_close(mean, want_mean, **F16)
    torch.testing.assert_close(std, want_std, **F16)
    with pytest.raises(IndexError):
        streamed.features[[total]]
    with pytest.raises(IndexError):
        streamed.views[2, [0]]


def test_contiguous_rows_are_read_together(tiny_store, backbone):
    source = DemoSource(tiny_store, "corner2")
    reads = []
    frames = source.frames
    source.frames = lambda index: reads.append(index) or frames(index)
    streamed = StreamedFeatures([source], backbone, batch=8)
    rows = np.random.default_rng(0).permutation(np.arange(10, 30))
    got = streamed.features[np.concatenate([rows, rows[:3]])]
    assert reads == [slice(10, 18), slice(18, 26), slice(26, 30)]  # one read per run of 8
    whole = streamed.features[10:30]
    np.testing.assert_array_equal(got[:20], whole[rows - 10])
    np.testing.assert_array_equal(got[20:], got[:3])


def test_streamed_sampler_draws_the_cached_batches_and_follows_weights(
    tiny_store, backbone, tmp_path
):
    a, b = DemoSource(tiny_store, "corner2"), DemoSource(tiny_store, "gripperPOV")
    crops = CropViews(1, 0.5, seed=0)
    cache = FeatureCache.build([a, b], backbone, tmp_path, batch=16, progress=False, crops=crops)
    streamed = StreamedFeatures([a, b], backbone, batch=16, crops=crops)
    eps = [np.arange(len(a.starts))] * 2
    args = ([a, b], eps, [3.0, 1.0], 3, 2, 0)
    cached, plain, lean = (
        ClipSampler(cache, *args),
        ClipSampler(streamed, *args),
        StreamedClipSampler(streamed, *args),
    )
    want = cached.sample(6)
    for sampler in (plain, lean):  # the cached one's draws and so its batches
        torch.testing.assert_close(sampler.sample(6), want, **F16)
        assert sampler.rng.bit_generator.state == cached.rng.bit_generator.state
    rows = lean.rows(400)
    assert 0.65 < (rows[:, 0] < int(a.lengths.sum())).mean() < 0.85  # weight 3:1


@pytest.mark.parametrize(
    "model, extra", [("dinosaur", {}), ("videosaur", {"image_steps": 2, "clip_lr": 1e-4})]
)
def test_a_streamed_pretrain_writes_no_cache_and_trains_as_a_cached_one(
    tiny_store, tmp_path, capsys, model, extra
):
    """The curves agree to float16 rounding, not bit for bit: the backbone's float32 output
    depends a little on how frames are batched (the cache runs `cache_batch` consecutive frames,
    streaming each step's frames), and an output near a float16 rounding edge can flip a bit."""
    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.pretrain import pretrain

    runs = {}
    for mode in ("always", "never"):
        cfg = PretrainConfig(**SECTION, **extra, model=model, score_every=2, feature_cache=mode)
        out, cache = tmp_path / mode / "model", tmp_path / mode / "cache"
        metrics = pretrain(cfg, out, tiny_store, cache, progress=False)
        runs[mode] = metrics, json.loads((out / "loss.json").read_text())
        assert (mode == "always") == bool(list((tmp_path / mode).rglob("*.npy"))), mode
    (cached, cached_curve), (streamed, curve) = runs["always"], runs["never"]
    assert cached["features"] == "cached" and streamed["features"] == "streamed"
    assert cached["cache_estimate_gb"] == streamed["cache_estimate_gb"] > 0
    assert "pretrain: features streamed from the sources" in capsys.readouterr().err
    assert [row["step"] for row in curve] == [row["step"] for row in cached_curve] == [2, 4]
    for row, want in zip(curve, cached_curve, strict=True):
        assert row == pytest.approx(want, rel=1e-3, abs=1e-4)


def test_auto_streams_when_the_cache_limit_is_tiny(tiny_store, backbone, tmp_path):
    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.pretrain import open_features

    sources = [DemoSource(tiny_store, "corner2")]
    crops = CropViews(0, 0.5)
    for limit, kind, name in ((1e-9, StreamedFeatures, "streamed"), (20.0, FeatureCache, "cached")):
        cfg = PretrainConfig(**SECTION, cache_limit_gb=limit)
        folder = tmp_path / name
        features, storage = open_features(cfg, sources, backbone, crops, folder, progress=False)
        assert isinstance(features, kind) and storage["features"] == name
        assert storage["cache_estimate_gb"] == pytest.approx(
            cache_estimate_gb(int(sources[0].lengths.sum()), 16, 112, 0), abs=1e-6
        )
        assert folder.is_dir() == (name == "cached")


def test_always_over_the_limit_is_refused_before_any_work(tiny_store, tmp_path):
    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.pretrain import pretrain

    cfg = PretrainConfig(**SECTION, feature_cache="always", cache_limit_gb=1e-6)
    with pytest.raises(InputError, match=r"about [0-9.e-]+ GB, over cache_limit_gb \(1e-06 GB\)"):
        pretrain(cfg, tmp_path / "model", tiny_store, tmp_path / "cache", progress=False)
    assert not list(tmp_path.iterdir())


def test_feature_cache_settings_are_checked():
    from pipeline.mapping import from_mapping
    from pipeline.slots.config import PretrainConfig

    allowed = r"\['auto', 'always', 'never'\]"
    with pytest.raises(
        InputError, match=rf"feature_cache must be one of {allowed}, got 'sometimes'"
    ):
        PretrainConfig(feature_cache="sometimes")
    for limit in (0.0, -1.0):
        with pytest.raises(InputError, match="cache_limit_gb must be positive"):
            PretrainConfig(cache_limit_gb=limit)
    with pytest.raises(ConfigError, match="sometimes"):
        from_mapping(PretrainConfig, {"feature_cache": "sometimes"})
    assert PretrainConfig().feature_cache == "auto" and PretrainConfig().cache_limit_gb == 20.0


def test_auto_caches_within_the_limit_and_streams_over_it():
    assert use_cache("auto", 19.9, 20.0) and not use_cache("auto", 20.1, 20.0)
    assert use_cache("always", 19.9, 20.0) and not use_cache("never", 0.1, 20.0)
    with pytest.raises(InputError, match="raise cache_limit_gb"):
        use_cache("always", 20.1, 20.0)
    assert cache_estimate_gb(1000, 100, 112, 4) == pytest.approx(1000 * 100 * 112 * 2 * 5 / 1e9)


def test_the_default_profile_stays_on_the_cache():
    """Every pretrain section of params.yaml, over at most every frame the demos can have."""
    from pipeline.config import load_params
    from tests.conftest import REPO

    params = load_params(REPO / "params.yaml")
    render = params.render["metaworld"]
    frames = len(render.tasks) * render.demos_per_task * render.horizon * len(render.cameras)
    for name, cfg in params.pretrain.items():
        grid = -(-cfg.image_size // cfg.feature_stride)
        dim = {16: 112, 8: 40}[cfg.feature_stride]
        estimate = cache_estimate_gb(frames, grid * grid, dim, cfg.crop_views)
        assert use_cache(cfg.feature_cache, estimate, cfg.cache_limit_gb), (name, estimate)
