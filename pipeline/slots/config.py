"""`pretrain.<model_name>` in params.yaml: one frozen dataclass per slot model to pretrain.

`PretrainConfig` is the section, flat as params.yaml writes it; its base `SlotArch` holds the
model's fields (architecture and loss), each written once here. The model (`Dinosaur`,
`Videosaur`), the trainer and the checkpoint all take the one config object; `Layout` holds the
few widths that only a released checkpoint fixes.

The defaults are a small CPU profile: a DINOSAUR-style model over EfficientNet-Lite0 stride-16
features of our rendered MetaWorld demos, with BO-QSA's learned queries and straight-through trick
(the recipe that made masks split within a few thousand CPU steps). `PAPER` holds the paper's
settings (DINOv2 ViT-B/14 at 224 px; 10 slots of 128, 3 iterations; predictor 1 layer, hidden 512,
4 heads; SlotMixer allocator 2 layers; AdamW 1e-4, linear schedule, 2,500 warmup steps, batch 128,
100k steps) for machines with GPUs and hub access.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from pipeline.errors import InputError
from pipeline.mapping import check_positive
from pipeline.precision import Bf16Setting

MODELS = ("dinosaur", "videosaur")
BACKBONES = ("efficientnet_lite0", "dinov2_vitb14", "dino_vitb16")
VITS = ("dinov2_vitb14", "dino_vitb16")  # backbones with a final norm and attention keys
FEATURE_CACHE = ("auto", "always", "never")


@dataclasses.dataclass(frozen=True)
class SourceConfig:
    """One robot-video source of the training mixture."""

    path: str
    """A demo store folder (format 'demos') or a LeRobot dataset root (format 'lerobot')."""
    format: Literal["demos", "lerobot"] = "demos"
    """How to read it."""
    weight: float = 1.0
    """Mixture weight: clips are drawn from sources in proportion to these (not to their sizes)."""
    camera: str | None = None
    """Camera (demo store) or image feature key (LeRobot); the first one when None."""

    def __post_init__(self) -> None:
        if self.weight <= 0:
            raise InputError(f"source {self.path!r}: weight must be positive, got {self.weight}")


@dataclasses.dataclass(frozen=True)
class SlotArch:
    """A slot model's architecture and loss: what `Dinosaur` and `Videosaur` are built from."""

    model: Literal["dinosaur", "videosaur"] = "dinosaur"
    """dinosaur: per-frame slots + MLP decoder; videosaur: predictor across frames + SlotMixer."""
    target_norm: Literal["none", "channel", "patch", "channel_patch"] = "channel"
    """Feature normalisation before grouping and reconstruction: `channel` standardises each channel
    with the cache's mean and std; `patch` scales each patch vector to norm sqrt(D) (a cosine loss,
    as k-means slots compare patches); `channel_patch` does both, in that order."""
    n_slots: int = 8
    """K (paper: 10)."""
    slot_dim: int = 128
    """S (paper: 128)."""
    iters: int = 3
    """Slot-attention iterations per frame (paper: 3); with `first_iters`, on every frame after
    an episode's (or clip's) first."""
    first_iters: int = 0
    """VIDEOSAUR: iterations on the first frame, where the slots start from the initializer
    (official VIDEOSAUR: 3, then `iters` 2); 0 runs `iters` on every frame."""
    init: Literal["learned", "random", "kmeans"] = "learned"
    """learned: one query per slot (BO-QSA); random: a Gaussian draw (Locatello et al.); kmeans
    (DINOSAUR-style only): each slot the mean of a cluster of the frame's projected patches, from
    the k-means slots' partition (in neither paper)."""
    straight_through: bool = True
    """BO-QSA: detach before the last iteration and add init - init.detach()."""
    feature_dim: int = 128
    """Width the input MLP projects backbone features to before grouping."""
    decoder: Literal["auto", "mlp", "slotmixer"] = "auto"
    """`auto`: each model's own (DINOSAUR the MLP decoder, VIDEOSAUR SlotMixer); VIDEOSAUR may use
    DINOSAUR's MLP decoder with per-slot alpha masks instead."""
    decoder_hidden: int = 128
    """MLP decoder hidden width (paper: 768, 3 layers) / SlotMixer width (paper: 512)."""
    decoder_layers: int = 2
    """Hidden layers of the MLP decoder (paper: 3)."""
    decoder_top_k: int = 0
    """MLP decoder: decode each patch from its `decoder_top_k` slots of largest grouping mask
    only (FT-DINOSAUR's top-k decoding, 3 of 7 slots there), so the decoder's masks cannot leave
    the grouping's; 0 decodes every slot everywhere (DINOSAUR, VIDEOSAUR)."""
    predictor_layers: int = 1
    """VIDEOSAUR transformer predictor blocks (paper: 1)."""
    predictor_hidden: int = 512
    """Predictor feed-forward width (paper: 512)."""
    predictor_heads: int = 4
    """Predictor attention heads (paper: 4)."""
    allocator_layers: int = 2
    """SlotMixer allocator blocks (paper: 2, hidden 512, 4 heads)."""
    slot_mlp: bool = True
    """The residual MLP after slot attention's GRU (VIDEOSAUR's video models leave it out)."""
    gru_normed_hidden: bool = False
    """Slot attention's GRU gets the LayerNormed slots as its hidden state, as VIDEOSAUR's code
    does (its DINOSAUR too); false: the raw slots, as OCL's DINOSAUR."""
    predictor_norm: bool = False
    """VIDEOSAUR: a LayerNorm on the predictor's output (SAVi's post-norm predictor). Without it
    the slots handed from frame to frame grew here by ~18 a frame (norm 22 at frame 0, 1,000 at
    frame 60 after training on 3-frame clips) and drowned what they encode."""
    sim_temperature: float = 0.075
    """Temperature of the temporal similarity target softmax (VIDEOSAUR)."""
    featrec_weight: float = 0.1
    """Weight of VIDEOSAUR's feature reconstruction loss (official: 1.0)."""
    sim_weight: float = 1.0
    """Weight of VIDEOSAUR's temporal similarity loss (official: 0.1)."""
    sim_threshold: float = -1.0
    """Similarities below it are left out of the target (official: 0.0); -1 leaves none out."""
    sim_target: Literal["features", "keys"] = "features"
    """What the temporal similarity target compares between frames: `features`, the grouped
    backbone features; `keys`, the attention keys of the ViT's last block (official VIDEOSAUR's
    `vit_block_keys12`; the ViT backbones only, cached beside the features)."""
    renderer_hidden: int = 0
    """SlotMixer renderer MLP width (3 layers; official YT-VIS: 1024); 0 uses `decoder_hidden`,
    which also sets the allocator's feed-forward width."""
    mixer_norms: bool = False
    """SlotMixer LayerNorms on the allocator's memory and the inputs of to_q / to_k (official
    VIDEOSAUR's `use_layer_norms`: true)."""

    def __post_init__(self) -> None:
        positive = (
            "n_slots",
            "slot_dim",
            "iters",
            "feature_dim",
            "decoder_hidden",
            "decoder_layers",
            "predictor_layers",
            "predictor_hidden",
            "predictor_heads",
            "allocator_layers",
        )
        check_positive(self, positive)
        if self.sim_temperature <= 0 or self.featrec_weight < 0 or self.sim_weight < 0:
            raise InputError(
                f"sim_temperature must be positive, featrec_weight and sim_weight >= 0, got "
                f"{self.sim_temperature}, {self.featrec_weight}, {self.sim_weight}"
            )
        if self.first_iters < 0:
            raise InputError(
                f"first_iters must be >= 0 (0: iters on every frame), got {self.first_iters}"
            )
        if not -1.0 <= self.sim_threshold <= 1.0:
            raise InputError(
                f"sim_threshold is a cosine similarity in [-1, 1], got {self.sim_threshold}"
            )
        if self.renderer_hidden < 0:
            raise InputError(
                f"renderer_hidden must be >= 0 (0: decoder_hidden), got {self.renderer_hidden}"
            )
        if self.sim_target not in ("features", "keys"):
            raise InputError(f"sim_target must be 'features' or 'keys', got {self.sim_target!r}")
        video_only = {"first_iters": self.first_iters != 0, "mixer_norms": self.mixer_norms,
                      "sim_weight": self.sim_weight != 1.0,
                      "sim_target": self.sim_target != "features",
                      "renderer_hidden": self.renderer_hidden != 0,
                      "sim_threshold": self.sim_threshold != -1.0}  # fmt: skip
        if self.model != "videosaur" and any(video_only.values()):
            named = [k for k, v in video_only.items() if v]
            raise InputError(f"{named} set VIDEOSAUR's frame-to-frame grouping and decoder; "
                             f"model {self.model!r} has neither")  # fmt: skip
        if not 0 <= self.decoder_top_k <= self.n_slots:
            raise InputError(f"decoder_top_k must be in [0, n_slots={self.n_slots}] (0: every "
                             f"slot), got {self.decoder_top_k}")  # fmt: skip
        if self.decoder_top_k and self.model == "videosaur" and self.decoder != "mlp":
            raise InputError(f"decoder_top_k selects slots of the MLP decoder; VIDEOSAUR's "
                             f"decoder here is {self.decoder!r} (set decoder: mlp)")  # fmt: skip
        if self.model == "dinosaur" and self.decoder == "slotmixer":
            raise InputError("decoder 'slotmixer' is VIDEOSAUR's; dinosaur takes 'auto' or 'mlp'")
        if self.predictor_norm and self.model != "videosaur":
            raise InputError(
                f"predictor_norm normalises VIDEOSAUR's predictor; model {self.model!r} has none"
            )
        if self.slot_dim % self.predictor_heads:
            raise InputError(
                f"slot_dim ({self.slot_dim}) must divide by "
                f"predictor_heads ({self.predictor_heads})"
            )

    @property
    def channel_norm(self) -> bool:
        """Whether features are standardised per channel (`channel` and `channel_patch`)."""
        return self.target_norm in ("channel", "channel_patch")

    @property
    def patch_norm(self) -> bool:
        """Whether every patch vector is scaled to norm sqrt(D) (`patch` and `channel_patch`)."""
        return self.target_norm in ("patch", "channel_patch")


