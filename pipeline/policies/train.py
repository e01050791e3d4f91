"""Train a policy (BAKU or ACT) from cached features: AdamW, resumable, held-out validation loss.

The run keeps `<work>/last/` (model and optimizer state) every `checkpoint_every` steps, resumes
from it when the request is the same, and writes `<out>/policy/` (the final checkpoint) and
`<out>/log.csv` (step, train and validation loss) for DVC plots. A non-finite loss
stops the run with a message and leaves the last good checkpoint in place. Under torchrun each
rank trains on its slice of every batch (see `pipeline.scale.distributed`) and rank 0 writes.
Shape legend: B batch, H history, C chunk, A action.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from pipeline.encoders.safe_load import load_checkpoint_file, plain_state
from pipeline.errors import OutputExistsError, RunFailed
from pipeline.policies.checkpoint import PolicyBundle, load_checkpoint, save_checkpoint
from pipeline.policies.config import ActConfig, BakuConfig, TrainSettings
from pipeline.policies.data import BatchSampler, PolicyData, split_episodes
from pipeline.policies.normalize import Normalizer
from pipeline.policies.registry import policy_for
from pipeline.precision import use_bf16
from pipeline.scale.distributed import Dist, LossOf, ddp, shard
from pipeline.storage import changed_parts, code_digest, digest_json


class NonFiniteLoss(RunFailed):
    """The training loss became NaN or infinite."""


def learning_rate(step: int, s: TrainSettings) -> float:
    """Linear warm-up to `s.lr`, then cosine decay to zero at `s.steps`."""
    if step < s.warmup_steps:
        return s.lr * (step + 1) / s.warmup_steps
    progress = (step - s.warmup_steps) / max(1, s.steps - s.warmup_steps)
    return s.lr * 0.5 * (1 + math.cos(math.pi * progress))


def evaluate_loss(model: torch.nn.Module, sampler: BatchSampler, batch_size: int) -> float:
    """The policy's loss over every window of `sampler` (the held-out episodes), in eval mode."""
    if len(sampler) == 0:
        return float("nan")
    model.eval()
    total, count = 0.0, 0
    device = next(model.parameters()).device
    with torch.inference_mode():
        for start in range(0, len(sampler), batch_size):
            b = sampler.batch(np.arange(start, min(start + batch_size, len(sampler))))
            b = {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in b.items()}
            n = b["valid"].sum().item()
            total += model.loss(b).item() * n
            count += n
    model.train()
    return total / max(count, 1)


