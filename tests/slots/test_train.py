"""The slot training loop's weight average: what is scored and saved is the moving average."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from pipeline.errors import InputError
from pipeline.slots.config import PretrainConfig
from pipeline.slots.train import train


class Regression(nn.Module):
    """A linear model with the slot models' `loss` contract."""

    def __init__(self) -> None:
        super().__init__()
        self.linear = nn.Linear(3, 1)

    def loss(self, batch: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        error = (self.linear(batch) - batch.sum(dim=1, keepdim=True)).pow(2).mean()
        return error, {"loss": error.item(), "mask_max": 0.0}


def fit(ema_decay: float, steps: int = 12) -> tuple[nn.Module, list[torch.Tensor]]:
    """Train `Regression` and record its weights after every step."""
    torch.manual_seed(0)
    model, seen = Regression(), []
    generator = torch.Generator().manual_seed(1)

    def sample(n: int) -> torch.Tensor:
        if model.training:  # the loop samples once per step, after the previous step's update
            seen.append(nn.utils.parameters_to_vector(model.parameters()).detach().clone())
        return torch.randn(n, 3, generator=generator)

    cfg = PretrainConfig(model="dinosaur", steps=steps, warmup_steps=1, lr=0.05, log_every=4,
                         bf16=False, ema_decay=ema_decay)  # fmt: skip
    train(model, sample, cfg, progress=False)
    return model, seen


def test_the_run_ends_with_the_moving_average_of_its_weights():
    live, seen = fit(ema_decay=0.0)
    averaged, seen_averaged = fit(ema_decay=0.8)
    # the same trajectory: the average does not change the training
    assert all(torch.equal(a, b) for a, b in zip(seen, seen_averaged, strict=True))
    trajectory = [*seen[1:], nn.utils.parameters_to_vector(live.parameters()).detach()]
    expected = trajectory[0]
    for weights in trajectory[1:]:
        expected = 0.8 * expected + 0.2 * weights
    got = nn.utils.parameters_to_vector(averaged.parameters()).detach()
    assert torch.allclose(got, expected, atol=1e-6)
    assert not torch.allclose(got, trajectory[-1], atol=1e-4)


@pytest.mark.parametrize("decay", [-0.1, 1.0])
def test_ema_decay_outside_its_range_is_refused(decay):
    with pytest.raises(InputError, match=r"ema_decay must be in \[0, 1\)"):
        PretrainConfig(model="dinosaur", ema_decay=decay)
