"""The train stage on a real tiny store: outputs, resume, NaN stop, instruction embeddings."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from pipeline.config import Params, TrainConfig
from pipeline.demos.reader import DemoStore
from pipeline.encoders.base import EncoderOptions
from pipeline.features.encode import encode_store
from pipeline.features.reader import FeatureStore
from pipeline.policies import train as train_module
from pipeline.policies.act import ActPolicy
from pipeline.policies.baku import BakuPolicy
from pipeline.policies.checkpoint import load_checkpoint
from pipeline.policies.config import ActArch
from pipeline.policies.fit import fit_policy
from pipeline.policies.text import embed_instructions
from pipeline.zoo import build_encoder
from tests.policies.interrupt import interrupt_after

OPTIONS = EncoderOptions(image_size=64)
TRAIN = TrainConfig(
    steps=30,
    batch_size=16,
    width=32,
    layers=1,
    heads=2,
    head_hidden=32,
    eval_every=10,
    checkpoint_every=10,
    val_fraction=0.25,
    history=2,
    chunk=4,
)


@pytest.fixture(scope="module")
def features(tiny_store, tmp_path_factory):
    out = tmp_path_factory.mktemp("features") / "efficientnet_lite0.zarr"
    encoder = build_encoder("efficientnet_lite0", OPTIONS)
    encode_store(DemoStore(tiny_store), encoder, OPTIONS, out, progress=False)
    return out


def params(**train) -> Params:
    return Params(
        encoders={"efficientnet_lite0": OPTIONS}, train=dataclasses.replace(TRAIN, **train)
    )


def test_train_writes_a_loadable_policy(tiny_store, features, tmp_path):
    out = tmp_path / "p"
    metrics = fit_policy(
        params(), "efficientnet_lite0", 0, tiny_store, features, out, progress=False
    )
    assert (
        metrics["steps"] == 30 and np.isfinite(metrics["val_loss"]) and metrics["val_episodes"] == 2
    )
    bundle = load_checkpoint(out / "policy")
    assert bundle.encoder["kind"] == "global" and bundle.model.cfg.views == 2
    assert len(bundle.instructions) == 2 and bundle.task_embeddings.shape == (2, 384)
    log = (out / "log.csv").read_text().splitlines()
    assert log[0] == "step,train_loss,val_loss" and len(log) == 31
    assert not (tmp_path / ".p.resume").exists()
    with pytest.raises(FileExistsError):
        fit_policy(params(), "efficientnet_lite0", 0, tiny_store, features, out, progress=False)


def test_blind_policy_needs_no_features(tiny_store, tmp_path):
    metrics = fit_policy(
        params(steps=10), "blind", 0, tiny_store, None, tmp_path / "b", progress=False
    )
    assert load_checkpoint(tmp_path / "b" / "policy").model.cfg.kind == "blind"
    assert metrics["encoder"] == "blind"


def test_interrupted_training_resumes(tiny_store, features, tmp_path, monkeypatch):
    whole = tmp_path / "whole"
    fit_policy(params(), "efficientnet_lite0", 0, tiny_store, features, whole, progress=False)
    cut = tmp_path / "cut"
    real = BakuPolicy.loss
    # 25 train steps plus the validation passes so far
    monkeypatch.setattr(BakuPolicy, "loss", interrupt_after(real, 25 + 3 * 1))
    with pytest.raises(KeyboardInterrupt):
        fit_policy(params(), "efficientnet_lite0", 0, tiny_store, features, cut, progress=False)
    assert (tmp_path / ".cut.resume" / "last").exists() and not (cut / "policy").exists()
    monkeypatch.setattr(BakuPolicy, "loss", real)
    fit_policy(params(), "efficientnet_lite0", 0, tiny_store, features, cut, progress=False)
    a, b = load_checkpoint(whole / "policy").model, load_checkpoint(cut / "policy").model
    for (k, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        torch.testing.assert_close(x, y, msg=k)


@pytest.mark.parametrize("changed", ["features", "code"])
def test_a_changed_input_restarts_training_and_says_why(
    tiny_store, features, tmp_path, monkeypatch, capsys, changed
):
    """Interrupted, then re-encoded (or the code changed): the saved state is not resumed."""
    cut = tmp_path / "cut"
    real = BakuPolicy.loss
    monkeypatch.setattr(BakuPolicy, "loss", interrupt_after(real, 25 + 3 * 1))
    with pytest.raises(KeyboardInterrupt):
        fit_policy(params(), "efficientnet_lite0", 0, tiny_store, features, cut, progress=False)
    monkeypatch.setattr(BakuPolicy, "loss", real)
    if changed == "features":
        monkeypatch.setattr(FeatureStore, "fingerprint", property(lambda self: "re-encoded"))
    else:
        monkeypatch.setattr(train_module, "code_digest", lambda: "edited")
    seen = []
    monkeypatch.setattr(train_module, "_read_log", lambda path: seen.append(path) or [])
    capsys.readouterr()
    fit_policy(params(), "efficientnet_lite0", 0, tiny_store, features, cut, progress=False)
    assert f"train: not resuming {tmp_path / '.cut.resume' / 'last'}: {changed} changed" in (
        capsys.readouterr().err
    )
    assert not seen  # the saved log was never read back: training began at step 0


def test_bf16_autocasts_the_training_steps_only_and_saves_float32_weights(
    tiny_store, features, tmp_path, monkeypatch
):
    real, autocast = BakuPolicy.loss, []

    def loss(self, batch):
        autocast.append((self.training, torch.is_autocast_enabled("cpu")))
        return real(self, batch)

    monkeypatch.setattr(BakuPolicy, "loss", loss)
    runs = {}
    for bf16 in (False, True):
        autocast.clear()
        out = tmp_path / f"bf16-{bf16}"
        runs[bf16] = fit_policy(
            params(bf16=bf16), "efficientnet_lite0", 0, tiny_store, features, out, progress=False
        )
        training = {on for train, on in autocast if train}
        validation = {on for train, on in autocast if not train}
        assert training == {bf16} and validation == {False}
    a, b = (load_checkpoint(tmp_path / f"bf16-{x}" / "policy").model for x in (False, True))
    assert all(v.dtype == torch.float32 for v in b.state_dict().values() if v.is_floating_point())
    assert any(not torch.equal(x, y) for x, y in zip(a.parameters(), b.parameters(), strict=True))
    assert runs[True]["val_loss"] == pytest.approx(runs[False]["val_loss"], rel=0.1)


def test_nan_loss_stops_and_keeps_last_good_checkpoint(tiny_store, features, tmp_path, monkeypatch):
    real = BakuPolicy.loss
    calls = {"n": 0}

    def nan_after_15(*args):
        calls["n"] += 1
        value = real(*args)
        return value * float("nan") if calls["n"] > 16 else value

    monkeypatch.setattr(BakuPolicy, "loss", nan_after_15)
    with pytest.raises(train_module.NonFiniteLoss, match="last good checkpoint"):
        fit_policy(
            params(), "efficientnet_lite0", 0, tiny_store, features, tmp_path / "n", progress=False
        )
    last = load_checkpoint(tmp_path / ".n.resume" / "last")
    assert last.meta["step"] == 10
    assert all(torch.isfinite(p).all() for p in last.model.parameters())


def test_wrong_feature_store_is_refused(tiny_store, features, tmp_path):
    from pipeline.storage import StoreError

    with pytest.raises(
        StoreError, match="name='efficientnet_lite0', but 'efficientnet_lite0_dense'"
    ):
        fit_policy(
            Params(encoders={"efficientnet_lite0_dense": OPTIONS}, train=TRAIN),
            "efficientnet_lite0_dense",
            0,
            tiny_store,
            features,
            tmp_path / "w",
            progress=False,
        )
    with pytest.raises(ValueError, match="neither under `encoders:`"):
        fit_policy(params(), "resnet50", 0, tiny_store, features, tmp_path / "w", progress=False)


def test_instruction_embeddings_are_real_sentence_embeddings():
    e = embed_instructions(
        ["open the drawer", "pull the drawer open", "hammer the screw into the wall"]
    )
    assert e.shape == (3, 384)
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, rtol=1e-5)
    assert e[0] @ e[1] > e[0] @ e[2] + 0.2  # paraphrases are closer than other tasks


ACT = ActArch(chunk_size=4, n_action_steps=1, temporal_ensemble_coeff=0.01, dim_model=32,
              n_heads=2, dim_feedforward=64, n_encoder_layers=1, n_vae_encoder_layers=1,
              latent_dim=8)  # fmt: skip


def test_act_trains_through_the_same_stage_and_resumes_exactly(
    tiny_store, features, tmp_path, monkeypatch
):
    """`train.policy: act` trains LeRobot's ACT from the same feature store; its VAE draws
    depend on (seed, step) only, so an interrupted run resumes to the same weights."""
    act = params(policy="act", act=ACT)
    whole = tmp_path / "whole"
    metrics = fit_policy(act, "efficientnet_lite0", 0, tiny_store, features, whole, progress=False)
    assert metrics["policy"] == "act" and np.isfinite(metrics["val_loss"])
    bundle = load_checkpoint(whole / "policy")
    assert isinstance(bundle.model, ActPolicy) and bundle.model.cfg.chunk_size == 4
    real = ActPolicy.loss
    # 14 train steps and one validation pass
    monkeypatch.setattr(ActPolicy, "loss", interrupt_after(real, 14 + 1))
    cut = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        fit_policy(act, "efficientnet_lite0", 0, tiny_store, features, cut, progress=False)
    monkeypatch.setattr(ActPolicy, "loss", real)
    fit_policy(act, "efficientnet_lite0", 0, tiny_store, features, cut, progress=False)
    b = load_checkpoint(cut / "policy").model
    for (k, x), (_, y) in zip(
        bundle.model.state_dict().items(), b.state_dict().items(), strict=True
    ):
        torch.testing.assert_close(x, y, msg=k)
