"""The Ray backends on a local cluster of 2 CPUs: the same stores and episodes as a local run,
a crashed worker retried once, and clear errors for what cannot work."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline.config import EncodeConfig, EvalConfig
from pipeline.demos.reader import DemoStore
from pipeline.encoders.base import EncoderOptions
from pipeline.errors import BackendError, InputError
from pipeline.eval.evaluate import evaluate
from pipeline.features.encode import encode_store
from pipeline.features.reader import FeatureStore
from pipeline.scale.ray_cluster import connect, start_actors
from pipeline.scale.ray_encode import EpisodeEncoderActor, ray_episodes
from pipeline.zoo import build_encoder
from tests.eval.test_rollouts import trained  # noqa: F401  (the module's trained tiny policy)

ray = pytest.importorskip("ray")
OPTIONS = EncoderOptions(image_size=64)
DENSE = "efficientnet_lite0_dense"
GLOBAL = "efficientnet_lite0"  # the encoder of the trained tiny policy


@pytest.fixture(scope="module", autouse=True)
def cluster():
    connect("")
    yield
    ray.shutdown()


class CrashOnce(EpisodeEncoderActor):
    """Its process dies on the first episode it is given, anywhere in the cluster."""

    def encode(self, episode: int) -> dict[str, np.ndarray]:
        marker = self.demos.path.parent / ".ray-crashed-once"
        if not marker.exists():
            marker.touch()
            os._exit(1)
        return super().encode(episode)


class CrashAlways(EpisodeEncoderActor):
    def encode(self, episode: int) -> dict[str, np.ndarray]:
        os._exit(1)


def encode(tiny_store: Path, out: Path, episodes_by=None) -> np.ndarray:
    encoder = build_encoder(DENSE, OPTIONS)
    encode_store(DemoStore(tiny_store), encoder, OPTIONS, out, 16, 1, False, False, episodes_by)
    return FeatureStore(out).load()


@pytest.fixture(scope="module")
def local_tokens(tiny_store, tmp_path_factory):
    import torch

    threads = torch.get_num_threads()  # module-scoped: conftest's per-test reset comes later
    try:
        return encode(tiny_store, tmp_path_factory.mktemp("local") / "f.zarr")
    finally:
        torch.set_num_threads(threads)


def test_encode_on_two_ray_workers_is_the_local_store(tiny_store, local_tokens, tmp_path):
    by_ray = ray_episodes(tiny_store, DENSE, OPTIONS, 16, 1, workers=2)
    np.testing.assert_array_equal(encode(tiny_store, tmp_path / "f.zarr", by_ray), local_tokens)


def test_a_crashed_encode_worker_is_restarted_and_its_episode_retried(
    tiny_store, local_tokens, tmp_path
):
    marker = Path(tiny_store).parent / ".ray-crashed-once"
    marker.unlink(missing_ok=True)
    try:
        by_ray = ray_episodes(tiny_store, DENSE, OPTIONS, 16, 1, 1, actor_class=CrashOnce)
        tokens = encode(tiny_store, tmp_path / "f.zarr", by_ray)
    finally:
        assert marker.exists()  # the worker did die once
        marker.unlink(missing_ok=True)
    np.testing.assert_array_equal(tokens, local_tokens)


def test_a_worker_that_keeps_dying_stops_the_stage_and_leaves_no_store(tiny_store, tmp_path):
    by_ray = ray_episodes(tiny_store, DENSE, OPTIONS, 16, 1, 1, actor_class=CrashAlways)
    with pytest.raises(BackendError, match="failed after its retry"):
        encode(tiny_store, tmp_path / "f.zarr", by_ray)
    assert not (tmp_path / "f.zarr").exists()
    assert list(tmp_path.glob(".f.zarr.partial-*"))  # kept hidden, for a rerun to go on from


def evaluate_both_ways(params, encoder, horizon, tmp_path, tiny_store, policy=None):
    """The episode rows and video names of one evaluation run locally and on Ray actors."""
    runs = {}
    for backend in ("local", "ray"):
        cfg = dataclasses.replace(params.evaluate, horizon=horizon, envs=2, workers=2, threads=1,
                                  videos_per_condition=3, backend=backend)  # fmt: skip
        out = tmp_path / f"{encoder}-{backend}"
        evaluate(dataclasses.replace(params, evaluate=cfg), encoder, 0, out, tiny_store, policy,
                 progress=False)  # fmt: skip
        rows = pq.read_table(out / "episodes.parquet").to_pylist()
        keys = ("task", "index", "seed", "condition", "condition_value", "success", "steps")
        runs[backend] = ([tuple(r[k] for k in keys) for r in rows],
                         sorted(p.name for p in (out / "videos").glob("*.mp4")))  # fmt: skip
    return runs


def test_evaluate_on_ray_gives_the_local_episodes_and_videos(tiny_store, trained, tmp_path):  # noqa: F811
    """The scripted expert at a horizon (60) that cuts some of its button presses (58-61 steps)
    and every drawer opening (86-92): successes and failures, which a mixed-up seed would move."""
    params, root = trained
    runs = evaluate_both_ways(params, "expert", 60, tmp_path, tiny_store)
    successes = [row[5] for row in runs["local"][0]]
    assert True in successes and False in successes
    assert runs["ray"] == runs["local"]
    assert len(runs["ray"][0]) == 8 and len(runs["ray"][1]) == 6
    # a trained policy on Ray actors: encoder and policy there, the same steps as here
    runs = evaluate_both_ways(params, GLOBAL, 30, tmp_path, tiny_store, root / "p" / "policy")
    assert runs["ray"] == runs["local"]


def test_an_address_that_does_not_answer_fails_at_once(monkeypatch):
    from pipeline.scale import ray_cluster

    monkeypatch.setattr(ray_cluster, "PROBE_TIMEOUT_S", 2.0)  # port 9 (discard) is closed here
    with pytest.raises(BackendError, match="no Ray cluster answers at '127.0.0.1:9'"):
        ray_cluster.check_reachable("127.0.0.1:9")


def test_more_workers_than_the_cluster_has_is_refused():
    cpus = int(ray.cluster_resources()["CPU"])
    with pytest.raises(BackendError, match=f"{cpus + 1} Ray workers asked for"):
        start_actors(ray, EpisodeEncoderActor, cpus + 1)


def test_backend_names_are_checked():
    with pytest.raises(InputError, match=r"backend must be one of \['local', 'ray'\], got 'spark'"):
        EncodeConfig(backend="spark")
    with pytest.raises(InputError, match="workers >= 1"):
        EvalConfig(backend="ray", workers=0)
