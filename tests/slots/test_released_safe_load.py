"""Released Lightning checkpoints load with weights_only=True; ones with other classes don't.

The checkpoint is a whole Lightning `.ckpt` in the released layout (weights plus the trainer's
loop, callback, optimizer and scheduler state), built from the tiny tensors of test_released.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import pytest
import torch

from pipeline.errors import InputError
from pipeline.slots.released import load_released
from tests.slots.test_released import D, H, N, S, common, linear, r


@dataclass
class Settings:
    """Stands in for a class a checkpoint might pickle (a config object, say)."""

    lr: float = 1e-4


def dinosaur_state() -> OrderedDict:
    return OrderedDict(
        {
            **common(False),
            **linear("decoder.mlp.layers.0", H, S),
            **linear("decoder.mlp.layers.2", H, H),
            **linear("decoder.mlp.layers.4", H, H),
            **linear("decoder.mlp.layers.6", D + 1, H),
            "decoder.pos_emb": r(1, 1, N, S),
        }
    )


def lightning_checkpoint(state: OrderedDict) -> dict:
    """What Lightning's `Trainer.save_checkpoint` writes for a module with no hyper-parameters."""
    params = [torch.nn.Parameter(v.clone()) for v in list(state.values())[:2]]
    optim = torch.optim.AdamW(params, lr=4e-4)
    sum(p.sum() for p in params).backward()
    optim.step()
    scheduler = torch.optim.lr_scheduler.LambdaLR(optim, lambda step: 1.0)
    progress = {"total": {"ready": 3, "completed": 3}, "current": {"ready": 3, "completed": 3}}
    return {
        "epoch": 0,
        "global_step": 3,
        "pytorch-lightning_version": "2.1.3",
        "state_dict": state,
        "loops": {"fit_loop": {"state_dict": {}, "epoch_progress": progress,
                               "epoch_loop.state_dict": {"_batches_that_stepped": 3}}},
        "callbacks": {"ModelCheckpoint{'monitor': None, 'mode': 'min'}": {
            "monitor": None, "best_model_score": None, "best_model_path": "/logs/step=3.ckpt",
            "current_score": None, "dirpath": "/logs", "best_k_models": {},
            "kth_best_model_path": "", "kth_value": torch.tensor(float("inf")),
            "last_model_path": ""}},
        "optimizer_states": [optim.state_dict()],
        "lr_schedulers": [scheduler.state_dict()],
    }  # fmt: skip


def test_released_lightning_checkpoint_loads_with_weights_only(tmp_path):
    state = dinosaur_state()
    path = tmp_path / "dinosaur.ckpt"
    torch.save(lightning_checkpoint(state), path)
    model, backbone = load_released(path, video=False, n_slots=4)
    assert backbone == {} and model.n_slots == 4
    assert torch.equal(model.grouper.to_k.weight, state["processor.corrector.to_k.weight"])


def test_released_checkpoint_with_another_class_is_refused(tmp_path):
    ckpt = {**lightning_checkpoint(dinosaur_state()), "hyper_parameters": {"cfg": Settings()}}
    path = tmp_path / "dinosaur.ckpt"
    torch.save(ckpt, path)
    with pytest.raises(InputError, match=r"dinosaur\.ckpt.*Settings.*not trusted"):
        load_released(path, video=False, n_slots=4)
