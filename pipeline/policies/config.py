"""The policies' hyperparameters, each written once: architectures, optimisation, `train:`.

`BakuArch` and `ActArch` (the networks' shapes) and `TrainSettings` (their optimisation) are the
parts; `TrainConfig`, the `train:` section of params.yaml, is BAKU's keys flat (the older layout),
`policy` (which network), `act:` (ACT's keys), plus the suite, the text model and the threads.
`BakuConfig` and `ActConfig`, what a model and its checkpoint take, are an architecture plus the
shapes of the data; `pipeline.mapping.from_fields` builds them, and the trainer's `TrainSettings`,
from the section without listing a field. Nothing here imports torch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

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


AGGREGATION_K = 0.01
"""k in temporal aggregation's weight exp(-k i), i = 0 for the oldest chunk (ACT's value)."""


@dataclass(frozen=True)
class ActArch:
    """ACT over frozen feature tokens, in LeRobot's `ACTConfig` names (paper's ACT table: 4 encoder
    layers, 1 decoder layer, 8 heads, width 512, VAE latent 32 over 4 layers, chunk 100, no
    temporal ensembling). It sees the current step only (ACT's `n_obs_steps` is 1)."""

    chunk_size: int = 100
    """C: future actions predicted per call."""
    n_action_steps: int = 100
    """Actions of a chunk executed before the next call (1 with temporal ensembling)."""
    temporal_ensemble_coeff: float | None = None
    """None: run `n_action_steps` of each chunk open loop; a number k: call every step and
    average the chunks' predictions for now, weighted exp(-k i) (ACT's own value is 0.01)."""
    dim_model: int = 512
    """Transformer width."""
    n_heads: int = 8
    """Attention heads."""
    dim_feedforward: int = 3200
    """Feed-forward width of every transformer layer."""
    feedforward_activation: Literal["relu", "gelu", "glu"] = "relu"
    """Feed-forward activation."""
    n_encoder_layers: int = 4
    """Transformer encoder layers."""
    n_decoder_layers: int = 1
    """Transformer decoder layers (LeRobot's 1: the original code used only the first of 7)."""
    pre_norm: bool = False
    """Pre-norm transformer blocks."""
    use_vae: bool = True
    """Train with the variational objective (a CVAE encoder over the action chunk)."""
    latent_dim: int = 32
    """The VAE latent's size."""
    n_vae_encoder_layers: int = 4
    """Layers of the VAE's encoder."""
    dropout: float = 0.1
    """Dropout in the transformer layers."""
    kl_weight: float = 10.0
    """Weight of the KL term: loss = L1 + kl_weight * KL."""

    def __post_init__(self) -> None:
        check_positive(self, ("chunk_size", "n_action_steps", "dim_model", "n_heads",
                              "dim_feedforward", "n_encoder_layers", "n_decoder_layers",
                              "latent_dim", "n_vae_encoder_layers"))  # fmt: skip
        if self.dim_model % self.n_heads:
            raise InputError(f"act.dim_model ({self.dim_model}) must be a multiple of "
                             f"act.n_heads ({self.n_heads})")  # fmt: skip
        if self.n_action_steps > self.chunk_size:
            raise InputError(f"act.n_action_steps ({self.n_action_steps}) must be at most "
                             f"act.chunk_size ({self.chunk_size})")  # fmt: skip
        if self.temporal_ensemble_coeff is not None and self.n_action_steps != 1:
            raise InputError("act.temporal_ensemble_coeff needs act.n_action_steps 1 (a call every "
                             f"step), got {self.n_action_steps}")  # fmt: skip
        if not 0 <= self.dropout < 1:
            raise InputError(f"act.dropout must be in [0, 1), got {self.dropout}")
        if self.kl_weight < 0:
            raise InputError(f"act.kl_weight must be >= 0, got {self.kl_weight}")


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
    bf16: bool = False
    """bfloat16 autocast for the training steps (the validation loss and the saved weights stay
    float32). On a CPU with AVX-512 BF16 it trained the dense-grid BAKU about 2x, the slot and
    global ones 1.2-1.5x faster (docs/benchmarks.md), but its policies lost a few successes
    against float32 ones (docs/results.md); without AVX-512 BF16 it can be slower."""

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

    policy: Literal["baku", "act"] = "baku"
    """The network: `baku` (BAKU's transformer trunk and MLP head, the keys above; the study's
    simulation policy) or `act` (LeRobot's ACT, the keys under `act:`; its real-robot policy)."""
    act: ActArch = field(default_factory=ActArch)
    """ACT's architecture, used when `policy: act`."""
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
class DataShapes:
    """The data's shapes, which every policy network's config adds to its architecture."""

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

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (a checkpoint's `policy`); `<Config>(**d)` reads it back."""
        return asdict(self)


@dataclass(frozen=True, kw_only=True)
class BakuConfig(DataShapes, BakuArch):
    """What the policy network and its checkpoint take: the architecture and the data's shapes."""

    @property
    def ensemble_coeff(self) -> float | None:
        """Temporal aggregation's k (BAKU aggregates when the evaluate section asks)."""
        return AGGREGATION_K

    @property
    def replan_every(self) -> int:
        """Steps between calls without aggregation: BAKU calls every step."""
        return 1

    @property
    def step_tokens(self) -> int:
        """Tokens per history step: V * N image tokens, proprio, action."""
        return self.views * self.tokens + 2

    @property
    def length(self) -> int:
        """L: the task token and H steps."""
        return 1 + self.history * self.step_tokens


@dataclass(frozen=True, kw_only=True)
class ActConfig(DataShapes, ActArch):
    """What the ACT network and its checkpoint take: its architecture and the data's shapes."""

    @property
    def history(self) -> int:
        """H: ACT sees the current step only."""
        return 1

    @property
    def chunk(self) -> int:
        """C, under the name the runner and the batches use."""
        return self.chunk_size

    @property
    def ensemble_coeff(self) -> float | None:
        """Temporal ensembling's k, or None for open-loop chunks."""
        return self.temporal_ensemble_coeff

    @property
    def replan_every(self) -> int:
        """Steps between calls: `n_action_steps`."""
        return self.n_action_steps