def train_policy(
    data: PolicyData,
    arch: BakuConfig | ActConfig,
    settings: TrainSettings,
    seed: int,
    task_embeddings: np.ndarray,
    encoder: dict[str, Any],
    out: Path,
    work: Path,
    progress: bool = True,
    dist: Dist = Dist(),
    inputs: dict[str, str | None] | None = None,
) -> dict[str, float]:
    """Train and write `<out>/policy` and `<out>/log.csv`; returns final metrics.

    `work` keeps the resumable state (`last/`, the log so far) apart from the outputs, so a stage
    that is interrupted (or whose outputs DVC removed before rerunning) resumes from it, but only
    when it was made from the same request: settings, architecture, encoder, and `inputs` (the
    demo and feature stores' fingerprints); the code's digest is added here.
    """
    torch.manual_seed(seed)
    train_eps, val_eps = split_episodes(data.episode_task, settings.val_fraction, seed)
    frames = np.concatenate(
        [
            np.arange(s, s + n)
            for s, n in zip(data.starts[train_eps], data.lengths[train_eps], strict=True)
        ]
    )
    proprio_norm, action_norm = (
        Normalizer.fit(data.proprio[frames]),
        Normalizer.fit(data.actions[frames]),
    )

    def make(eps: np.ndarray) -> BatchSampler:
        return BatchSampler(
            data, eps, arch.history, arch.chunk, proprio_norm, action_norm, task_embeddings
        )

    train_set, val_set = make(train_eps), make(val_eps)
    model = policy_for(arch)
    if data.tokens is not None:
        model.fit_token_stats(data.tokens, frames)
    optim = torch.optim.AdamW(
        model.parameters(), lr=settings.lr, weight_decay=settings.weight_decay
    )
    settings_and_seed = {**asdict(settings), "seed": seed}
    parts = request_parts(arch, settings_and_seed, encoder, inputs or {})
    request = digest_json(parts)
    bundle = PolicyBundle(model, proprio_norm, action_norm, data.instructions, task_embeddings,
                          encoder,
                          {"request": request, "request_parts": parts,
                           "train_episodes": train_eps.tolist(),
                           "val_episodes": val_eps.tolist(),
                           "cameras": list(data.cameras)})  # fmt: skip
    if (out / "policy").exists():
        raise OutputExistsError(f"{out / 'policy'} already exists; pass --overwrite to replace it")
    if dist.main:
        work.mkdir(parents=True, exist_ok=True)
    dist.barrier()
    step, log = _resume(work, request, parts, model, optim)
    net = ddp(LossOf(model), dist)
    bf16 = use_bf16(settings.bf16, dist.device, "policy training")
    bar = tqdm(total=settings.steps, initial=step, desc="train", unit="step",
               disable=not (progress and dist.main))  # fmt: skip
    wait = compute = 0.0
    model.train()
    try:
        while step < settings.steps:
            t0 = time.perf_counter()
            # every step's batch and dropout depend on (seed, step) only, so a resumed run is exact
            batch = train_set.sample(settings.batch_size, np.random.default_rng([seed, step]))
            torch.manual_seed(seed * 1_000_003 + step)
            t1 = time.perf_counter()
            for group in optim.param_groups:
                group["lr"] = learning_rate(step, settings)
            part = shard(batch, dist)
            part["valid_count"] = batch["valid"].sum().to(dist.device)
            part["batch_total"] = settings.batch_size
            # DDP averages over ranks: scaled by the world, the slices' sums make the batch's mean
            with torch.autocast(torch.device(dist.device).type, torch.bfloat16, bf16):
                loss = net(part) * dist.world
            optim.zero_grad(set_to_none=True)
            loss.backward()
            loss = dist.mean(loss)
            if not torch.isfinite(loss):
                raise NonFiniteLoss(
                    f"loss became {loss.item()} at step {step}; the last good checkpoint is "
                    f"{work / 'last'} (lower lr, check the features for NaNs)"
                )
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            optim.step()
            wait, compute = wait + t1 - t0, compute + time.perf_counter() - t1
            step += 1
            row = {"step": step, "train_loss": loss.item(), "val_loss": ""}
            if dist.main and (step % settings.eval_every == 0 or step == settings.steps):
                row["val_loss"] = evaluate_loss(model, val_set, 256)
                bar.set_postfix(loss=f"{loss.item():.4f}", val=f"{row['val_loss']:.4f}")
            log.append(row)
            if dist.main and step % settings.checkpoint_every == 0:
                _save_last(work, bundle, optim, step, log)
            bar.update(1)
    except NonFiniteLoss:
        bar.close()
        raise
    bar.close()
    if dist.main:
        _save_last(work, bundle, optim, step, log)
        out.mkdir(parents=True, exist_ok=True)
        save_checkpoint(out / "policy", bundle)
        shutil.copyfile(work / "last" / "log.csv", out / "log.csv")
    dist.barrier()
    val = [r["val_loss"] for r in log if r["val_loss"] != ""]
    return {"steps": step, "train_loss": float(np.mean([r["train_loss"] for r in log[-50:]])),
            "val_loss": float(val[-1]) if val else float("nan"),
            "samples_per_second":
                settings.batch_size * max(1, len(log)) / max(wait + compute, 1e-9),
            "data_wait_share": wait / max(wait + compute, 1e-9),
            "train_episodes": len(train_eps), "val_episodes": len(val_eps)}  # fmt: skip


def _save_last(
    out: Path, bundle: PolicyBundle, optim: torch.optim.Optimizer, step: int, log: list
) -> None:
    bundle.meta["step"] = step

    def optimizer_and_log(folder: Path) -> None:
        # tensors, numbers and plain containers only: it loads with weights_only=True, no allow-list
        state = plain_state({"optimizer": optim.state_dict(), "step": step})
        torch.save(state, folder / "optimizer.pt")
        with open(folder / "log.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["step", "train_loss", "val_loss"])
            writer.writeheader()
            writer.writerows(log)

    # weights, optimizer state and log appear together: a kill at any moment leaves a whole one
    save_checkpoint(out / "last", bundle, optimizer_and_log)


def request_parts(
    arch: BakuConfig | ActConfig,
    settings: dict[str, Any],
    encoder: dict[str, Any],
    inputs: dict[str, str | None],
) -> dict[str, str]:
    """A digest per part of what a training run reads; their digest is the resume key."""
    parts = {"architecture": arch.as_dict(), "settings": settings, "encoder": encoder,
             **inputs, "code": code_digest()}  # fmt: skip
    return {k: digest_json(v) for k, v in parts.items()}


def _resume(
    out: Path,
    request: str,
    parts: dict[str, str],
    model: torch.nn.Module,
    optim: torch.optim.Optimizer,
) -> tuple[int, list]:
    last = out / "last"
    if not (last / "config.json").is_file():
        return 0, []
    meta = json.loads((last / "config.json").read_text())["meta"]
    if meta.get("request") != request:
        why = ", ".join(changed_parts(meta.get("request_parts", {}), parts)) or "the request"
        print(f"train: not resuming {last}: {why} changed since it was saved; starting at step 0",
              file=sys.stderr)  # fmt: skip
        return 0, []
    model.load_state_dict(load_checkpoint(last).model.state_dict())
    state = load_checkpoint_file(last / "optimizer.pt")
    optim.load_state_dict(state["optimizer"])
    return int(state["step"]), _read_log(last / "log.csv")[: int(state["step"])]


def _read_log(path: Path) -> list[dict[str, Any]]:
    with open(path) as f:
        return [
            {"step": int(r["step"]), "train_loss": float(r["train_loss"]),
             "val_loss": float(r["val_loss"]) if r["val_loss"] else ""}
            for r in csv.DictReader(f)
        ]  # fmt: skip
