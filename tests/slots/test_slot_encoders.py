"""Contract tests over every registered slot encoder, and the oracle's segmentation handling."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.encoders.base import ENCODERS, EncoderOptions
from pipeline.slots.encoders import GEOMETRY_DIM, NAMES, kmeans, mask_geometry

RNG = np.random.default_rng(0)
FRAMES = RNG.integers(0, 255, (2, 96, 128, 3), dtype=np.uint8)
SEG = RNG.integers(0, 6, (2, 96, 128), dtype=np.uint8)


@pytest.fixture(scope="module", params=NAMES)
def encoder(request):
    size = 224 if request.param.endswith("dinov2") else 64
    return ENCODERS.get(request.param)(EncoderOptions(random_init=True, image_size=size))


def test_every_name_is_registered():
    assert set(NAMES) <= set(ENCODERS.names())


def test_token_and_mask_shapes(encoder):
    encoder.reset(2)
    tokens, masks = encoder.encode_with_masks(FRAMES, SEG)
    k, d = encoder.token_shape
    assert encoder.kind == "slots" and encoder.mask_shape[0] == k
    assert tokens.shape == (2, k, d) and tokens.dtype == np.float32 and np.isfinite(tokens).all()
    assert masks.shape == (2, *encoder.mask_shape) and (masks >= 0).all()
    assert (masks.sum(1) <= 1 + 1e-5).all()
    encoder.reset(2)
    np.testing.assert_allclose(encoder.encode(FRAMES, SEG), tokens, rtol=1e-5, atol=1e-5)
    assert not encoder.network.training and not any(
        p.requires_grad for p in encoder.network.parameters()
    )
    assert encoder.weights_sha256 == "random-init"


def test_tokens_end_with_their_masks_geometry(encoder):
    encoder.reset(2)
    tokens, masks = encoder.encode_with_masks(FRAMES, SEG)
    expected = mask_geometry(torch.from_numpy(masks)).numpy()
    np.testing.assert_allclose(tokens[..., -GEOMETRY_DIM:], expected, atol=1e-5)


@pytest.mark.parametrize("name", ["kmeans_slots", "oracle_slots"])
def test_geometry_can_be_switched_off(name):
    torch.manual_seed(0)
    on = ENCODERS.get(name)(EncoderOptions(random_init=True, image_size=64))
    torch.manual_seed(0)
    off = ENCODERS.get(name)(
        EncoderOptions(random_init=True, image_size=64, extra={"geometry": False})
    )
    assert off.token_shape[1] == on.token_shape[1] - GEOMETRY_DIM
    np.testing.assert_allclose(
        off.encode(FRAMES, SEG), on.encode(FRAMES, SEG)[..., :-GEOMETRY_DIM], atol=1e-6
    )
    with pytest.raises(ValueError, match="geometry"):
        ENCODERS.get(name)(EncoderOptions(random_init=True, image_size=64, extra={"geometry": 1}))


def test_mask_geometry_of_known_masks():
    masks = torch.zeros(1, 3, 5, 5)
    masks[0, 0, 0, 0] = 1.0  # top-left cell
    masks[0, 1, :, 4] = 1.0  # right column
    geometry = mask_geometry(masks)[0]  # (K, G): cx, cy, sx, sy, area
    torch.testing.assert_close(geometry[0], torch.tensor([-1.0, -1.0, 0.0, 0.0, 1 / 6]))
    cx, cy, sx, sy, area = geometry[1]
    assert cx == 1.0 and abs(cy) < 1e-6 and sx == 0 and sy > 0.5 and abs(area - 5 / 6) < 1e-6
    torch.testing.assert_close(geometry[2], torch.zeros(5))  # an empty slot


def test_stateless_masks_sum_to_one_over_slots():
    for name in ("kmeans_slots", "dinosaur"):
        enc = ENCODERS.get(name)(EncoderOptions(random_init=True, image_size=64))
        _, masks = enc.encode_with_masks(FRAMES)
        np.testing.assert_allclose(masks.sum(1), 1.0, atol=1e-5)


def test_videosaur_is_stateful_across_calls():
    enc = ENCODERS.get("videosaur")(EncoderOptions(random_init=True, image_size=64))
    assert enc.stateful
    enc.reset(1)
    first = enc.encode(FRAMES[:1])
    second = enc.encode(FRAMES[:1])
    enc.reset(1)
    np.testing.assert_array_equal(enc.encode(FRAMES[:1]), first)
    assert not np.allclose(first, second)
    with pytest.raises(ValueError, match="streams"):
        enc.encode(FRAMES)


@pytest.mark.parametrize("first_iters", [0, 3])
def test_videosaur_streams_restart_on_their_own(first_iters):
    """A stream that starts a new episode gets what a single-stream run gives (the encode
    stage's first frame); the other stream goes on as if alone, also where the first frame runs
    more slot-attention iterations than the others."""
    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.encoders import _untrained

    cfg = PretrainConfig(model="videosaur", image_size=64, iters=2, first_iters=first_iters)
    options = EncoderOptions(random_init=True, image_size=64)
    enc = _untrained("videosaur", cfg, True, options, {})
    enc.reset(1)
    fresh_1 = enc.encode(FRAMES[1:])[0]  # frame 1 as an episode's first frame
    enc.reset(1)
    enc.encode(FRAMES[:1])
    second_0 = enc.encode(FRAMES[:1])[0]  # frame 0 seen twice in one episode
    enc.reset(2)
    enc.encode(FRAMES, streams=[0, 1])
    enc.restart([1])
    both = enc.encode(FRAMES[::-1], streams=[1, 0])  # stream 1 sees frame 1, stream 0 frame 0
    np.testing.assert_allclose(both[0], fresh_1, atol=1e-5)
    np.testing.assert_allclose(both[1], second_0, atol=1e-5)
    only = enc.encode(FRAMES[:1], streams=[1])  # a subset steps only its own streams
    assert only.shape == (1, *enc.token_shape)
    with pytest.raises(ValueError, match="streams"):
        enc.encode(FRAMES[:1], streams=[2])


def test_oracle_slots_need_segmentation():
    enc = ENCODERS.get("oracle_slots")(EncoderOptions(random_init=True, image_size=64))
    assert enc.needs_segmentation
    with pytest.raises(ValueError, match="segmentation"):
        enc.encode(FRAMES)


def test_oracle_masks_follow_the_crop_of_the_frames():
    """A bright square and its segmentation land on the same patches after resize and crop."""
    from pipeline.slots.data import seg_to_input

    frames = np.zeros((1, 96, 128, 3), np.uint8)
    seg = np.zeros((1, 96, 128), np.uint8)
    frames[0, 30:60, 20:50] = 255
    seg[0, 30:60, 20:50] = 2  # robot
    enc = ENCODERS.get("oracle_slots")(EncoderOptions(random_init=True, image_size=64))
    x = enc.backbone.preprocess(frames)[0, 0] > 0  # where the frame is bright after preprocessing
    truth = seg_to_input(seg, enc.backbone.preprocess)[0] == 2
    iou = (x & truth).sum() / (x | truth).sum()
    assert iou > 0.9
    _, masks = enc.encode_with_masks(frames, seg)
    robot = masks[0, 0]  # slot 0 is the robot
    expected = torch.nn.functional.adaptive_avg_pool2d(truth[None, None].float(), robot.shape)[0, 0]
    np.testing.assert_allclose(robot, expected.numpy(), atol=1e-6)
    assert masks[0, 1:].sum() == 0  # no table or object pixels


def test_kmeans_recovers_separated_clusters():
    centers = torch.tensor([[5.0, 0, 0], [0, 5.0, 0], [0, 0, 5.0]])
    ids = torch.tensor([0] * 10 + [1] * 6 + [2] * 4)
    x = centers[ids][None] + 0.01 * torch.randn(1, 20, 3)
    assign = kmeans(x, 3)[0]
    assert torch.equal(assign, ids)  # ordered by cluster size, largest first


def test_checkpoint_encoder_loads_a_pretrained_folder(tmp_path):
    from pipeline.slots.checkpoint import build_model, save_checkpoint
    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.data import build_backbone

    cfg = PretrainConfig(image_size=64, n_slots=5)
    backbone = build_backbone("efficientnet_lite0", 16, 64, random_init=True)
    model = build_model(cfg, backbone.dim, 16)
    save_checkpoint(model, cfg, {**backbone.describe(), "weights_sha256": "x" * 64}, tmp_path)
    with pytest.raises(ValueError, match="backbone weights"):
        ENCODERS.get("dinosaur")(EncoderOptions(extra={"checkpoint": str(tmp_path)}))
    with pytest.raises(ValueError, match="videosaur"):
        ENCODERS.get("videosaur")(EncoderOptions(extra={"checkpoint": str(tmp_path)}))


def test_each_camera_of_a_rollout_is_its_own_videosaur_stream():
    """Two cameras, two envs: each camera's slots are those of a single-stream run over that
    camera's frames alone, as the encode stage computed the stored features."""
    from types import SimpleNamespace

    from pipeline.eval.rollout import PolicyActor
    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.encoders import _untrained

    cfg = PretrainConfig(model="videosaur", image_size=64, iters=2)
    enc = _untrained("videosaur", cfg, True, EncoderOptions(random_init=True, image_size=64), {})
    frames = RNG.integers(0, 255, (3, 2, 2, 48, 64, 3), dtype=np.uint8)  # (T, env, camera, ...)
    alone = {}
    for env in range(2):
        for cam in range(2):
            enc.reset(1)
            alone[env, cam] = [enc.encode(frames[t, env, cam][None])[0] for t in range(3)]
    actor = PolicyActor(runner=SimpleNamespace(reset=lambda n: None), encoder=enc,
                        cameras=("a", "b"))  # fmt: skip
    actor.reset(2)
    for t in range(3):
        obs = [SimpleNamespace(frames={"a": frames[t, e, 0], "b": frames[t, e, 1]}) for e in (1, 0)]
        tokens = actor.tokens(obs, [1, 0])  # (E, V, K, D), envs in another order
        for row, env in enumerate((1, 0)):
            for cam in range(2):
                np.testing.assert_allclose(tokens[row, cam], alone[env, cam][t], atol=1e-5)
