"""The Lite0 networks on ONNX Runtime: the same tokens as torch, one export per architecture
and size whatever the weights, a checked session, torch wherever ONNX Runtime does not apply."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import torch

from pipeline.encoders.base import EncoderOptions
from pipeline.encoders.onnx_runtime import OnnxRuntimeNetwork, cache_dir
from pipeline.errors import InputError, RunFailed
from pipeline.zoo import build_encoder

FRAMES = np.random.default_rng(0).integers(0, 256, (3, 64, 64, 3), dtype=np.uint8)
LITE0_ENCODERS = ["efficientnet_lite0", "efficientnet_lite0_dense", "kmeans_slots"]


@pytest.fixture(scope="module", autouse=True)
def graph_cache(tmp_path_factory):
    """One export cache for this module's tests (each architecture and size exports once)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MANIREP_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield


def lite0(name: str, runtime: str, seed: int = 0):
    torch.manual_seed(seed)
    options = EncoderOptions(image_size=64, random_init=True, runtime=runtime)
    return build_encoder(name, options)


@pytest.mark.parametrize("name", LITE0_ENCODERS)
def test_onnx_runtime_gives_torchs_tokens(name):
    onnx, eager = lite0(name, "onnxruntime"), lite0(name, "torch")
    got, want = onnx.encode(FRAMES), eager.encode(FRAMES)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4 * max(1.0, np.abs(want).max()))


def test_the_default_runtime_is_onnxruntime_for_lite0():
    assert isinstance(lite0("efficientnet_lite0", "onnxruntime").network, OnnxRuntimeNetwork)
    assert EncoderOptions().runtime == "onnxruntime"
    assert not isinstance(lite0("efficientnet_lite0", "torch").network, OnnxRuntimeNetwork)


def test_one_export_serves_networks_of_other_weights():
    first, second = lite0("efficientnet_lite0", "onnxruntime", 1), lite0(
        "efficientnet_lite0", "torch", 2
    )
    first.encode(FRAMES)
    graphs = sorted(cache_dir().glob("Pooled-64-*.onnx"))
    other = lite0("efficientnet_lite0", "onnxruntime", 2)
    np.testing.assert_allclose(other.encode(FRAMES), second.encode(FRAMES), atol=1e-4)
    assert sorted(cache_dir().glob("Pooled-64-*.onnx")) == graphs and len(graphs) == 1
    assert not np.allclose(first.encode(FRAMES), other.encode(FRAMES), atol=1e-3)


def test_a_session_that_disagrees_with_torch_is_refused(monkeypatch):
    import pipeline.encoders.onnx_runtime as module

    lite0("efficientnet_lite0", "onnxruntime", 3).encode(FRAMES)  # the graph is cached
    monkeypatch.setattr(module, "with_weights", lambda graph, network: graph)
    fresh = lite0("efficientnet_lite0", "onnxruntime", 4)
    with pytest.raises(RunFailed, match="runtime: torch"):
        fresh.encode(FRAMES)


def test_torch_runs_where_onnx_runtime_does_not_apply():
    encoder = lite0("efficientnet_lite0", "onnxruntime")
    net = encoder.network
    x = torch.rand(2, 3, 64, 64)
    with torch.inference_mode():
        want = net.inner(x)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            bf16 = net(x)
        double = net.double()(x.double())
    assert bf16.dtype == torch.bfloat16 and double.dtype == torch.float64
    assert net._session is None  # neither call made a session
    np.testing.assert_allclose(double.float().numpy(), want.numpy(), atol=1e-4)


def test_a_session_follows_torchs_thread_count_and_is_not_pickled():
    encoder = lite0("efficientnet_lite0", "onnxruntime")
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        encoder.encode(FRAMES)
        first = encoder.network._session
        torch.set_num_threads(2)
        encoder.encode(FRAMES)
        assert encoder.network._session is not first and encoder.network._threads == 2
    finally:
        torch.set_num_threads(before)
    for twin in (pickle.loads(pickle.dumps(encoder.network)), copy.deepcopy(encoder.network)):
        assert twin._session is None
    np.testing.assert_allclose(
        copy.deepcopy(encoder).encode(FRAMES), encoder.encode(FRAMES), atol=1e-6
    )


def test_an_unknown_runtime_is_refused_naming_the_known_ones():
    with pytest.raises(InputError, match="onnxruntime or torch.*'tensorrt'"):
        EncoderOptions(runtime="tensorrt")


def test_a_damaged_cached_graph_is_exported_again():
    lite0("efficientnet_lite0", "onnxruntime").encode(FRAMES)
    (graph,) = cache_dir().glob("Pooled-64-*.onnx")
    graph.write_bytes(graph.read_bytes()[:1000])  # truncated on disk
    again = lite0("efficientnet_lite0", "onnxruntime", 5).encode(FRAMES)
    np.testing.assert_allclose(again, lite0("efficientnet_lite0", "torch", 5).encode(FRAMES),
                               atol=1e-4)  # fmt: skip
    assert graph.stat().st_size > 1_000_000
