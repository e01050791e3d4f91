"""Every registered policy network, one contract: shapes for every kind, a loss that trains,
checkpoints that load bit-exact with their type, and the runner; then ACT against LeRobot's own."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from pipeline.errors import ConfigError, InputError
from pipeline.policies.checkpoint import PolicyBundle, load_checkpoint, save_checkpoint
from pipeline.policies.config import ActConfig, BakuConfig, TrainConfig
from pipeline.policies.normalize import Normalizer
from pipeline.policies.registry import POLICIES, policy_for
from pipeline.policies.runner import PolicyRunner

KINDS = {"global": (1, 32), "dense": (9, 16), "slots": (5, 24), "blind": (0, 0)}
SHAPES = dict(proprio_dim=4, text_dim=8, action_dim=3)
SMALL = {
    "baku": dict(history=3, chunk=4, width=32, layers=2, heads=4, head_hidden=32, dropout=0.0),
    "act": dict(chunk_size=4, n_action_steps=4, dim_model=32, n_heads=4, dim_feedforward=64,
                n_encoder_layers=2, n_vae_encoder_layers=1, latent_dim=8, dropout=0.0),
}  # fmt: skip


def small(policy: str, kind: str, views: int = 2, **kw) -> BakuConfig | ActConfig:
    n, d = KINDS[kind]
    config_class = POLICIES.get(policy)[0]
    views = views if kind != "blind" else 0
    return config_class(kind=kind, views=views, tokens=n, token_dim=d, **SHAPES,
                        **{**SMALL[policy], **kw})  # fmt: skip


def batch_for(cfg, b: int = 6, seed: int = 0) -> dict[str, torch.Tensor]:
    """A training batch as `BatchSampler` makes it: (B, H, ...) with a chunk mask."""
    g = torch.Generator().manual_seed(seed)
    out = {
        "proprio": torch.randn(b, cfg.history, cfg.proprio_dim, generator=g),
        "task": torch.randn(b, cfg.text_dim, generator=g),
        "target": torch.randn(b, cfg.history, cfg.chunk, cfg.action_dim, generator=g),
        "valid": torch.ones(b, cfg.history, cfg.chunk, dtype=torch.bool),
    }
    out["valid"][0, :, -1] = False  # the end of an episode
    if cfg.kind != "blind":
        out["tokens"] = torch.randn(
            b, cfg.history, cfg.views, cfg.tokens, cfg.token_dim, generator=g
        )
    return out


def bundle_for(cfg) -> PolicyBundle:
    torch.manual_seed(0)
    return PolicyBundle(
        policy_for(cfg).eval(),
        Normalizer(np.zeros(4, np.float32), np.ones(4, np.float32)),
        Normalizer(np.full(3, 0.5, np.float32), np.full(3, 2.0, np.float32)),
        ["open the drawer", "press the button"],
        np.random.default_rng(0).normal(size=(2, 8)).astype(np.float32),
        {"name": "enc", "kind": cfg.kind, "token_shape": [cfg.tokens, cfg.token_dim],
         "weights_sha256": "abc"},
        {"step": 1},
    )  # fmt: skip


@pytest.mark.parametrize("policy", POLICIES.names())
@pytest.mark.parametrize("kind", list(KINDS))
def test_forward_and_loss_for_every_kind(policy, kind):
    cfg = small(policy, kind)
    model = policy_for(cfg)
    assert model.policy_type == policy
    batch = batch_for(cfg)
    out = model.eval()(batch.get("tokens"), batch["proprio"], batch["task"])
    assert out.shape == (6, cfg.history, cfg.chunk, cfg.action_dim)
    model.train().loss(batch).backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert grads and all(g is not None and torch.isfinite(g).all() for g in grads)


@pytest.mark.parametrize("policy", POLICIES.names())
def test_loss_fits_a_tiny_batch(policy):
    torch.manual_seed(0)
    cfg = small(policy, "slots")
    model = policy_for(cfg).train()
    batch = batch_for(cfg, b=8)
    optim = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(200):
        loss = model.loss(batch)
        losses.append(loss.item())
        optim.zero_grad()
        loss.backward()
        optim.step()
    assert np.mean(losses[-10:]) < 0.2 * losses[0]


@pytest.mark.parametrize("policy", POLICIES.names())
@pytest.mark.parametrize("kind", ["dense", "blind"])
def test_checkpoint_round_trip_keeps_the_type_and_every_bit(tmp_path, policy, kind):
    cfg = small(policy, kind)
    bundle = bundle_for(cfg)
    save_checkpoint(tmp_path / "ckpt", bundle)
    loaded = load_checkpoint(tmp_path / "ckpt")
    assert type(loaded.model) is type(bundle.model) and loaded.model.cfg == cfg
    for (k, a), (_, b) in zip(
        bundle.model.state_dict().items(), loaded.model.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), k
    batch = batch_for(cfg)
    x = (batch.get("tokens"), batch["proprio"], batch["task"])
    assert torch.equal(bundle.model(*x), loaded.model(*x))


@pytest.mark.parametrize("policy", POLICIES.names())
def test_runner_acts_with_every_policy(policy):
    cfg = small(policy, "global", views=1)
    runner = PolicyRunner(bundle_for(cfg))
    runner.reset(2)
    rng = np.random.default_rng(0)
    tasks = ["open the drawer", "press the button"]
    for _ in range(6):
        action = runner.act(rng.normal(size=(2, 1, 1, 32)), rng.normal(size=(2, 4)), tasks)
        assert action.shape == (2, 3) and np.isfinite(action).all()


def test_act_runs_its_chunk_open_loop_for_n_action_steps():
    """Without temporal ensembling ACT is called every `n_action_steps` and its chunk's actions
    are executed in order; an env that restarts calls at once."""
    cfg = small("act", "global", views=1, chunk_size=5, n_action_steps=3)
    bundle = bundle_for(cfg)
    calls = []
    model = bundle.model
    forward = model.forward

    def counted(tokens, proprio, task):
        out = forward(tokens, proprio, task)
        calls.append((len(proprio), out[:, -1].clone()))
        return out

    model.forward = counted
    runner = PolicyRunner(bundle)  # evaluate.aggregate does not apply: ACT has its own setting
    runner.reset(1)
    rng = np.random.default_rng(0)
    task = ["press the button"]
    acts = [runner.act(rng.normal(size=(1, 1, 1, 32)), rng.normal(size=(1, 4)), task)
            for _ in range(7)]  # fmt: skip
    assert len(calls) == 3  # steps 0, 3 and 6
    first = bundle.action_norm.inverse(calls[0][1][0].numpy())
    np.testing.assert_allclose(np.concatenate(acts[:3]), first[:3], rtol=1e-6)
    runner.restart([0])
    runner.act(rng.normal(size=(1, 1, 1, 32)), rng.normal(size=(1, 4)), ["press the button"])
    assert len(calls) == 4


def test_act_temporal_ensembling_calls_every_step():
    cfg = small("act", "blind", chunk_size=4, n_action_steps=1, temporal_ensemble_coeff=0.01)
    runner = PolicyRunner(bundle_for(cfg))
    assert runner.aggregate and runner.replan_every == 1
    assert not PolicyRunner(bundle_for(cfg), aggregate=False).aggregate


def test_act_is_lerobots_network_with_token_inputs():
    """The network is LeRobot's `ACT`, its ResNet gone; its loss is `ACTPolicy.forward`'s on the
    same batch and the same VAE draw."""
    from lerobot.policies.act.modeling_act import ACT, ACTPolicy

    from pipeline.policies.act import IMAGE, lerobot_config

    cfg = small("act", "dense", views=2)
    model = policy_for(cfg).train()
    assert isinstance(model.act, ACT) and not any("layer4" in k for k in model.state_dict())
    batch = batch_for(cfg)
    torch.manual_seed(3)
    ours = model.loss(batch)
    reference = ACTPolicy(lerobot_config(cfg))
    reference.model = model.act
    inputs = model.inputs(batch["tokens"], batch["proprio"], batch["task"])
    inputs[IMAGE] = inputs.pop("observation.images")[0]
    inputs["action"], inputs["action_is_pad"] = batch["target"][:, -1], ~batch["valid"][:, -1]
    torch.manual_seed(3)
    theirs, parts = reference.train().forward(inputs)
    torch.testing.assert_close(ours, theirs)
    assert parts["kld_loss"] > 0


def test_act_views_sit_side_by_side_in_the_feature_map():
    cfg = small("act", "dense", views=2)
    model = policy_for(cfg)
    tokens = torch.arange(2 * 9 * 16, dtype=torch.float32).view(1, 1, 2, 9, 16)
    grid = model.inputs(tokens, torch.zeros(1, 1, 4), torch.zeros(1, 8))["observation.images"][0]
    assert grid.shape == (1, 16, 3, 6)
    torch.testing.assert_close(grid[0, :, 1, 4], tokens[0, 0, 1, 3 * 1 + 1])  # view 1, row 1, col 1


def test_act_settings_are_checked():
    with pytest.raises(InputError, match="n_action_steps .* at most"):
        small("act", "global", chunk_size=4, n_action_steps=5)
    with pytest.raises(InputError, match="temporal_ensemble_coeff needs"):
        small("act", "global", n_action_steps=4, temporal_ensemble_coeff=0.01)
    from pipeline.mapping import from_mapping

    with pytest.raises(ConfigError, match="policy"):
        from_mapping(TrainConfig, {"policy": "diffusion"}, where="train")
    section = {"policy": "act", "act": {"chunk_size": 20, "n_action_steps": 10}}
    train = from_mapping(TrainConfig, section, where="train")
    assert train.act.chunk_size == 20 and dataclasses.asdict(train)["act"]["dim_model"] == 512
