"""The training loop of slot models: AdamW, linear warm-up then linear decay, a loss curve.

`model.loss(batch) -> (loss, logs)` is the whole model contract; `sample(batch_size)` yields
batches (cached features, so a step costs only the slot model). Mask peakedness (`mask_max`:
the mean over patches of the largest slot weight; 1/K while slots are still symmetric) is logged
with the loss, which shows when slots split. With a `ResumeCheckpoint` the loop saves its state
every `checkpoint_every` steps and goes on from a saved one (see resume.py). Under torchrun every
rank draws the same batch and trains on its slice (DDP averages the gradients); rank 0 logs,
scores and saves. With `ema_decay`, torch's `AveragedModel` keeps a moving average of the weights,
which is what is scored and what the phase ends with.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm.auto import tqdm

from pipeline.precision import use_bf16
from pipeline.scale.distributed import Dist, LossOf, ddp, shard_rows
from pipeline.slots.config import PretrainConfig
from pipeline.slots.resume import ResumeCheckpoint
from pipeline.slots.slot_attention import query_noise_at, set_query_noise


def lr_factor(step: int, warmup: int, total: int) -> float:
    """Linear warm-up to 1 over `warmup` steps, then linear decay to 0 at `total`."""
    if step < warmup:
        return (step + 1) / warmup
    return max(0.0, (total - step) / max(1, total - warmup))


def weight_average(model: nn.Module, decay: float) -> AveragedModel | None:
    """A moving average of `model`'s parameters with `decay` per update (None for decay 0)."""
    if decay <= 0:
        return None
    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay))


def take_average(model: nn.Module, average: AveragedModel | None) -> None:
    """Copy the averaged parameters into `model` (nothing without an average)."""
    if average is None:
        return
    with torch.no_grad():
        for live, mean in zip(model.parameters(), average.module.parameters(), strict=True):
            live.copy_(mean)


def train(
    model: nn.Module,
    sample: Callable[[int], torch.Tensor],
    cfg: PretrainConfig,
    progress: bool = True,
    score: Callable[[nn.Module], dict[str, float]] | None = None,
    checkpoint: ResumeCheckpoint | None = None,
    phase: int = 0,
    dist: Dist = Dist(),
) -> tuple[list[dict[str, float]], float]:
    """Fit `model` for `cfg.steps` steps; returns (loss-curve rows, steps per second of this run).

    With `score` and `cfg.score_every`, every that many steps the row also gets `score(model)`
    (held-out segmentation scores), run in eval mode on a forked RNG so training is unchanged.
    With `checkpoint`, training goes on from its saved state of `phase` and saves its state every
    `cfg.checkpoint_every` steps and after the last step. With `cfg.ema_decay` the scores are the
    moving average's, and `model` ends with the averaged weights."""
    torch.manual_seed(cfg.seed)
    opt = torch.optim.AdamW(
        model.parameters(), lr=cfg.lr, betas=(0.9, 0.999), weight_decay=cfg.weight_decay
    )
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, cfg.warmup_steps, cfg.schedule_steps or cfg.steps)
    )
    first, curve, window = 0, [], []
    average = weight_average(model, cfg.ema_decay)
    if checkpoint is not None:
        first, curve, window = checkpoint.restore(phase, cfg.steps, model, opt, sched, average)
    model.train()
    net = ddp(LossOf(model), dist, find_unused=True)
    bf16 = use_bf16(cfg.bf16, dist.device, warn=False)  # pretrain() has resolved and warned
    started = time.perf_counter()
    bar = tqdm(total=cfg.steps, initial=first, desc=f"pretrain {cfg.model}", unit="step",
               disable=not (progress and dist.main))  # fmt: skip
    for step in range(first, cfg.steps):
        set_query_noise(model, query_noise_at(step, cfg.query_noise, cfg.query_noise_steps))
        batch = shard_rows(sample(cfg.batch_size), dist)
        with torch.autocast(batch.device.type, dtype=torch.bfloat16, enabled=bf16):
            loss, logs = net(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        sched.step()
        if average is not None:
            average.update_parameters(model)
        window.append(dist.mean_logs(logs))
        if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
            row = {k: sum(w[k] for w in window) / len(window) for k in window[0]}
            row.update(step=step + 1, lr=opt.param_groups[0]["lr"])  # no clock: outputs repeat
            scoring = cfg.score_every and (step + 1) % cfg.score_every == 0
            if score is not None and scoring and dist.main:
                row.update(scored(model if average is None else average.module, score))
            curve.append({k: round(v, 6) if isinstance(v, float) else v for k, v in row.items()})
            bar.set_postfix(loss=f"{row['loss']:.4f}", mask_max=f"{row['mask_max']:.3f}")
            window = []
        if checkpoint is not None and dist.main and (
            (step + 1) % cfg.checkpoint_every == 0 or step + 1 == cfg.steps
        ):
            checkpoint.save(phase, step + 1, model, opt, sched, curve, window, average)
        bar.update(1)
    bar.close()
    set_query_noise(model, 0.0)
    take_average(model, average)  # also when a checkpoint saved at the last step was restored
    model.eval()
    seconds = time.perf_counter() - started
    return curve, (cfg.steps - first) / seconds if first < cfg.steps else 0.0


def scored(model: nn.Module, score: Callable[[nn.Module], dict[str, float]]) -> dict[str, float]:
    """`score(model)` in eval mode without touching the training's RNG state."""
    model.eval()
    with torch.random.fork_rng(), torch.inference_mode():
        result = score(model)
    model.train()
    return result
