"""The encode job on a real demo store: layout, provenance, online == stored, resume, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.demos.reader import DemoStore
from pipeline.encoders.base import EncoderOptions
from pipeline.features.encode import encode_store
from pipeline.features.reader import FeatureStore
from pipeline.storage import StoreError
from pipeline.zoo import build_encoder

OPTIONS = EncoderOptions(image_size=64)


@pytest.fixture(scope="module")
def dense_store(tiny_store, tmp_path_factory):
    out = tmp_path_factory.mktemp("features") / "lite0_dense.zarr"
    encoder = build_encoder("efficientnet_lite0_dense", OPTIONS)
    encode_store(DemoStore(tiny_store), encoder, OPTIONS, out, batch_size=16, progress=False)
    return out


def test_store_layout_and_provenance(dense_store, tiny_store):
    demos, features = DemoStore(tiny_store), FeatureStore(dense_store)
    assert features.kind == "dense" and features.token_shape == (16, 112)
    assert features.n_frames == demos.n_frames and features.cameras == demos.cameras
    assert features.source == demos.fingerprint
    assert features.encoder["weights_sha256"] == (
        "579344248a93e23026e6b78f1f6faf0bc1d282386f6c881cdbaacd49cabf77db"
    )
    assert features.encoder["preprocessing"]["mean"] == [0.5, 0.5, 0.5]
    assert features.tokens("corner2").dtype == np.float16
    assert features.load().shape == (demos.n_frames, 2, 16, 112)
    np.testing.assert_array_equal(features.episodes["task"], demos.episodes["task"])


def test_online_frame_by_frame_equals_stored(dense_store, tiny_store):
    """The rollout loop calls the encoder one frame at a time; it must see the same features."""
    demos, features = DemoStore(tiny_store), FeatureStore(dense_store)
    encoder = build_encoder("efficientnet_lite0_dense", OPTIONS)
    window = demos.episode_slice(1)
    frames = demos.array("frames/gripperPOV")[window][:6]
    online = np.concatenate([encoder.encode(f[None]) for f in frames]).astype(np.float16)
    stored = features.tokens("gripperPOV")[window.start : window.start + 6]
    np.testing.assert_allclose(
        online.astype(np.float32), stored.astype(np.float32), rtol=2e-3, atol=2e-3
    )


def test_reader_refuses_another_encoder(dense_store):
    with pytest.raises(StoreError, match="kind='dense', but 'global' is expected"):
        FeatureStore(dense_store, expect_encoder={"kind": "global"})
    with pytest.raises(StoreError, match="token_shape"):
        FeatureStore(dense_store, expect_encoder={"token_shape": (64, 112)})
    with pytest.raises(StoreError, match="weights_sha256"):
        FeatureStore(dense_store, expect_encoder={"weights_sha256": "random-init"})
    with pytest.raises(StoreError, match="computed from demo store"):
        FeatureStore(dense_store, expect_source="0" * 64)


def test_demo_store_of_the_wrong_schema_is_refused(dense_store):
    with pytest.raises(StoreError, match="schema 'manirep.features/2'"):
        DemoStore(dense_store)


def test_interrupted_encode_resumes(tiny_store, tmp_path, dense_store):
    class Flaky:
        """Wraps an encoder and dies after n episodes' worth of calls."""

        def __init__(self, inner, calls):
            self.inner, self.calls = inner, calls

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def encode(self, frames, seg=None):
            self.calls -= 1
            if self.calls < 0:
                raise KeyboardInterrupt
            return self.inner.encode(frames, seg)

    demos = DemoStore(tiny_store)
    encoder = build_encoder("efficientnet_lite0_dense", OPTIONS)
    out = tmp_path / "f.zarr"
    with pytest.raises(KeyboardInterrupt):
        encode_store(demos, Flaky(encoder, 9), OPTIONS, out, batch_size=16, progress=False)
    assert not out.exists()
    summary = encode_store(demos, encoder, OPTIONS, out, batch_size=16, progress=False)
    assert 0 < summary.encoded_episodes < demos.n_episodes
    again, whole = FeatureStore(out), FeatureStore(dense_store)
    np.testing.assert_array_equal(again.load(), whole.load())


def test_existing_feature_store_is_kept(tiny_store, dense_store):
    encoder = build_encoder("efficientnet_lite0_dense", OPTIONS)
    with pytest.raises(FileExistsError):
        encode_store(DemoStore(tiny_store), encoder, OPTIONS, dense_store, progress=False)
    FeatureStore(dense_store)


def test_global_store_has_one_token(tiny_store, tmp_path):
    options = EncoderOptions(image_size=64)
    encoder = build_encoder("efficientnet_lite0", options)
    encode_store(DemoStore(tiny_store), encoder, options, tmp_path / "g.zarr", progress=False)
    assert FeatureStore(tmp_path / "g.zarr").load().shape[2:] == (1, 1280)


def test_flipped_byte_in_a_feature_store_is_named_on_load(dense_store, tmp_path):
    import shutil

    from pipeline.errors import StoreIntegrityError

    copy = tmp_path / "copy.zarr"
    shutil.copytree(dense_store, copy)
    first_shard = sorted((copy / "tokens/corner2").glob("c.*"))[0]
    data = bytearray(first_shard.read_bytes())
    data[len(data) // 3] ^= 0x01
    first_shard.write_bytes(bytes(data))
    with pytest.raises(StoreIntegrityError, match="'tokens/corner2' is damaged in frames 0-"):
        FeatureStore(copy).load()
    with pytest.raises(
        StoreIntegrityError, match="manirep encode --encoder efficientnet_lite0_dense"
    ):
        FeatureStore(copy).load()
