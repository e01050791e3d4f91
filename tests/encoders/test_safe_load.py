"""Checkpoints are read with weights_only=True: plain files load, files with other classes don't.

The R3M and VC-1 files are written here in their released layouts (R3M's `save_snapshot`, MAE's
`save_model`) from tiny tensors, and read through the encoders' own loading functions.
"""

from __future__ import annotations

import argparse
import os
import re
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from pipeline.encoders.families.r3m import r3m_state_dict
from pipeline.encoders.families.vc1 import vc1_state_dict
from pipeline.encoders.safe_load import MAE_ALLOW, load_checkpoint_file, plain_state
from pipeline.errors import InputError


@dataclass
class Payload:
    """A class no allow-list names."""

    note: str = "not a tensor"


class Runs:
    """Pickles as a call to `os.makedirs(path)`: what loading it with weights_only=False runs."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return os.makedirs, (self.path,)


def tiny_adamw_state() -> dict:
    """A real AdamW state dict after one step of a 2x2 linear layer."""
    layer = torch.nn.Linear(2, 2)
    optim = torch.optim.AdamW(layer.parameters(), lr=1e-3, betas=(0.9, 0.95))
    layer(torch.ones(1, 2)).sum().backward()
    optim.step()
    return optim.state_dict()


def r3m_snapshot() -> dict:
    """R3M's `save_snapshot` layout: {'r3m': the DataParallel state dict, 'global_step': n}."""
    state = OrderedDict(
        [
            ("module.convnet.conv1.weight", torch.randn(2, 3, 1, 1)),
            ("module.convnet.bn1.num_batches_tracked", torch.tensor(4)),
            ("module.convnet.fc.weight", torch.randn(3, 2)),
            ("module.lang_enc.weight", torch.zeros(1)),
        ]
    )
    return {"r3m": state, "global_step": 7}


def mae_checkpoint() -> dict:
    """MAE's `save_model` layout, as VC-1 was trained: weights, optimizer, scaler, argparse args."""
    model = {"cls_token": torch.randn(1, 1, 4), "mask_token": torch.zeros(1, 1, 4)}
    scaler = {"scale": 65536.0, "growth_factor": 2.0, "backoff_factor": 0.5,
              "growth_interval": 2000, "_growth_tracker": 0}  # fmt: skip
    args = argparse.Namespace(model="mae_vit_base_patch16", blr=1e-3, lr=None, epochs=182,
                              output_dir="/checkpoint/run", distributed=True, gpu=0)  # fmt: skip
    return {"model": model, "optimizer": tiny_adamw_state(), "epoch": 181, "scaler": scaler,
            "args": args}  # fmt: skip


def test_plain_file_loads(tmp_path):
    path = tmp_path / "plain.pt"
    torch.save({"w": torch.arange(3), "step": 2, "names": ["a"], "pair": (1.5, None)}, path)
    loaded = load_checkpoint_file(path)
    assert torch.equal(loaded["w"], torch.arange(3))
    assert loaded["step"] == 2 and loaded["names"] == ["a"] and loaded["pair"] == (1.5, None)


def test_arbitrary_class_is_refused_naming_it(tmp_path):
    path = tmp_path / "odd.pt"
    torch.save({"w": torch.zeros(2), "extra": Payload()}, path)
    with pytest.raises(InputError) as info:
        load_checkpoint_file(path)
    message = str(info.value)
    assert str(path) in message and "not trusted" in message
    assert re.search(r"\btest_safe_load\.Payload\b", message)


def test_a_class_outside_the_given_allow_list_is_refused(tmp_path):
    path = tmp_path / "odd.pt"
    torch.save({"args": argparse.Namespace(lr=1.0), "extra": Payload()}, path)
    with pytest.raises(InputError, match=r"Payload.*argparse\.Namespace"):
        load_checkpoint_file(path, allow=MAE_ALLOW)


def test_the_allow_list_is_needed_and_enough(tmp_path):
    path = tmp_path / "args.pt"
    torch.save({"args": argparse.Namespace(lr=1.0, name="run")}, path)
    with pytest.raises(InputError, match=r"argparse\.Namespace"):
        load_checkpoint_file(path)
    assert load_checkpoint_file(path, allow=MAE_ALLOW)["args"] == argparse.Namespace(
        lr=1.0, name="run"
    )


def test_a_file_that_would_run_code_is_refused_without_running_it(tmp_path):
    path, marker = tmp_path / "runs.pt", tmp_path / "ran"
    torch.save({"w": torch.zeros(1), "x": Runs(str(marker))}, path)
    with pytest.raises(InputError, match="makedirs.*not trusted"):
        load_checkpoint_file(path)
    assert not marker.exists()


def test_plain_state_loads_with_no_allow_list(tmp_path):
    state = {"lr": np.float64(1e-3), "step": np.int64(3), "rng": np.arange(4),
             "groups": [{"betas": (np.float32(0.9), 0.95)}]}  # fmt: skip
    path = tmp_path / "numpy.pt"
    torch.save(state, path)
    with pytest.raises(InputError, match="numpy"):
        load_checkpoint_file(path)
    torch.save(plain_state(state), path)
    loaded = torch.load(path, weights_only=True)
    assert loaded["lr"] == 1e-3 and type(loaded["lr"]) is float and loaded["step"] == 3
    assert torch.equal(loaded["rng"], torch.arange(4))
    assert loaded["groups"][0]["betas"] == (pytest.approx(0.9), 0.95)


def test_r3m_snapshot_loads_with_weights_only(tmp_path):
    path = tmp_path / "model.pt"
    ckpt = r3m_snapshot()
    torch.save(ckpt, path)
    state = r3m_state_dict(str(path))
    assert set(state) == {"conv1.weight", "bn1.num_batches_tracked"}
    assert torch.equal(state["conv1.weight"], ckpt["r3m"]["module.convnet.conv1.weight"])


def test_r3m_file_with_another_class_is_refused(tmp_path):
    path = tmp_path / "model.pt"
    torch.save({**r3m_snapshot(), "config": Payload()}, path)
    with pytest.raises(InputError, match="Payload.*not trusted"):
        r3m_state_dict(str(path))


def test_vc1_training_checkpoint_loads_with_weights_only(tmp_path):
    path = tmp_path / "vc1_vitb.pth"
    ckpt = mae_checkpoint()
    torch.save(ckpt, path)
    state = vc1_state_dict(str(path))
    assert set(state) == {"cls_token", "mask_token"}
    assert torch.equal(state["cls_token"], ckpt["model"]["cls_token"])


def test_vc1_file_with_another_class_is_refused(tmp_path):
    path = tmp_path / "vc1_vitb.pth"
    torch.save({**mae_checkpoint(), "extra": Payload()}, path)
    with pytest.raises(InputError, match="Payload.*not trusted"):
        vc1_state_dict(str(path))
