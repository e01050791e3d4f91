"""Contract tests over every registered encoder, at random init with the exact architecture."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.encoders.base import KINDS, EncoderOptions
from pipeline.slots.encoders import NAMES as SLOT_NAMES
from pipeline.zoo import build_encoder, encoder_names

FRAMES = np.random.default_rng(0).integers(0, 255, (2, 96, 128, 3), dtype=np.uint8)
SEG = np.random.default_rng(1).integers(0, 5, (2, 96, 128), dtype=np.uint8)
SEG_BATCH = np.random.default_rng(3).integers(0, 5, (32, 96, 128), dtype=np.uint8)


def run(encoder, frames):
    """`encode` as the encode stage calls it: a fresh stream per frame for stateful encoders, the
    segmentation map for encoders that read it."""
    seg = SEG[: len(frames)] if encoder.needs_segmentation else None
    encoder.reset(len(frames))
    return encoder.encode(frames, seg)


@pytest.fixture(scope="module", params=encoder_names())
def random_encoder(request):
    return build_encoder(request.param, EncoderOptions(random_init=True))


def test_output_matches_declared_token_shape(random_encoder):
    out = run(random_encoder, FRAMES)
    assert out.shape == (2, *random_encoder.token_shape)
    assert out.dtype == np.float32 and np.isfinite(out).all()
    assert random_encoder.kind in KINDS
    if random_encoder.kind == "global":
        assert random_encoder.token_shape[0] == 1


def test_deterministic_and_frozen(random_encoder):
    np.testing.assert_array_equal(run(random_encoder, FRAMES), run(random_encoder, FRAMES))
    for network in _modules(random_encoder):
        assert not network.training
        assert not any(p.requires_grad for p in network.parameters())
    assert random_encoder.weights_sha256 == "random-init"


def _modules(encoder):
    import torch

    return [v for v in vars(encoder).values() if isinstance(v, torch.nn.Module)]


def test_frames_are_independent_in_a_batch(random_encoder):
    """A frame's tokens do not depend on the other frames of its batch (eval-mode norms, slot
    initialisation drawn once for every frame)."""
    both = run(random_encoder, FRAMES)
    alone = run(random_encoder, FRAMES[1:])
    if random_encoder.needs_segmentation:
        alone = random_encoder.encode(FRAMES[1:], SEG[1:])
    np.testing.assert_allclose(both[1:], alone, rtol=1e-4, atol=1e-4)


BATCH = np.random.default_rng(2).integers(0, 255, (32, 96, 128, 3), dtype=np.uint8)
SLOT_ENCODERS = [n for n in encoder_names() if n in SLOT_NAMES]


@pytest.mark.parametrize("name", SLOT_ENCODERS)
def test_slot_tokens_alone_equal_those_at_position_7_of_32(name):
    """Encode batches 32 frames, rollouts the running envs, the online check one: a frame's
    slots must not depend on which (floating-point order only)."""
    encoder = build_encoder(name, EncoderOptions(random_init=True, image_size=112))
    seg = SEG_BATCH if encoder.needs_segmentation else None
    encoder.reset(32)
    batched = encoder.encode(BATCH, seg)[7]
    encoder.reset(1)
    alone = encoder.encode(BATCH[7:8], None if seg is None else seg[7:8])[0]
    gap = float(np.abs(batched - alone).max())
    print(f"{name}: max |alone - at 7 of 32| = {gap:.2e}")
    assert gap < 1e-5


def test_bad_frames_are_refused():
    encoder = build_encoder("efficientnet_lite0", EncoderOptions(random_init=True, image_size=64))
    with pytest.raises(ValueError, match="uint8 \\(B, H, W, 3\\)"):
        encoder.encode(FRAMES.astype(np.float32))


def test_unknown_encoder_lists_known():
    with pytest.raises(KeyError, match="known: .*dinov2_vitb14"):
        build_encoder("dinov3")


@pytest.mark.parametrize("size,cells", [(64, 16), (128, 64), (224, 196)])
def test_lite0_dense_grid_follows_input_size(size, cells):
    encoder = build_encoder(
        "efficientnet_lite0_dense", EncoderOptions(random_init=True, image_size=size)
    )
    assert encoder.token_shape == (cells, 112)
    assert encoder.encode(FRAMES[:1]).shape == (1, cells, 112)