@dataclasses.dataclass(frozen=True)
class Layout:
    """Widths our models derive but a released checkpoint fixes (None: derived as ours are)."""

    proj_hidden: int | None = None
    """Hidden width of the input MLP (ours: 2 * max(D, feature_dim))."""
    mlp_hidden: int | None = None
    """Hidden width of slot attention's residual MLP (ours: 4 * slot_dim)."""
    logit_scale: float | None = None
    """Attention logit scale of the predictor and the allocator (ours: head_dim ** -0.5)."""
    renderer_dims: tuple[int, ...] | None = None
    """Widths of the SlotMixer renderer MLP (ours: (decoder_hidden,) * 3)."""
    out_dim: int | None = None
    """Width of VIDEOSAUR's decoder output (ours: D + N)."""


@dataclasses.dataclass(frozen=True)
class PretrainConfig(SlotArch):
    """Pretraining of one slot model on frozen-backbone features of robot video (cached or
    streamed): the model's `SlotArch` (handed whole to the model and kept in its checkpoint) and
    the rest."""

    backbone: Literal["efficientnet_lite0", "dinov2_vitb14", "dino_vitb16"] = "efficientnet_lite0"
    """Frozen backbone whose patch features are grouped (paper: dinov2_vitb14; dino_vitb16, the
    DINO v1 ViT-B/16 of the original DINOSAUR and VIDEOSAUR YT-VIS recipes)."""
    feature_stride: Literal[8, 14, 16] = 16
    """Lite0: 16 (112-d map) or 8 (40-d map); the ViTs: their patch size (DINOv2 14, DINO 16)."""
    image_size: int = 224
    """Square network input after resize and centre crop (paper: 224)."""
    backbone_final_norm: bool = True
    """The ViTs: read the tokens after the final norm; false reads the last block's output,
    as DINOSAUR and VIDEOSAUR do (official: false). Lite0 has no such norm."""
    sources: tuple[SourceConfig, ...] = ()
    """Training mixture; empty means the demo store given on the command line (--demos)."""
    suite: str = ""
    """With no `sources`: the suite whose demo store (data/demos/<suite>) the pretrain stage
    trains on; params.yaml must name it (dvc.yaml's pretrain stage depends on that store)."""
    views: str = ""
    """A render section of extra video mixed in beside the suite's demos (with no `sources`):
    other tasks and cameras than the policies see, e.g. `metaworld_views`. Each of its cameras is
    one source at `views_weight`, the demos keep weight 1; render it with `segmentation: false`
    so only the demos' frames are scored. Empty or the suite itself: the demos alone. dvc.yaml's
    pretrain stage depends on data/demos/<views>, so params.yaml names it in every section."""
    views_weight: float = 0.5
    """Mixture weight of each camera of the `views` store."""
    holdout_fraction: float = 0.2
    """Fraction of each source's episodes held out for evaluation (masks, metrics)."""
    eval_frames: int = 96
    """Held-out frames (with segmentation) scored for FG-ARI and mBO."""
    clip_len: int = 3
    """Consecutive frames per VIDEOSAUR training clip (DINOSAUR uses single frames)."""
    frame_step: int = 2
    """Steps between the frames of a clip (demos are at the control rate)."""
    image_steps: int = 0
    """VIDEOSAUR: the first this many of `steps` train on single frames (batch_size * clip_len of
    them) with the feature reconstruction loss alone, as DINOSAUR does; the rest train on clips
    with both losses, with a fresh optimiser at `clip_lr`. 0: clips from the first step."""
    clip_lr: float = 0.0
    """Peak AdamW rate of the clip phase after an image phase (warm-up and schedule restart);
    0: `lr`."""
    batch_size: int = 32
    """Samples (frames or clips) per step (paper: 128)."""
    lr: float = 4e-4
    """Peak AdamW learning rate (paper: 1e-4)."""
    weight_decay: float = 0.0
    """AdamW weight decay (paper: 0)."""
    warmup_steps: int = 100
    """Linear warm-up steps (paper: 2,500)."""
    steps: int = 3000
    """Optimiser steps; the rate decays linearly to 0 after warm-up (paper: 100k)."""
    bf16: Bf16Setting = "auto"
    """bfloat16 autocast for the training steps (softmax stays float32): `auto` uses it where the
    device multiplies bf16 natively (a CPU with AVX-512 BF16 or AMX: 1.6-2.4x faster than
    float32; a bf16 GPU) and float32 elsewhere, where bf16 was about 10x slower (AVX2 only);
    `true` / `false` force it. The metrics record which ran (`precision`)."""
    schedule_steps: int = 100_000
    """Length of the linear decay schedule; 0 means `steps`. Larger values train on the first part
    of a longer schedule (the paper's 100k). Measured here: decaying to 0 over 3k steps kept the
    masks uniform (mask_max 0.133); the same 3.2k steps of a 100k schedule split them at ~1.7k."""
    grad_clip: float = 0.0
    """Global gradient-norm clip; 0 disables (paper: none)."""
    ema_decay: float = 0.0
    """Keep an exponential moving average of the weights with this decay per step (0.999: about
    the last 1,000 steps); the average is what is scored and saved at the end of each phase.
    0 disables (paper: none)."""
    query_noise: float = 0.0
    """Gaussian noise added to the learned slot queries (`init: learned`) at each training step,
    its std in units of their initial scale (slot_dim ** -0.5), falling linearly to 0 over
    `query_noise_steps` (with an image phase: the image phase's first steps). 0 disables. In
    float32 it bound one DINOSAUR-style run of four, and no more than without it (docs/slots.md)."""
    query_noise_steps: int = 2000
    """Steps over which `query_noise` falls to 0."""
    seed: int = 0
    """Seed of initialisation, splits and batches."""
    threads: int = 1
    """torch CPU threads for training (the machine is shared); 0 uses every core."""
    launcher: Literal["python", "torchrun"] = "python"
    """`python`: one process; `torchrun`: `nproc` data-parallel processes (DDP), started by the
    stage itself. The resume checkpoint is shared: a run may go on under another `nproc`."""
    nproc: int = 1
    """Processes under `launcher: torchrun`; must divide `batch_size`."""
    log_every: int = 25
    """Steps between loss-curve rows."""
    checkpoint_every: int = 500
    """Steps between resume checkpoints (positive): a killed run goes on from the last one, to
    the same final weights and curves as a run that was never stopped (see resume.py)."""
    score_every: int = 0
    """Steps between held-out FG-ARI / mBO scores of the learned masks in the curve (0: only at the
    end); a multiple of `log_every`. Scoring does not change the training."""
    cache_batch: int = 32
    """Frames per backbone forward pass, building the feature cache or streaming features."""
    feature_cache: Literal["auto", "always", "never"] = "auto"
    """Where training reads backbone features from: `always` a float16 cache on disk of every
    frame and crop view, built once (refused when its estimated size, frames x N x D x 2 bytes x
    (1 + crop_views), is over `cache_limit_gb`); `never` the sources, decoding and running the
    backbone on each batch's frames (nothing on disk; for paper-scale video); `auto` the cache
    when its estimate is within `cache_limit_gb`, else streamed."""
    cache_limit_gb: float = 20.0
    """Largest feature cache (GB, 1e9 bytes) that `auto` and `always` build."""
    crop_views: int = 0
    """Extra random-crop views per episode cached for training (0: none): with a fixed camera they
    move the scene around the image so slots cannot bind to fixed regions (see augment.py)."""
    crop_min_scale: float = 0.6
    """Smallest crop side as a fraction of the frame's shorter side."""
    crop_flip: bool = False
    """Mirror each crop view left to right on a fair coin (drawn per view, the boxes unchanged):
    with a fixed camera the table and walls then sit on either side of the image."""

    def __post_init__(self) -> None:
        super().__post_init__()
        positive = (
            "image_size",
            "nproc",
            "eval_frames",
            "clip_len",
            "frame_step",
            "batch_size",
            "steps",
            "log_every",
            "checkpoint_every",
            "cache_batch",
            "cache_limit_gb",
        )
        check_positive(self, positive)
        if self.feature_cache not in FEATURE_CACHE:
            raise InputError(
                f"feature_cache must be one of {list(FEATURE_CACHE)}, got {self.feature_cache!r}"
            )
        if self.score_every < 0 or self.score_every % self.log_every:
            raise InputError(
                f"score_every must be 0 or a multiple of log_every ({self.log_every}), "
                f"got {self.score_every}"
            )
        if self.schedule_steps and self.schedule_steps < self.steps:
            raise InputError(
                f"schedule_steps ({self.schedule_steps}) must be 0 (= steps) "
                f"or >= steps ({self.steps})"
            )
        if self.crop_views < 0 or not 0.0 < self.crop_min_scale <= 1.0:
            raise InputError(
                f"crop_views must be >= 0 and crop_min_scale in (0, 1], got {self.crop_views} "
                f"and {self.crop_min_scale}"
            )
        if self.views_weight <= 0:
            raise InputError(f"views_weight must be positive, got {self.views_weight}")
        if self.sources and self.views not in ("", self.suite):
            raise InputError(f"`sources` lists the whole training mixture; views {self.views!r} "
                             "would be ignored: drop it (or set it to the suite) or drop sources")
        if self.crop_flip and not self.crop_views:
            raise InputError("crop_flip mirrors crop views: set crop_views > 0 as well")
        if not self.backbone_final_norm and self.backbone not in VITS:
            raise InputError(f"backbone_final_norm: false is for the ViTs {list(VITS)}; "
                             f"{self.backbone} has no final norm")  # fmt: skip
        if self.sim_target == "keys" and self.backbone not in VITS:
            raise InputError(f"sim_target: keys reads a ViT's attention keys; {self.backbone} has "
                             f"none (use one of {list(VITS)} or sim_target: features)")  # fmt: skip
        if self.threads < 0:
            raise InputError(f"threads must be >= 0 (0: every core), got {self.threads}")
        if not 0.0 < self.holdout_fraction < 1.0:
            raise InputError(f"holdout_fraction must be in (0, 1), got {self.holdout_fraction}")
        if self.lr <= 0:
            raise InputError(f"lr must be positive, got {self.lr}")
        if self.weight_decay < 0 or self.grad_clip < 0 or self.warmup_steps < 0:
            raise InputError("weight_decay, grad_clip and warmup_steps must be >= 0")
        if not 0.0 <= self.ema_decay < 1.0:
            raise InputError(f"ema_decay must be in [0, 1) (0: off), got {self.ema_decay}")
        if self.query_noise < 0 or self.query_noise_steps < 1:
            raise InputError(f"query_noise must be >= 0 (0: off) and query_noise_steps >= 1, got "
                             f"{self.query_noise} and {self.query_noise_steps}")  # fmt: skip
        if self.query_noise > 0 and self.init != "learned":
            raise InputError(f"query_noise perturbs learned queries; init {self.init!r} draws "
                             "its slots at random already (use init: learned)")  # fmt: skip
        if self.init == "kmeans" and self.model != "dinosaur":
            raise InputError(f"init: kmeans is for model: dinosaur, got model: {self.model} "
                             "(the streamed VIDEOSAUR encoder starts from "
                             "learned queries)")  # fmt: skip
        if self.init == "kmeans" and self.feature_dim != self.slot_dim:
            raise InputError(f"init: kmeans makes slots from projected patches: feature_dim "
                             f"({self.feature_dim}) must equal "
                             f"slot_dim ({self.slot_dim})")  # fmt: skip
        if self.warmup_steps >= self.steps:
            raise InputError(
                f"warmup_steps ({self.warmup_steps}) must be below steps ({self.steps})"
            )
        strides = {"efficientnet_lite0": (8, 16), "dinov2_vitb14": (14,), "dino_vitb16": (16,)}[
            self.backbone
        ]
        if self.feature_stride not in strides:
            raise InputError(
                f"backbone {self.backbone} has feature_stride in {list(strides)}, "
                f"got {self.feature_stride}"
            )
        if self.model == "videosaur" and self.clip_len < 2:
            raise InputError(
                f"videosaur trains on clips: clip_len must be >= 2, got {self.clip_len}"
            )
        in_range = self.warmup_steps < self.image_steps < self.steps - self.warmup_steps
        if self.image_steps and (self.model != "videosaur" or not in_range):
            raise InputError(
                f"image_steps is VIDEOSAUR's image phase; each phase must outlast warmup_steps "
                f"({self.warmup_steps}) within steps ({self.steps}): got {self.image_steps} "
                f"for model {self.model!r}"
            )
        if self.clip_lr < 0 or (self.clip_lr and not self.image_steps):
            raise InputError(
                f"clip_lr is the clip phase's rate after an image phase: >= 0 and only with "
                f"image_steps, got {self.clip_lr} with image_steps {self.image_steps}"
            )

    @property
    def frames_per_sample(self) -> int:
        """Frames each training sample spans: 1 for DINOSAUR, clip_len for VIDEOSAUR."""
        return self.clip_len if self.model == "videosaur" else 1


PAPER = PretrainConfig(
    model="videosaur",
    backbone="dinov2_vitb14",
    feature_stride=14,
    image_size=224,
    n_slots=10,
    slot_dim=128,
    iters=3,
    init="random",
    straight_through=False,
    feature_dim=128,
    decoder_hidden=512,
    decoder_layers=3,
    predictor_layers=1,
    predictor_hidden=512,
    predictor_heads=4,
    allocator_layers=2,
    batch_size=128,
    lr=1e-4,
    weight_decay=0.0,
    warmup_steps=2500,
    steps=100_000,
    threads=0,
    bf16=False,
)
"""The paper's VIDEOSAUR* settings (Tables of model and training details); DINOSAUR* is the same
with model='dinosaur' and decoder_hidden=768."""
