"""Training speed of every registered policy at the default profile's sizes, on the same batches.

Run: `pytest tests/bench/bench_policies.py -m bench -s`. For each token kind (Lite0 global 1 x 1280,
dense 36 x 112, k-means slots 8 x 112) it prints each policy's samples/s (median of 3 timed runs
of a few AdamW steps) and its ratio to BAKU's, measured in the same run; and BAKU's samples/s
with `train.bf16` (bfloat16 autocast) against float32, interleaved.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import pytest
import torch

from pipeline.config import load_params
from pipeline.mapping import from_fields
from pipeline.policies.config import ActConfig, BakuConfig
from pipeline.policies.registry import POLICIES, policy_for

REPO = Path(__file__).resolve().parents[2]
KINDS = {"global": (1, 1280), "dense": (36, 112), "slots": (8, 112)}
SHAPES = dict(views=1, proprio_dim=4, text_dim=384, action_dim=4)
BATCH, STEPS, RUNS = 32, 5, 3


def batch_for(cfg, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    b, h, c = BATCH, cfg.history, cfg.chunk
    return {"tokens": torch.randn(b, h, 1, cfg.tokens, cfg.token_dim, generator=g),
            "proprio": torch.randn(b, h, 4, generator=g), "task": torch.randn(b, 384, generator=g),
            "target": torch.randn(b, h, c, 4, generator=g),
            "valid": torch.ones(b, h, c, dtype=torch.bool)}  # fmt: skip


def samples_per_second(model: torch.nn.Module, batch: dict, bf16: bool = False) -> float:
    optim = torch.optim.AdamW(model.parameters(), lr=1e-4)
    model.train()

    def step() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = model.loss(batch)
        optim.zero_grad()
        loss.backward()
        optim.step()

    step()  # warm-up
    began = time.perf_counter()
    for _ in range(STEPS):
        step()
    return STEPS * BATCH / (time.perf_counter() - began)


def default_size(kind: str) -> dict[str, BakuConfig | ActConfig]:
    """BAKU and ACT at the default profile's sizes over `kind` tokens (2 torch threads set)."""
    torch.set_num_threads(2)
    train = load_params(REPO / "params.yaml").train
    n, d = KINDS[kind]
    return {"baku": from_fields(BakuConfig, train, kind=kind, tokens=n, token_dim=d, **SHAPES),
            "act": from_fields(ActConfig, train.act, kind=kind, tokens=n, token_dim=d,
                               **SHAPES)}  # fmt: skip


@pytest.mark.bench
@pytest.mark.parametrize("kind", list(KINDS))
def test_each_policy_trains_at_the_default_size(kind):
    configs = default_size(kind)
    assert set(configs) == set(POLICIES.names())
    speed = {}
    for name, cfg in configs.items():
        torch.manual_seed(0)
        model, batch = policy_for(cfg), batch_for(cfg)
        speed[name] = statistics.median(samples_per_second(model, batch) for _ in range(RUNS))
    sizes = {
        name: sum(p.numel() for p in policy_for(c).parameters()) for name, c in configs.items()
    }
    print(f"\n{kind}: " + ", ".join(
        f"{name} {speed[name]:.0f} samples/s ({sizes[name] / 1e6:.1f} M parameters, "
        f"{speed[name] / speed['baku']:.2f}x BAKU)" for name in speed))  # fmt: skip
    assert all(v > 0 for v in speed.values())


@pytest.mark.bench
@pytest.mark.parametrize("kind", list(KINDS))
def test_bf16_autocast_against_float32(kind):
    cfg = default_size(kind)["baku"]
    torch.manual_seed(0)
    model, batch = policy_for(cfg), batch_for(cfg)
    runs: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(RUNS):  # interleaved, so both sides see the same load
        for bf16 in runs:
            runs[bf16].append(samples_per_second(model, batch, bf16))
    fp32, bf16 = (statistics.median(runs[x]) for x in (False, True))
    print(f"\n{kind}: BAKU float32 {fp32:.0f} samples/s, bf16 {bf16:.0f} samples/s, "
          f"ratio {bf16 / fp32:.2f}")  # fmt: skip
    assert fp32 > 0 and bf16 > 0
