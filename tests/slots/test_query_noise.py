"""Noise on the learned slot queries: its schedule, where it applies, and what training keeps."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from pipeline.errors import InputError
from pipeline.slots.config import PretrainConfig
from pipeline.slots.slot_attention import LearnedInit, query_noise_at, set_query_noise
from pipeline.slots.train import train


def test_the_noise_falls_linearly_to_zero_and_stays_there():
    scales = [query_noise_at(step, 1.5, 4) for step in range(6)]
    assert scales == [1.5, 1.125, 0.75, 0.375, 0.0, 0.0]


def test_noisy_queries_differ_per_sample_only_while_training():
    init = LearnedInit(n_slots=4, dim=16)
    set_query_noise(init, 1.0)
    noisy = init(8)  # (B, K, S)
    assert noisy.shape == (8, 4, 16)
    assert not torch.allclose(noisy[0], noisy[1])
    spread = (noisy - init.slots).std().item()
    assert 0.7 * 16**-0.5 < spread < 1.3 * 16**-0.5  # the queries' initial scale
    init.eval()
    assert torch.equal(init(8), init.slots.expand(8, -1, -1))
    init.train()
    set_query_noise(init, 0.0)
    assert torch.equal(init(8), init.slots.expand(8, -1, -1))


class Queries(nn.Module):
    """The learned queries alone, fitted to a target: the loss sees the noise."""

    def __init__(self) -> None:
        super().__init__()
        self.initializer = LearnedInit(n_slots=2, dim=4)
        self.noises: list[float] = []

    def loss(self, batch: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        self.noises.append(self.initializer.noise)
        error = (self.initializer(len(batch)) - batch).pow(2).mean()
        return error, {"loss": error.item(), "mask_max": 0.0}


def fit(noise: float) -> Queries:
    torch.manual_seed(0)
    model = Queries()
    cfg = PretrainConfig(model="dinosaur", steps=6, warmup_steps=1, lr=0.05, log_every=3,
                         bf16=False, query_noise=noise, query_noise_steps=4)  # fmt: skip
    train(model, lambda n: torch.zeros(n, 2, 4), cfg, progress=False)
    return model


def test_training_follows_the_schedule_and_ends_without_noise():
    noisy, plain = fit(2.0), fit(0.0)
    assert noisy.noises == [2.0, 1.5, 1.0, 0.5, 0.0, 0.0]
    assert plain.noises == [0.0] * 6
    assert noisy.initializer.noise == 0.0  # the trained model encodes without noise
    assert not torch.allclose(noisy.initializer.slots, plain.initializer.slots)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"query_noise": -0.1}, "query_noise must be >= 0"),
        ({"query_noise": 1.0, "query_noise_steps": 0}, "query_noise_steps >= 1"),
        ({"query_noise": 1.0, "init": "random"}, "init 'random' draws its slots at random"),
    ],
)
def test_bad_query_noise_settings_are_refused(fields, message):
    with pytest.raises(InputError, match=message):
        PretrainConfig(model="dinosaur", **fields)
