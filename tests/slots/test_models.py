"""Slot Attention, DINOSAUR and VIDEOSAUR: shapes, masks, symmetry, learning, checkpoints."""

from __future__ import annotations

import pytest
import torch

from pipeline.errors import InputError
from pipeline.slots.checkpoint import build_model, load_checkpoint, save_checkpoint
from pipeline.slots.config import PAPER, PretrainConfig, SlotArch
from pipeline.slots.dinosaur import Dinosaur
from pipeline.slots.slot_attention import SlotAttention
from pipeline.slots.videosaur import Videosaur, similarity_target

B, N, D, K, S = 3, 16, 12, 4, 32


MODELS = ["dinosaur", "videosaur", "videosaur-mlp", "videosaur-mlp-bounded"]
"""<model>[-<decoder>][-bounded]; `bounded`: predictor output normalised, no slot MLP."""


def small(model: str, **kw) -> PretrainConfig:
    name, *rest = model.split("-")
    decoder, flags = (rest[0] if rest else "auto"), rest[1:]
    if "bounded" in flags:
        kw = {"predictor_norm": True, "slot_mlp": False, **kw}
    kw = {"feature_dim": 16, **kw}
    return PretrainConfig(
        model=name,
        decoder=decoder,
        n_slots=K,
        slot_dim=S,
        decoder_hidden=32,
        predictor_hidden=32,
        steps=10,
        warmup_steps=1,
        **kw,
    )


@pytest.fixture
def features():
    return torch.randn(B, N, D, generator=torch.Generator().manual_seed(0))


@pytest.mark.parametrize("straight_through", [False, True])
def test_slot_attention_shapes_and_masks(features, straight_through):
    sa = SlotAttention(D, S, iters=3, straight_through=straight_through)
    out = sa(torch.randn(B, K, S), features)
    assert set(out) == {"slots", "masks"}
    assert out["slots"].shape == (B, K, S) and out["masks"].shape == (B, K, N)
    torch.testing.assert_close(out["masks"].sum(1), torch.ones(B, N))


