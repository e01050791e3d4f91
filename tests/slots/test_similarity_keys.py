"""VIDEOSAUR's temporal similarity target from the ViT's last-block attention keys
(`sim_target: keys`, official `vit_block_keys12`): the keys themselves, the cache that carries
them beside the features, the loss that reads them, a whole pretraining run, and refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pipeline.errors import InputError
from pipeline.slots.config import PretrainConfig, SlotArch
from pipeline.slots.data import build_backbone
from pipeline.slots.videosaur import Videosaur, similarity_target

FRAMES = np.random.default_rng(0).integers(0, 255, (2, 64, 64, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def keyed():
    torch.manual_seed(0)
    return build_backbone("dinov2_vitb14", 14, 28, random_init=True, final_norm=False, keys=True)


def test_keys_are_the_middle_third_of_the_last_blocks_qkv(keyed):
    vit = keyed.network.vit
    inputs: list[torch.Tensor] = []
    hook = vit.blocks[-1].register_forward_hook(lambda _m, args, _o: inputs.append(args[0]))
    try:
        out = keyed(FRAMES)  # (B, N, 768 + 768)
    finally:
        hook.remove()
    block = vit.blocks[-1]
    with torch.no_grad():
        qkv = block.attn.qkv(block.norm1(inputs[0]))  # (B, prefix + N, 3 * 768)
        want = qkv[:, vit.num_prefix_tokens :, 768:1536]
        tokens = vit.forward_features(keyed.preprocess(FRAMES))[:, vit.num_prefix_tokens :]
    assert out.shape == (2, 4, 1536) and keyed.width == 1536 and keyed.dim == 768
    torch.testing.assert_close(out[..., 768:], want)
    torch.testing.assert_close(out[..., :768], tokens)


def test_a_keyed_backbone_names_its_keys_so_its_cache_is_another(keyed):
    torch.manual_seed(0)
    plain = build_backbone("dinov2_vitb14", 14, 28, random_init=True, final_norm=False)
    assert keyed.describe()["key_dim"] == 768 and "key_dim" not in plain.describe()
    assert plain.width == plain.dim == 768
    with pytest.raises(InputError, match="no attention keys"):
        build_backbone("efficientnet_lite0", 16, 64, random_init=True, keys=True)


def _videosaur(sim_target: str) -> Videosaur:
    cfg = SlotArch(model="videosaur", n_slots=3, slot_dim=8, feature_dim=8, decoder_hidden=16,
                   predictor_hidden=16, sim_target=sim_target)  # fmt: skip
    torch.manual_seed(0)
    return Videosaur(cfg, feat_dim=6, n_patches=4)


def test_the_similarity_target_comes_from_the_keys_and_the_rest_from_the_features():
    clip = torch.randn(2, 3, 4, 6 + 5)  # (B, T, N, D + Dk)
    model = _videosaur("keys")
    out = model(clip)
    torch.testing.assert_close(out["similar"], clip[..., 6:])
    torch.testing.assert_close(out["target"], model.normalize(clip[..., :6]))
    loss, logs = model.loss(clip)
    want = -(similarity_target(clip[..., 6:], 0.075) * out["affinity_logits"][:, :-1]
             .log_softmax(-1)).sum(-1).mean()  # fmt: skip
    assert logs["timesim"] == pytest.approx(float(want.detach()), rel=1e-5)
    other_keys = torch.cat([clip[..., :6], torch.randn(2, 3, 4, 5)], dim=-1)
    assert model.loss(other_keys)[1]["timesim"] != pytest.approx(logs["timesim"])
    assert model.loss(other_keys)[1]["mse"] == pytest.approx(logs["mse"])  # features unchanged
    features_only = _videosaur("features")
    assert features_only.loss(clip)[1]["mse"] == pytest.approx(logs["mse"])
    with pytest.raises(InputError, match="attention keys"):
        model.loss(clip[..., :6])


def test_streaming_steps_ignore_the_keys():
    model = _videosaur("keys")
    frame = torch.randn(2, 4, 11)
    a = model.step(frame, None, torch.Generator().manual_seed(0))
    b = model.step(frame[..., :6], None, torch.Generator().manual_seed(0))
    torch.testing.assert_close(a["slots"], b["slots"])


def test_pretraining_with_keys_runs_end_to_end(tiny_store, tmp_path, monkeypatch):
    import pipeline.slots.pretrain as pretrain_module

    real = pretrain_module.build_backbone
    widths: list[int] = []

    def random_backbone(*args, **kwargs):
        backbone = real(*args, **kwargs, random_init=True)
        widths.append(backbone.width)
        return backbone

    monkeypatch.setattr(pretrain_module, "build_backbone", random_backbone)
    cfg = PretrainConfig(model="videosaur", backbone="dinov2_vitb14", feature_stride=14,
                         image_size=28, backbone_final_norm=False, target_norm="none",
                         sim_target="keys", sim_threshold=0.0, n_slots=3, slot_dim=8,
                         feature_dim=8, decoder_hidden=16, predictor_hidden=16, steps=4,
                         warmup_steps=1, log_every=2, batch_size=2, eval_frames=4,
                         score_every=2)  # fmt: skip
    pretrain_module.pretrain(cfg, tmp_path / "model", tiny_store, tmp_path / "cache",
                             progress=False)  # fmt: skip
    assert widths == [1536]
    curve = json.loads((tmp_path / "model" / "loss.json").read_text())
    assert [row["step"] for row in curve] == [2, 4] and all(r["timesim"] > 0 for r in curve)
    (npy,) = [p for p in (tmp_path / "cache").glob("*.npy") if "-views-" not in p.name]
    assert np.load(npy, mmap_mode="r").shape[-1] == 1536


@pytest.mark.parametrize(
    "section, match",
    [
        ({"model": "dinosaur", "sim_target": "keys"}, "VIDEOSAUR"),
        ({"model": "videosaur", "sim_target": "keys"}, "no attention keys|has none"),
        ({"model": "videosaur", "sim_target": "kes"}, "'features' or 'keys'"),
    ],
)
def test_keys_where_there_are_none_are_refused(section, match):
    with pytest.raises(InputError, match=match):
        PretrainConfig(**section)
