"""The policy's hyperparameters, each written once: architecture, optimisation, `train:`.

`BakuArch` (the network's shape) and `TrainSettings` (its optimisation) are the parts;
`TrainConfig`, the flat `train:` section of params.yaml, is both plus the suite, the text model and
the threads. `BakuConfig`, what the model and its checkpoint take, is `BakuArch` plus the shapes
of the data; `pipeline.mapping.from_fields` builds it, and the trainer's `TrainSettings`, from the
section without listing a field. Nothing here imports torch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from pipeline.errors import InputError
from pipeline.mapping import check_positive
from pipeline.scale import LAUNCHERS


@dataclass(frozen=True)
class BakuArch:
    """Architecture of the BAKU-style policy (paper: 8 layers, 4 heads, head MLP 256, C 10, H 4)."""

    history: int = 4
    """H: observation steps seen by the policy (paper: 4)."""
    chunk: int = 10
    """C: future actions predicted per step (paper: 10)."""
    width: int = 256
    """Transformer width."""
    layers: int = 8
    """Transformer layers (paper: 8)."""
    heads: int = 4
    """Attention heads (paper: 4)."""
    head_hidden: int = 256
    """Hidden size of the action head MLP (paper: 256)."""
    dropout: float = 0.1
    """Dropout of the embeddings, attention and MLPs."""

    def __post_init__(self) -> None:
        check_positive(self, ("history", "chunk", "width", "layers", "heads", "head_hidden"))
        if self.width % self.heads:
            raise InputError(f"width ({self.width}) must be a multiple of heads ({self.heads})")
        if not 0 <= self.dropout < 1:
            raise InputError(f"dropout must be in [0, 1), got {self.dropout}")


@dataclass(frozen=True)
class TrainSettings:
    """Optimisation: AdamW, linear warm-up then cosine decay, a held-out validation loss."""

    steps: int = 2000
    """Optimiser steps."""
    batch_size: int = 64
    """Windows per step."""
    lr: float = 3e-4
    """Peak AdamW learning rate."""
    weight_decay: float = 0.01
    """AdamW weight decay."""
    warmup_steps: int = 100
    """Linear warm-up steps."""
    val_fraction: float = 0.1
    """Share of each task's episodes held out for the validation loss."""
    eval_every: int = 100
    """Steps between validation losses."""
    checkpoint_every: int = 500
    """Steps between resumable checkpoints."""

    def __post_init__(self) -> None:
        check_positive(self, ("steps", "batch_size", "eval_every", "checkpoint_every"))
        if not 0 <= self.val_fraction < 1:
            raise InputError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.lr <= 0:
            raise InputError(f"lr must be > 0, got {self.lr}")
        if self.warmup_steps < 0:
            raise InputError(f"warmup_steps must be >= 0, got {self.warmup_steps}")


@dataclass(frozen=True)
class TrainConfig(TrainSettings, BakuArch):
    """The train stage (`train:`): a BAKU-style policy per (encoder, seed), from cached features."""

    suite: str = "metaworld"
    """Suite whose demo and feature stores are used; set per stage by `--suite` (from
    `sweep.suites`). Written here (the older layout), it names the first of `sweep.suites`."""
    text_model: str = "all-MiniLM-L6-v2"
    """Sentence embedding model of the instructions (any Hugging Face text model)."""
    threads: int = 0
    """torch CPU threads; 0 uses every core (under torchrun: the cores shared among the ranks)."""
    launcher: str = "python"
    """`python`: one process; `torchrun`: `nproc` data-parallel processes (DDP; gloo on CPUs,
    NCCL on GPUs), started by the stage itself, so `dvc repro` stays the only command."""
    nproc: int = 1
    """Processes under `launcher: torchrun` (at most the machine's GPUs, else its cores)."""

    def __post_init__(self) -> None:
        BakuArch.__post_init__(self)
        TrainSettings.__post_init__(self)
        if self.threads < 0:
            raise InputError(f"threads must be >= 0 (0: every core), got {self.threads}")
        if self.launcher not in LAUNCHERS:
            raise InputError(f"launcher must be one of {list(LAUNCHERS)}, got {self.launcher!r}")
        if self.nproc < 1 or (self.launcher == "python" and self.nproc != 1):
            raise InputError(f"nproc must be 1 with launcher python and >= 1 with torchrun, got "
                             f"{self.nproc} with {self.launcher}")  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class BakuConfig(BakuArch):
    """What the policy network and its checkpoint take: the architecture and the data's shapes."""

    kind: str
    """global | dense | slots | blind."""
    views: int
    """V: camera views."""
    tokens: int
    """N: tokens per view (0 for blind)."""
    token_dim: int
    """D: token dim (0 for blind)."""
    proprio_dim: int
    """P: proprioception dim."""
    text_dim: int
    """E: instruction embedding dim."""
    action_dim: int
    """A: action dim."""

    @property
    def step_tokens(self) -> int:
        """Tokens per history step: V * N image tokens, proprio, action."""
        return self.views * self.tokens + 2

    @property
    def length(self) -> int:
        """L: the task token and H steps."""
        return 1 + self.history * self.step_tokens

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (a checkpoint's `policy`); `BakuConfig(**d)` reads it back."""
        return asdict(self)
