"""The train stage's wiring: resolve stores and paths, embed instructions, build and train.

`train.policy` picks the network (BAKU or ACT). `blind` trains it with the image tokens removed
(proprio and task only), the baseline that says how much vision contributes.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import torch

from pipeline.config import Params
from pipeline.demos.reader import DemoStore
from pipeline.features.reader import FeatureStore
from pipeline.mapping import from_fields
from pipeline.policies.config import ActConfig, BakuConfig, TrainSettings
from pipeline.policies.data import load_policy_data
from pipeline.policies.text import embed_instructions
from pipeline.policies.train import train_policy
from pipeline.scale.distributed import Dist

BLIND = "blind"


def row_label(encoder: str, policy: str = "baku") -> str:
    """The report's row of an encoder's policies: the encoder's name for BAKU (the study's
    simulation policy), `<encoder>+<policy>` for another network (`efficientnet_lite0+act`)."""
    return encoder if policy == "baku" else f"{encoder}+{policy}"


def policy_dir(suite: str, encoder: str, seed: int, policy: str = "baku") -> Path:
    """Where the train stage writes the `policy` network of (encoder, seed)."""
    return Path("data/models/policy") / suite / row_label(encoder, policy) / str(seed)


def fit_policy(
    cfg: Params,
    encoder: str,
    seed: int,
    demos: Path | None = None,
    features: Path | None = None,
    out: Path | None = None,
    overwrite: bool = False,
    progress: bool = True,
    dist: Dist = Dist(),
) -> dict[str, Any]:
    """Train the policy of (`encoder`, `seed`) as the `train` section says; returns its metrics.

    Under torchrun (`dist` from `init_from_env`) every rank calls this; rank 0 writes."""
    t = cfg.train
    family = BLIND if encoder == BLIND else cfg.encoder_options(encoder)[0]
    if t.threads or dist.active:
        torch.set_num_threads(t.threads or max(1, (os.cpu_count() or 1) // dist.world))
    store = DemoStore(demos or Path("data/demos") / t.suite)
    feature_store = None
    if encoder != BLIND:
        feature_store = FeatureStore(
            features or Path("data/features") / t.suite / f"{encoder}.zarr",
            expect_encoder={"name": family},
            expect_source=store.fingerprint,
        )
    data = load_policy_data(store, feature_store)
    out = out or policy_dir(t.suite, encoder, seed, t.policy)
    if overwrite and out.exists() and dist.main:
        shutil.rmtree(out)
    dist.barrier()
    encoder_attrs = {} if feature_store is None else {
        k: feature_store.encoder[k]
        for k in ("name", "kind", "token_shape", "weights_sha256", "fingerprint")
        if k in feature_store.encoder
    }  # fmt: skip
    kind = BLIND if feature_store is None else feature_store.kind
    tokens, dim = (0, 0) if feature_store is None else feature_store.token_shape
    embeddings = embed_instructions(data.instructions, t.text_model)
    config_class, keys = (BakuConfig, t) if t.policy == "baku" else (ActConfig, t.act)
    arch = from_fields(
        config_class, keys, kind=kind, views=len(store.cameras), tokens=tokens, token_dim=dim,
        proprio_dim=data.proprio.shape[1], text_dim=embeddings.shape[1],
        action_dim=data.actions.shape[1],
    )  # fmt: skip
    settings = from_fields(TrainSettings, t)
    work = out.parent / f".{out.name}.resume"
    inputs = {"demos": store.fingerprint,
              "features": None if feature_store is None else feature_store.fingerprint}  # fmt: skip
    metrics = train_policy(
        data, arch, settings, seed, embeddings, encoder_attrs, out, work, progress, dist, inputs
    )
    if dist.main:
        shutil.rmtree(work, ignore_errors=True)
    return {
        "encoder": encoder,
        "seed": seed,
        "policy": t.policy,
        "processes": dist.world,
        **metrics,
    }
