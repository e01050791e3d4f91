"""Policy checkpoints: safetensors weights + JSON config, normalisation and task embeddings.

    <dir>/model.safetensors   the network's tensors, plus "norm.*" stats and "task_embeddings"
    <dir>/config.json         policy type and architecture, encoder attributes, instructions,
                              training state
A checkpoint refuses a feature store of another kind, token shape or encoder, saying which.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from pipeline.errors import InputError, MissingInputError
from pipeline.policies.normalize import Normalizer
from pipeline.policies.registry import build_policy

CHECKPOINT_SCHEMA = "manirep.policy/1"


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple | list) else value


@dataclass
class PolicyBundle:
    """A trained policy with what it needs to act: normalisers, task embeddings, its encoder."""

    model: torch.nn.Module  # a network of pipeline.policies.registry
    proprio_norm: Normalizer
    action_norm: Normalizer
    instructions: list[str]
    task_embeddings: np.ndarray  # (tasks, E)
    encoder: dict[str, Any]  # name, kind, token_shape, weights_sha256 ({} for blind)
    meta: dict[str, Any]

    def check_features(self, encoder: dict[str, Any]) -> None:
        """Refuse features from another encoder, kind, token shape, weights or preprocessing
        (the fingerprint, where the checkpoint records one)."""
        keys = ("name", "kind", "token_shape", "weights_sha256")
        for key in (*keys, "fingerprint") if self.encoder.get("fingerprint") else keys:
            have, want = _plain(self.encoder.get(key)), _plain(encoder.get(key))
            if have != want:
                raise InputError(
                    f"this policy was trained on features with {key}={have!r}; got {key}={want!r}"
                )


def save_checkpoint(
    path: Path, bundle: PolicyBundle, extra: Callable[[Path], None] | None = None
) -> None:
    """Write `bundle` to the folder `path` atomically (a temporary folder, then rename).

    `extra(folder)` writes further files (optimizer state, the loss log) into the temporary folder,
    so that they appear together with the weights or not at all."""
    tmp = path.with_name(path.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    tensors = {f"model.{k}": v.detach().contiguous() for k, v in bundle.model.state_dict().items()}
    for name, norm in (("proprio", bundle.proprio_norm), ("action", bundle.action_norm)):
        tensors[f"norm.{name}.mean"] = torch.from_numpy(norm.mean)
        tensors[f"norm.{name}.std"] = torch.from_numpy(norm.std)
    tensors["task_embeddings"] = torch.from_numpy(bundle.task_embeddings)
    save_file(tensors, str(tmp / "model.safetensors"))
    config = {"schema": CHECKPOINT_SCHEMA, "policy_type": bundle.model.policy_type,
              "policy": bundle.model.cfg.as_dict(), "instructions": bundle.instructions,
              "encoder": bundle.encoder, "meta": bundle.meta}  # fmt: skip
    (tmp / "config.json").write_text(json.dumps(config, indent=2))
    if extra is not None:
        extra(tmp)
    if path.exists():
        old = path.with_name(path.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old)
    else:
        os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> PolicyBundle:
    """Read a checkpoint folder written by `save_checkpoint`."""
    path = Path(path)
    if not (path / "config.json").is_file() or not (path / "model.safetensors").is_file():
        raise MissingInputError(f"{path} is not a policy checkpoint "
                                "(no config.json / model.safetensors); "
                                "run the train stage")  # fmt: skip
    config = json.loads((path / "config.json").read_text())
    if config.get("schema") != CHECKPOINT_SCHEMA:
        raise InputError(
            f"{path} has schema {config.get('schema')!r}, expected {CHECKPOINT_SCHEMA!r}"
        )
    tensors = load_file(str(path / "model.safetensors"))
    # checkpoints from before ACT have no policy_type: they are BAKU's
    model = build_policy(config.get("policy_type", "baku"), config["policy"])
    model.load_state_dict(
        {k[6:]: v for k, v in tensors.items() if k.startswith("model.")}, strict=True
    )
    model.eval()

    def norm(name: str) -> Normalizer:
        return Normalizer(tensors[f"norm.{name}.mean"].numpy(), tensors[f"norm.{name}.std"].numpy())

    return PolicyBundle(model, norm("proprio"), norm("action"), config["instructions"],
                        tensors["task_embeddings"].numpy(), config["encoder"],
                        config["meta"])  # fmt: skip
