"""`bf16: auto | true | false`: bfloat16 only where the hardware has it, and the metrics say so."""

from __future__ import annotations

import json

import pytest
import torch
import yaml
from torch import nn

import pipeline.precision as precision
from pipeline.errors import ConfigError, InputError
from pipeline.mapping import from_mapping
from pipeline.slots.config import PretrainConfig
from pipeline.slots.train import train


@pytest.mark.parametrize("native", [False, True])
def test_auto_follows_the_hardware_and_explicit_settings_win(monkeypatch, native):
    monkeypatch.setattr(precision, "native_bf16", lambda device="cpu": native)
    assert precision.use_bf16("auto") is native
    assert precision.use_bf16(False) is False
    assert precision.use_bf16(True, warn=False) is True


def test_forcing_bf16_without_native_support_warns(monkeypatch, capsys):
    monkeypatch.setattr(precision, "native_bf16", lambda device="cpu": False)
    assert precision.use_bf16(True, what="slot pretraining") is True
    err = capsys.readouterr().err
    assert "bf16 autocast for slot pretraining" in err and "bf16: auto" in err
    precision.use_bf16("auto")
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("bad", ["yes", 1, None])
def test_other_values_are_refused(bad):
    with pytest.raises((InputError, ConfigError), match="bf16"):
        from_mapping(PretrainConfig, {"bf16": bad}, where="params.yaml:pretrain.x")
    with pytest.raises(InputError, match="true, false or 'auto'"):
        precision.use_bf16(bad)


def test_the_cpu_answer_matches_torchs_own_flags():
    flags = torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    assert precision.native_bf16("cpu") is bool(flags)
    assert precision.cpu_capability().startswith(torch.backends.cpu.get_cpu_capability())


class Probe(nn.Module):
    """Records whether each training step ran under CPU bfloat16 autocast."""

    def __init__(self) -> None:
        super().__init__()
        self.linear, self.autocast = nn.Linear(3, 1), []

    def loss(self, batch: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        self.autocast.append(torch.is_autocast_enabled("cpu"))
        error = self.linear(batch).float().pow(2).mean()
        return error, {"loss": error.item(), "mask_max": 0.0}


@pytest.mark.parametrize("native", [False, True])
def test_the_slot_training_loop_autocasts_only_where_auto_resolves_to_bf16(monkeypatch, native):
    monkeypatch.setattr(precision, "native_bf16", lambda device="cpu": native)
    model = Probe()
    cfg = PretrainConfig(model="dinosaur", steps=3, warmup_steps=1, log_every=1, bf16="auto")
    train(model, lambda n: torch.randn(n, 3), cfg, progress=False)
    assert model.autocast == [native] * 3


def test_pretrain_records_the_precision_that_ran(tiny_store, tmp_path, monkeypatch):
    from pipeline.slots.pretrain import pretrain

    monkeypatch.setattr(precision, "native_bf16", lambda device="cpu": False)
    section = {"image_size": 64, "steps": 2, "warmup_steps": 1, "log_every": 1, "batch_size": 2,
               "eval_frames": 4, "n_slots": 3, "decoder_hidden": 16, "crop_views": 0}  # fmt: skip
    cfg = from_mapping(PretrainConfig, section)
    assert cfg.bf16 == "auto"
    metrics = pretrain(cfg, tmp_path / "model", tiny_store, tmp_path / "cache", progress=False)
    assert metrics["bf16_setting"] == "auto" and metrics["precision"] == "float32"
    assert metrics["hardware"] == precision.cpu_capability()
    saved = json.loads((tmp_path / "model" / "config.json").read_text())
    assert saved["pretrain"]["bf16"] is False  # the checkpoint says what ran, not what was asked


def test_the_default_profile_pins_float32_so_its_numbers_do_not_depend_on_the_cpu():
    params = yaml.safe_load(open("params.yaml"))
    for name, section in params["pretrain"].items():
        assert from_mapping(PretrainConfig, section).bf16 is False, name


def test_a_bf16_encoder_without_native_support_warns_once(monkeypatch, capsys):
    import numpy as np

    from pipeline.encoders.base import EncoderOptions
    from pipeline.zoo import build_encoder

    monkeypatch.setattr(precision, "native_bf16", lambda device="cpu": False)
    options = EncoderOptions(image_size=32, dtype="bfloat16", random_init=True)
    encoder = build_encoder("efficientnet_lite0", options)
    frames = np.zeros((1, 32, 32, 3), np.uint8)
    for _ in range(2):
        assert np.isfinite(encoder.encode(frames)).all()
    assert capsys.readouterr().err.count("the efficientnet_lite0 encoder") == 1
