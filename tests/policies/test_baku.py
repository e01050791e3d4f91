"""The BAKU-style policy: shapes for every kind, causality, save/load, overfitting, the runner."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.errors import InputError
from pipeline.policies.baku import BakuConfig, BakuPolicy, masked_mse
from pipeline.policies.checkpoint import PolicyBundle, load_checkpoint, save_checkpoint
from pipeline.policies.normalize import Normalizer
from pipeline.policies.runner import PolicyRunner
from tests.policies.test_policies import bundle_for

KINDS = {"global": (1, 32), "dense": (9, 16), "slots": (5, 24), "blind": (0, 0)}


def small(kind: str, views: int = 2, **kw) -> BakuConfig:
    n, d = KINDS[kind]
    base = dict(
        kind=kind,
        views=views if kind != "blind" else 0,
        tokens=n,
        token_dim=d,
        proprio_dim=4,
        text_dim=8,
        action_dim=3,
        history=3,
        chunk=4,
        width=32,
        layers=2,
        heads=4,
        head_hidden=32,
        dropout=0.0,
    )
    return BakuConfig(**{**base, **kw})


def inputs(cfg: BakuConfig, b: int = 5, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    tokens = None
    if cfg.kind != "blind":
        tokens = torch.randn(b, cfg.history, cfg.views, cfg.tokens, cfg.token_dim, generator=g)
    return (
        tokens,
        torch.randn(b, cfg.history, cfg.proprio_dim, generator=g),
        torch.randn(b, cfg.text_dim, generator=g),
    )


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("views", [1, 3])
def test_forward_backward(kind, views):
    cfg = small(kind, views)
    model = BakuPolicy(cfg)
    out = model(*inputs(cfg))
    assert out.shape == (5, cfg.history, cfg.chunk, cfg.action_dim)
    out.pow(2).mean().backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)


@pytest.mark.parametrize("kind", ["global", "dense", "slots"])
def test_later_steps_cannot_change_earlier_outputs(kind):
    cfg = small(kind)
    model = BakuPolicy(cfg).eval()
    tokens, proprio, task = inputs(cfg)
    base = model(tokens, proprio, task)
    tokens2, proprio2 = tokens.clone(), proprio.clone()
    tokens2[:, -1] += 10.0
    proprio2[:, -1] -= 5.0
    changed = model(tokens2, proprio2, task)
    torch.testing.assert_close(changed[:, :-1], base[:, :-1])
    assert not torch.allclose(changed[:, -1], base[:, -1])


@pytest.mark.parametrize("kind", list(KINDS))
def test_save_load_bit_exact(tmp_path, kind):
    cfg = small(kind)
    bundle = bundle_for(cfg)
    save_checkpoint(tmp_path / "ckpt", bundle)
    loaded = load_checkpoint(tmp_path / "ckpt")
    for (k, a), (_, b) in zip(
        bundle.model.state_dict().items(), loaded.model.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), k
    x = inputs(cfg)
    assert torch.equal(bundle.model(*x), loaded.model(*x))
    np.testing.assert_array_equal(loaded.action_norm.std, bundle.action_norm.std)
    assert loaded.instructions == bundle.instructions and loaded.encoder == bundle.encoder


def test_checkpoint_refuses_other_features():
    bundle = bundle_for(small("dense"))
    good = dict(bundle.encoder)
    bundle.check_features(good)
    for key, value in [
        ("kind", "slots"),
        ("token_shape", [16, 16]),
        ("name", "other"),
        ("weights_sha256", "x"),
    ]:
        with pytest.raises(ValueError, match=f"{key}="):
            bundle.check_features({**good, key: value})


def test_missing_checkpoint_is_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a policy checkpoint"):
        load_checkpoint(tmp_path / "none")


def test_overfits_a_tiny_dataset():
    torch.manual_seed(0)
    cfg = small("slots")
    model = BakuPolicy(cfg)
    tokens, proprio, task = inputs(cfg, b=8)
    target = torch.randn(8, cfg.history, cfg.chunk, cfg.action_dim)
    valid = torch.ones(8, cfg.history, cfg.chunk, dtype=torch.bool)
    optim = torch.optim.AdamW(model.parameters(), lr=3e-3)
    first = None
    for _ in range(300):
        loss = masked_mse(model(tokens, proprio, task), target, valid)
        first = first if first is not None else loss.item()
        optim.zero_grad()
        loss.backward()
        optim.step()
    assert loss.item() < 0.05 * first


def test_masked_loss_ignores_invalid_entries():
    pred, target = torch.zeros(1, 1, 2, 1), torch.tensor([[[[1.0], [100.0]]]])
    valid = torch.tensor([[[True, False]]])
    assert masked_mse(pred, target, valid).item() == pytest.approx(1.0)


def test_runner_history_reset_and_aggregation():
    cfg = small("global", views=1)
    runner = PolicyRunner(bundle_for(cfg))
    runner.reset(2)
    rng = np.random.default_rng(0)
    obs = [
        (
            rng.normal(size=(2, 1, 1, 32)).astype(np.float32),
            rng.normal(size=(2, 4)).astype(np.float32),
        )
        for _ in range(5)
    ]
    tasks = ["open the drawer", "press the button"]
    first = [runner.act(t, p, tasks) for t, p in obs]
    assert first[0].shape == (2, 3)
    runner.reset(2)
    assert runner._fresh.all() and not runner._filled.any()
    again = [runner.act(t, p, tasks) for t, p in obs]
    for a, b in zip(first, again, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)  # reset forgets everything
    plain = PolicyRunner(bundle_for(cfg), aggregate=False)
    plain.reset(2)
    assert not np.allclose([plain.act(t, p, tasks) for t, p in obs][1], first[1])
    with pytest.raises(KeyError, match="not trained on"):
        runner.act(*obs[0], ["fly"] * 2)


def test_runner_envs_restart_and_act_on_their_own():
    """An env that starts a new episode acts as it would in a fresh runner, the others go on as
    if nothing happened, and acting for a subset gives those envs what acting for all gives."""
    cfg = small("global", views=1)
    bundle = bundle_for(cfg)
    rng = np.random.default_rng(1)
    tokens = rng.normal(size=(6, 3, 1, 1, 32)).astype(np.float32)  # (T, B, V, N, D)
    proprio = rng.normal(size=(6, 3, 4)).astype(np.float32)
    tasks = ["open the drawer", "press the button", "open the drawer"]
    together, apart = PolicyRunner(bundle), [PolicyRunner(bundle) for _ in range(3)]
    together.reset(3)
    for alone in apart:
        alone.reset(1)
    for t in range(6):
        if t == 3:  # env 1 starts over; envs 0 and 2 go on
            together.restart([1])
            apart[1].reset(1)
        envs = [0, 1, 2] if t % 2 == 0 else [2, 1]  # a subset, out of order, on odd steps
        got = together.act(tokens[t, envs], proprio[t, envs], [tasks[e] for e in envs], envs)
        for row, e in enumerate(envs):
            want = apart[e].act(tokens[t, [e]], proprio[t, [e]], [tasks[e]])
            np.testing.assert_allclose(got[row], want[0], rtol=1e-5, atol=1e-5)
    with pytest.raises(InputError, match="outside 0..2"):
        together.act(tokens[0, :1], proprio[0, :1], tasks[:1], [3])
    with pytest.raises(InputError, match="for 2 environments"):
        together.act(tokens[0], proprio[0], tasks, [0, 1])


def test_aggregation_weights_match_the_formula():
    cfg = small("blind", chunk=3)
    runner = PolicyRunner(bundle_for(cfg))
    runner.reset(1)
    chunks = [np.full((1, 3, 3), v, np.float32) for v in (1.0, 2.0, 3.0)]
    for c in chunks[:2]:
        runner._next(c, np.array([0]))
    got = runner._next(chunks[2], np.array([0]))
    w = np.exp(-0.01 * np.arange(3))
    np.testing.assert_allclose(got[0], np.full(3, (w * [1, 2, 3]).sum() / w.sum()), rtol=1e-6)


def test_token_standardisation_is_fitted_and_saved(tmp_path):
    cfg = small("slots", views=1)
    model = BakuPolicy(cfg).eval()
    rng = np.random.default_rng(0)
    tokens = (rng.normal(3.0, 0.05, (50, 1, *KINDS["slots"])) + np.arange(24)).astype(np.float16)
    frames = np.arange(0, 50, 2)
    model.fit_token_stats(tokens, frames)
    expected = tokens[frames].astype(np.float64)
    torch.testing.assert_close(model.token_mean, torch.from_numpy(expected.mean(0)).float())
    torch.testing.assert_close(
        model.token_std, torch.from_numpy(np.maximum(expected.std(0), 1e-2)).float()
    )
    # tokens scaled and shifted by the fitted statistics reach the trunk as the raw ones reach
    # the same weights without statistics
    x = inputs(cfg)
    shifted = (x[0] * model.token_std + model.token_mean, *x[1:])
    plain = BakuPolicy(cfg).eval()
    weights = {k: v for k, v in model.state_dict().items() if not k.startswith("token_")}
    plain.load_state_dict(weights, strict=False)
    torch.testing.assert_close(model(*shifted), plain(*x), rtol=1e-4, atol=1e-4)
    bundle = PolicyBundle(
        model,
        Normalizer(np.zeros(4, np.float32), np.ones(4, np.float32)),
        Normalizer(np.zeros(3, np.float32), np.ones(3, np.float32)),
        ["a"],
        np.zeros((1, 8), np.float32),
        {},
        {},
    )
    save_checkpoint(tmp_path / "p", bundle)
    loaded = load_checkpoint(tmp_path / "p").model
    torch.testing.assert_close(loaded.token_mean, model.token_mean, rtol=0, atol=0)
    torch.testing.assert_close(loaded(*shifted), model(*shifted), rtol=0, atol=0)