def test_slot_attention_is_equivariant_to_permuting_initial_slots(features):
    torch.manual_seed(0)
    sa = SlotAttention(D, S, iters=3).eval()
    init = torch.randn(B, K, S)
    perm = torch.tensor([2, 0, 3, 1])
    out, out_perm = sa(init, features), sa(init[:, perm], features)
    torch.testing.assert_close(out_perm["slots"], out["slots"][:, perm], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out_perm["masks"], out["masks"][:, perm], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("model", MODELS)
def test_model_outputs(model):
    net = build_model(small(model), D, N)
    if model == "dinosaur":
        out = net(torch.randn(B, N, D))
        assert out["slots"].shape == (B, K, S) and out["reconstruction"].shape == (B, N, D)
        masks = out["decoder_masks"]
    else:
        out = net(torch.randn(B, 3, N, D))
        assert out["slots"].shape == (B, 3, K, S) and out["affinity_logits"].shape == (B, 3, N, N)
        masks = out["decoder_masks"]
        assert masks.shape == (B, 3, K, N)
    torch.testing.assert_close(masks.sum(-2), torch.ones(masks.shape[:-2] + (N,)))


@pytest.mark.parametrize("model", MODELS)
def test_a_few_steps_on_a_fixed_batch_lower_the_loss(model):
    torch.manual_seed(0)
    net = build_model(small(model), D, N)
    prototypes = torch.randn(3, D) * 2
    regions = torch.randint(3, (8, 1 if model == "dinosaur" else 3, N))
    batch = prototypes[regions] + 0.1 * torch.randn(*regions.shape, D)  # a few "objects" per frame
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    first = None
    for _ in range(30):
        loss, logs = net.loss(batch)
        first = first or logs
        opt.zero_grad()
        loss.backward()
        opt.step()
    last = net.loss(batch)[1]
    assert last["mse"] < 0.8 * first["mse"]
    assert (
        last["loss"] < 0.97 * first["loss"]
    )  # VIDEOSAUR's CE is bounded below by the target entropy
    assert {"loss", "mse", "mask_max"} <= set(logs)


@pytest.mark.parametrize("model", MODELS)
def test_checkpoint_round_trip_is_bit_exact(tmp_path, model):
    torch.manual_seed(0)
    cfg = small(model, init="random")
    net = build_model(cfg, D, N).eval()
    net.feature_mean.fill_(0.5)
    save_checkpoint(net, cfg, {"name": "test"}, tmp_path)
    again, cfg2, meta = load_checkpoint(tmp_path)
    assert cfg2 == cfg and meta["backbone"] == {"name": "test"}
    for (k, a), (k2, b) in zip(net.state_dict().items(), again.state_dict().items(), strict=False):
        assert k == k2 and torch.equal(a, b), k
    x = torch.randn(2, 3, N, D)
    g = lambda: torch.Generator().manual_seed(1)  # noqa: E731
    with torch.no_grad():
        a = net(x if model != "dinosaur" else x[:, 0], generator=g())
        b = again(x if model != "dinosaur" else x[:, 0], generator=g())
    assert torch.equal(a["slots"], b["slots"])


@pytest.mark.parametrize("model", ["dinosaur", "videosaur"])
@pytest.mark.parametrize("norm", ["patch", "channel_patch"])
def test_patch_norm_gives_every_patch_the_same_norm_and_survives_a_checkpoint(
    tmp_path, model, norm
):
    cfg = small(model, target_norm=norm)
    net = build_model(cfg, D, N)
    net.feature_std.fill_(2.0)
    x = torch.randn(2, N, D) * torch.linspace(0.1, 10, N)[None, :, None]
    norms = net.normalize(x).norm(dim=-1)
    assert torch.allclose(norms, torch.full_like(norms, D**0.5), atol=1e-4)
    save_checkpoint(net, cfg, {"name": "test"}, tmp_path)
    again, _, _ = load_checkpoint(tmp_path)
    assert torch.equal(again.normalize(x), net.normalize(x))
    plain = build_model(small(model), D, N)
    assert not torch.allclose(plain.normalize(x).norm(dim=-1), norms)


@pytest.mark.parametrize(
    "norm, channel, patch",
    [("none", False, False), ("channel", True, False), ("patch", False, True),
     ("channel_patch", True, True)],
)  # fmt: skip
def test_target_norm_names_which_normalisations_run(norm, channel, patch):
    cfg = small("dinosaur", target_norm=norm)
    assert (cfg.channel_norm, cfg.patch_norm) == (channel, patch)
    assert build_model(cfg, D, N).patch_norm is patch


@pytest.mark.parametrize("model", ["videosaur", "videosaur-mlp", "videosaur-mlp-bounded"])
def test_videosaur_frame_by_frame_equals_the_whole_clip(model):
    torch.manual_seed(0)
    net: Videosaur = build_model(small(model), D, N).eval()
    clip = torch.randn(2, 5, N, D)
    with torch.no_grad():
        whole = net(clip)
        state, slots = None, []
        for t in range(clip.shape[1]):
            out = net.step(clip[:, t], state)
            slots.append(out["slots"])
            state = out["predicted"]
    torch.testing.assert_close(torch.stack(slots, 1), whole["slots"], atol=0, rtol=0)


def test_predictor_norm_keeps_the_handed_over_slots_at_one_scale_over_a_long_episode():
    torch.manual_seed(0)
    net: Videosaur = build_model(small("videosaur-mlp", predictor_norm=True), D, N)
    with torch.no_grad():  # drive the recurrence hard: a constant push along one direction
        net.predictor.blocks[0].linear2.bias.fill_(10.0)
        state, handed, raw = None, [], []
        for _ in range(60):
            out = net.step(torch.randn(2, N, D), state)
            raw.append(net.predictor(out["slots"]).norm(dim=-1).max().item())
            state = out["predicted"]
            handed.append(state.norm(dim=-1))
    handed = torch.stack(handed)  # LayerNorm at its initial affine: every slot at norm sqrt(S)
    torch.testing.assert_close(handed, torch.full_like(handed, S**0.5), rtol=1e-3, atol=0)
    assert min(raw) > 5 * S**0.5  # what the predictor alone would hand over


def test_without_the_slot_mlp_slot_attention_has_no_mlp_weights():
    plain = SlotAttention(D, S)
    bare = SlotAttention(D, S, use_mlp=False)
    assert any(k.startswith("mlp.") for k in plain.state_dict())
    assert not any(k.startswith("mlp.") for k in bare.state_dict())
    slots = torch.randn(B, K, S)
    out = bare(slots, torch.randn(B, N, D))["slots"]
    assert out.shape == (B, K, S) and out.abs().max() <= max(1.0, slots.abs().max().item())


@pytest.mark.parametrize("norm_hidden", [False, True])
def test_the_gru_hidden_state_is_the_raw_or_the_normed_slots(norm_hidden):
    torch.manual_seed(0)
    attn = SlotAttention(D, S, use_mlp=False, norm_hidden=norm_hidden)
    slots, feats = torch.randn(B, K, S) * 3 + 1, torch.randn(B, N, D)
    with torch.no_grad():
        got, _ = attn.step(slots, attn.to_k(attn.norm_features(feats)),
                           attn.to_v(attn.norm_features(feats)))  # fmt: skip
        keys, values = attn.to_k(attn.norm_features(feats)), attn.to_v(attn.norm_features(feats))
        weights = (torch.einsum("bkc,bnc->bkn", attn.to_q(attn.norm_slots(slots)), keys)
                   * attn.scale).softmax(1) + attn.eps  # fmt: skip
        updates = torch.einsum("bkn,bnc->bkc", weights / weights.sum(-1, keepdim=True), values)
        hidden = attn.norm_slots(slots) if norm_hidden else slots
        want = attn.gru(updates.reshape(B * K, -1), hidden.reshape(B * K, S)).reshape(B, K, S)
    torch.testing.assert_close(got, want)


def test_videosaur_on_single_frames_is_feature_reconstruction_alone():
    torch.manual_seed(0)
    net = Videosaur(
        SlotArch(model="videosaur", n_slots=3, decoder="mlp", featrec_weight=2.0), 16, 9
    )
    loss, logs = net.loss(torch.randn(4, 1, 9, 16))
    assert torch.isfinite(loss) and logs["timesim"] == 0.0
    assert loss.item() == pytest.approx(2.0 * logs["mse"], rel=1e-6)
    loss.backward()
    assert net.corrector.to_q.weight.grad.abs().sum() > 0


def test_videosaur_runs_first_iters_on_the_first_frame_and_iters_after():
    torch.manual_seed(0)
    net: Videosaur = build_model(small("videosaur", iters=2, first_iters=3), D, N).eval()
    frames, init = torch.randn(2, 2, N, D), net.initializer(2)
    with torch.no_grad():
        first = net.step(frames[:, 0], init, first=True)
        later = net.step(frames[:, 1], first["predicted"])
        fed = [net.project(net.normalize(frames[:, t])) for t in range(2)]
        want_first = net.corrector(init, fed[0], 3)["slots"]
        want_later = net.corrector(first["predicted"], fed[1], 2)["slots"]
    torch.testing.assert_close(first["slots"], want_first, atol=0, rtol=0)
    torch.testing.assert_close(later["slots"], want_later, atol=0, rtol=0)
    assert not torch.allclose(want_first, net.corrector(init, fed[0], 2)["slots"])


def test_videosaur_loss_weighs_both_terms():
    torch.manual_seed(0)
    net = build_model(small("videosaur", sim_weight=0.1, featrec_weight=1.0), D, N)
    loss, logs = net.loss(torch.randn(2, 3, N, D))
    assert loss.item() == pytest.approx(0.1 * logs["timesim"] + logs["mse"], rel=1e-5)


def test_renderer_width_is_its_own_and_the_allocator_keeps_decoder_hidden():
    net = build_model(small("videosaur", renderer_hidden=48), D, N)
    widths = [
        m.out_features for m in net.decoder.renderer.modules() if isinstance(m, torch.nn.Linear)
    ]
    assert widths == [48, 48, 48] and net.decoder.output_transform.in_features == 48
    assert net.decoder.allocator.blocks[0].linear1.out_features == 32  # decoder_hidden


def test_mixer_norms_normalise_memory_queries_and_keys_only():
    torch.manual_seed(0)
    plain = build_model(small("videosaur"), D, N)
    normed = build_model(small("videosaur", mixer_norms=True), D, N)
    extra = set(normed.state_dict()) - set(plain.state_dict())
    assert extra == {
        f"decoder.norm_{n}.{p}" for n in ("memory", "q", "k") for p in ("weight", "bias")
    }
    normed.load_state_dict({**plain.state_dict(), **{k: normed.state_dict()[k] for k in extra}})
    slots = torch.randn(2, K, S)
    with torch.no_grad():
        out_plain, out_normed = plain.decoder(slots), normed.decoder(slots)
    assert not torch.allclose(out_plain["masks"], out_normed["masks"])
    torch.testing.assert_close(out_normed["masks"].sum(1), torch.ones(2, N))


def test_similarity_threshold_leaves_out_low_similarities_and_empty_rows_are_uniform():
    x = torch.zeros(1, 2, 3, 3)
    x[0, 1] = torch.eye(3)  # frame 1: the three axes
    x[0, 0] = torch.tensor([[1.0, -1.0, -1.0], [0.0, 1.0, 0.0], [-1.0, -1.0, -1.0]])
    target = similarity_target(x, 0.5, threshold=0.0)[0, 0]  # rows: frame-0 patches
    torch.testing.assert_close(target[0], torch.tensor([1.0, 0.0, 0.0]))  # below 0: left out
    assert (target[1] > 0).all()  # similarity 0 is kept
    torch.testing.assert_close(target[2], torch.full((3,), 1 / 3))  # none kept: uniform
    plain = similarity_target(x, 0.5)[0, 0]
    assert (plain > 0).all()  # the default leaves nothing out


def test_similarity_target_rows_are_distributions():
    target = similarity_target(torch.randn(2, 3, N, D), 0.1)
    assert target.shape == (2, 2, N, N)
    torch.testing.assert_close(target.sum(-1), torch.ones(2, 2, N))


def test_straight_through_reaches_learned_queries(features):
    net = Dinosaur(SlotArch(n_slots=K, slot_dim=S, init="learned", straight_through=True), D, N)
    net.loss(features)[0].backward()
    assert net.initializer.slots.grad is not None and net.initializer.slots.grad.abs().sum() > 0


@pytest.mark.parametrize(
    "bad,match",
    [
        ({"n_slots": 0}, "n_slots must be positive"),
        ({"holdout_fraction": 1.0}, "holdout_fraction"),
        ({"warmup_steps": 5000, "steps": 100}, "warmup_steps"),
        ({"backbone": "efficientnet_lite0", "feature_stride": 14}, "feature_stride"),
        ({"model": "videosaur", "clip_len": 1}, "clip_len"),
        ({"model": "dinosaur", "decoder": "slotmixer"}, "slotmixer"),
        ({"model": "dinosaur", "image_steps": 10}, "image_steps is VIDEOSAUR's"),
        ({"model": "videosaur", "image_steps": 2950, "steps": 3000}, "outlast warmup_steps"),
        ({"model": "videosaur", "image_steps": -1}, "image_steps"),
        ({"model": "videosaur", "clip_lr": 1e-4}, "only with image_steps"),
        ({"model": "dinosaur", "predictor_norm": True}, "has none"),
        ({"model": "dinosaur", "first_iters": 3}, "has neither"),
        ({"model": "dinosaur", "mixer_norms": True}, "has neither"),
        ({"model": "videosaur", "first_iters": -1}, "first_iters"),
        ({"model": "videosaur", "sim_weight": -0.1}, "sim_weight"),
        ({"model": "dinosaur", "renderer_hidden": 64}, "has neither"),
        ({"backbone_final_norm": False}, "is for the ViTs"),
        ({"model": "videosaur", "sim_target": "keys"}, "reads a ViT's attention keys"),
        ({"backbone": "dino_vitb16", "feature_stride": 14}, "feature_stride in \\[16\\]"),
        ({"model": "videosaur", "sim_threshold": 1.5}, "in \\[-1, 1\\]"),
        ({"model": "dinosaur", "sim_threshold": 0.0}, "has neither"),
        ({"n_slots": 4, "decoder_top_k": 5}, "decoder_top_k must be in \\[0, n_slots=4\\]"),
        ({"decoder_top_k": -1}, "decoder_top_k"),
        ({"model": "videosaur", "decoder_top_k": 2}, "set decoder: mlp"),
        ({"crop_flip": True}, "set crop_views > 0"),
    ],
)
def test_config_refuses_bad_values(bad, match):
    with pytest.raises(ValueError, match=match):
        PretrainConfig(**bad)


def test_paper_settings_and_unknown_keys():
    from pipeline.config import ConfigError, from_mapping

    assert (PAPER.n_slots, PAPER.slot_dim, PAPER.iters, PAPER.batch_size, PAPER.steps) == (
        10,
        128,
        3,
        128,
        100_000,
    )
    with pytest.raises(ConfigError, match="allowed keys"):
        from_mapping(PretrainConfig, {"n_slot": 3})
    cfg = from_mapping(
        PretrainConfig, {"sources": [{"path": "a", "weight": 2}], "model": "videosaur"}
    )
    assert cfg.sources[0].weight == 2.0 and cfg.frames_per_sample == 3


@pytest.mark.parametrize("model", MODELS)
def test_the_model_takes_its_config_whole(model):
    cfg = small(model)
    net = build_model(cfg, D, N)
    assert net.cfg is cfg and net.n_slots == cfg.n_slots and net.patch_norm is cfg.patch_norm
    assert net.initializer.dim == cfg.slot_dim


def test_kmeans_init_starts_each_slot_at_the_mean_of_its_cluster():
    """Two groups of patches, far apart: the initial slots are the two groups' projected means,
    and gradient reaches the input MLP through them."""
    from pipeline.slots.slot_attention import kmeans_init

    rng = torch.Generator().manual_seed(0)
    a, b = torch.randn(D, generator=rng), torch.randn(D, generator=rng)
    feats = torch.stack([a] * 5 + [b] * 3)[None] + 0.01 * torch.randn(1, 8, D, generator=rng)
    inputs = torch.randn(1, 8, S, generator=rng, requires_grad=True)
    slots = kmeans_init(feats, inputs, 2)
    assert slots.shape == (1, 2, S)
    means = {tuple(inputs[0, :5].mean(0).tolist()), tuple(inputs[0, 5:].mean(0).tolist())}
    assert {tuple(row.tolist()) for row in slots[0]} == means
    slots.sum().backward()
    assert inputs.grad is not None and inputs.grad.abs().sum() > 0


def test_dinosaur_with_kmeans_init_trains_and_refuses_what_it_cannot_do(features):
    cfg = small("dinosaur", init="kmeans", feature_dim=S)
    model = Dinosaur(cfg, D, N)
    loss, _ = model.loss(features)
    loss.backward()
    assert torch.isfinite(loss) and model.project.mlp.layers[1].weight.grad is not None
    with pytest.raises(InputError, match="model: dinosaur"):
        small("videosaur", init="kmeans", feature_dim=S)
    with pytest.raises(InputError, match="feature_dim"):
        small("dinosaur", init="kmeans")


@pytest.mark.parametrize("model", ["dinosaur", "videosaur-mlp"])
def test_top_k_decoding_keeps_the_decoder_masks_inside_the_grouping_top_k(model):
    torch.manual_seed(0)
    net = build_model(small(model, decoder_top_k=2), D, N)
    x = torch.randn(B, 2, N, D) if model.startswith("videosaur") else torch.randn(B, N, D)
    out = net(x)
    grouping, decoder = out["masks"], out["decoder_masks"]  # (.., K, N)
    chosen = grouping.topk(2, dim=-2).indices
    inside = torch.zeros_like(decoder, dtype=torch.bool).scatter_(-2, chosen, True)
    assert torch.all(decoder[~inside] == 0)
    assert torch.all(decoder[inside] > 0)
    torch.testing.assert_close(decoder.sum(-2), torch.ones_like(decoder.sum(-2)))
    loss, _ = net.loss(x[:, None] if model == "dinosaur" else x)
    loss.backward()
    assert net.decoder.mlp.layers[0].weight.grad.abs().sum() > 0


def test_top_k_of_every_slot_decodes_as_without_top_k(features):
    torch.manual_seed(0)
    full = build_model(small("dinosaur"), D, N)
    every = build_model(small("dinosaur", decoder_top_k=K), D, N)
    every.load_state_dict(full.state_dict())
    g = torch.Generator().manual_seed(1)
    a, b = full(features, generator=g), every(features, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(a["reconstruction"], b["reconstruction"])
    torch.testing.assert_close(a["decoder_masks"], b["decoder_masks"])
