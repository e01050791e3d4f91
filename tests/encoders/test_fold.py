"""Batch norms folded into convolutions: same outputs, no norms left, eval mode required."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from pipeline.encoders.base import EncoderOptions
from pipeline.encoders.fold import fold_batch_norms
from pipeline.zoo import build_encoder

FRAMES = np.random.default_rng(0).integers(0, 255, (3, 128, 128, 3), dtype=np.uint8)


def _norms(module: nn.Module) -> int:
    return sum(isinstance(m, nn.BatchNorm2d) for m in module.modules())


@pytest.mark.parametrize(
    ("name", "wrapper"),
    [("efficientnet_lite0", "Pooled"), ("efficientnet_lite0_dense", "StrideMap")],
)
def test_lite0_folded_matches_the_unfolded_network(name, wrapper):
    """The registered Lite0 encoders (real ImageNet weights, folded) give the tokens of timm's
    network with its batch norms, to float rounding."""
    import timm

    from pipeline.encoders.families import efficientnet_lite0 as lite0
    from pipeline.encoders.weights import resolve_weights

    reference = timm.create_model("tf_efficientnet_lite0", pretrained=False)
    lite0.load_lite0(reference, str(resolve_weights(lite0.SOURCE, None)))
    reference = getattr(lite0, wrapper)(reference.eval())
    encoder = build_encoder(name, EncoderOptions(image_size=128))
    assert _norms(reference) > 0 and _norms(encoder.network) == 0
    with torch.inference_mode():
        expected = reference(encoder.preprocess(FRAMES)).numpy()
    np.testing.assert_allclose(encoder.encode(FRAMES), expected, rtol=1e-4, atol=2e-4)


def test_fold_keeps_the_outputs_of_a_block_with_real_statistics():
    torch.manual_seed(0)
    block = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.BatchNorm2d(8), nn.ReLU(),
                          nn.Conv2d(8, 4, 1, bias=False), nn.BatchNorm2d(4))  # fmt: skip
    block.train()
    for _ in range(5):  # running statistics away from (0, 1)
        block(torch.randn(16, 3, 12, 12) * 3 + 1)
    block.eval()
    x = torch.randn(2, 3, 12, 12)
    with torch.no_grad():
        before = block(x)
        assert fold_batch_norms(block) == 2
        after = block(x)
    assert _norms(block) == 0
    torch.testing.assert_close(after, before, rtol=1e-5, atol=1e-5)


def test_fold_refuses_a_network_in_training_mode():
    block = nn.Sequential(nn.Conv2d(3, 8, 3), nn.BatchNorm2d(8))
    with pytest.raises(ValueError, match="eval mode"):
        fold_batch_norms(block)
