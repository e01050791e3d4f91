"""The train stage's resumable optimizer file is plain: torch.load(weights_only=True) reads it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.config import Params, TrainConfig
from pipeline.policies.baku import BakuPolicy
from pipeline.policies.checkpoint import load_checkpoint
from pipeline.policies.fit import fit_policy
from tests.policies.interrupt import interrupt_after

# a numpy learning rate (as a sweep over np.logspace gives) puts numpy scalars in AdamW's groups
TRAIN = TrainConfig(steps=20, batch_size=16, width=32, layers=1, heads=2, head_hidden=32,
                    eval_every=10, checkpoint_every=10, val_fraction=0.25, history=2, chunk=4,
                    lr=np.float64(3e-4))  # fmt: skip


def plain(value) -> bool:
    """Whether `value` is made of tensors, numbers, strings, None and lists, tuples, dicts."""
    if isinstance(value, dict):
        return all(plain(k) and plain(v) for k, v in value.items())
    if isinstance(value, list | tuple):
        return all(plain(v) for v in value)
    return value is None or type(value) in (torch.Tensor, bool, int, float, str)


def test_optimizer_file_loads_with_weights_only_and_resumes_exactly(
    tiny_store, tmp_path, monkeypatch
):
    params = Params(encoders={}, train=TRAIN)
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    fit_policy(params, "blind", 0, tiny_store, None, whole, progress=False)
    real = BakuPolicy.loss
    # 14 train steps and one validation pass
    monkeypatch.setattr(BakuPolicy, "loss", interrupt_after(real, 14 + 1))
    with pytest.raises(KeyboardInterrupt):
        fit_policy(params, "blind", 0, tiny_store, None, cut, progress=False)
    state = torch.load(tmp_path / ".cut.resume" / "last" / "optimizer.pt", weights_only=True)
    groups = state["optimizer"]["param_groups"]
    assert state["step"] == 10 and state["optimizer"]["state"] and plain(state)
    assert type(groups[0]["lr"]) is float
    monkeypatch.setattr(BakuPolicy, "loss", real)
    fit_policy(params, "blind", 0, tiny_store, None, cut, progress=False)
    a, b = load_checkpoint(whole / "policy").model, load_checkpoint(cut / "policy").model
    for (k, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        torch.testing.assert_close(x, y, msg=k, rtol=0, atol=0)
