"""Slot encoders: k-means slots, oracle slots, our DINOSAUR*/VIDEOSAUR* and the released ones.

They live with the slot models they wrap and register into the encoder registry of
`pipeline.encoders` (`pipeline.zoo` imports this module, so every name is known there).

All read a frozen backbone's patch grid (EfficientNet-Lite0 stride 16 by default) and return
K tokens per frame plus K masks on the patch grid (`mask_shape = (K, h, w)`):
- `kmeans_slots`: per-frame k-means of the patch features into K groups, features mask-pooled.
- `oracle_slots`: features pooled inside MuJoCo's ground-truth masks (robot, table, then each task
  object and distractor in entity-id order; empty slots are zeros). The segmentation map is resized
  and centre-cropped exactly as the frames, then area-pooled onto the patch grid.
- `dinosaur` / `videosaur`: a checkpoint folder of `manirep pretrain` (`extra['checkpoint']`, or
  `weights`); VIDEOSAUR is stateful: `reset(n)` starts n streams, each `encode` call is one step.
- `dinosaur_dinov2` / `videosaur_dinov2`: released checkpoints (`.ckpt`, `extra['checkpoint']`
  or `weights`) over DINOv2 ViT-B/14 at the size they were trained at (their decoder's grid x 14:
  224 px for DINOSAUR on COCO, 518 px for VIDEOSAUR on YT-VIS), reading the last block without
  the final norm as they do; `extra['slots']` gives their slot count.
- `videosaur_dino`: the released DINO v1 VIDEOSAUR (YT-VIS) over DINO ViT-B/16 at 224 px (196
  patches). A released file's backbone is told by its patch embedding (14 px: DINOv2, 16: DINO).
Every slot token is the slot vector followed by its mask's geometry on the patch grid (centroid
x and y in [-1, 1], spread x and y, area fraction; `GEOMETRY_DIM` values), so a policy can tell
where each slot is even when the backbone's features carry little position; `extra.geometry:
false` gives the bare slot vectors. Options in `extra`: slots (K), stride (8 or 16, Lite0), iters
(k-means; for the released models slot attention's, with first_iters for VIDEOSAUR's first
frame), masks ('decoder' or 'grouping'), geometry. Shape legend: B frames, K slots, D token dim,
N = h * w patches, G = GEOMETRY_DIM.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pipeline.encoders.base import ENCODERS, EncoderOptions
from pipeline.encoders.families.dinov2 import load_block_weights
from pipeline.encoders.torch_encoder import freeze
from pipeline.encoders.weights import sha256_file
from pipeline.errors import InputError, UnknownNameError
from pipeline.slots.checkpoint import WEIGHTS, build_model, load_checkpoint
from pipeline.slots.config import PAPER, PretrainConfig
from pipeline.slots.data import build_backbone, entity_fractions, seg_to_input
from pipeline.slots.released import load_released
from pipeline.slots.slot_attention import RandomInit, kmeans

DEFAULT_SIZE = 224
DEFAULT_SLOTS = 8
GEOMETRY_DIM = 5
NAMES = (
    "kmeans_slots",
    "oracle_slots",
    "dinosaur",
    "videosaur",
    "dinosaur_dinov2",
    "videosaur_dinov2",
    "videosaur_dino",
)
"""Every encoder this module registers (contract tests run over all of them)."""


class SlotEncoder:
    """Backbone patch grid -> K slots: subclasses implement `_slots(features, frames, seg)`."""

    kind = "slots"
    needs_segmentation = False
    stateful = False

    def __init__(
        self,
        name: str,
        backbone: Any,
        n_slots: int,
        dim: int,
        network: nn.Module,
        weights_sha256: str,
        describe: dict[str, Any],
        geometry: bool = True,
    ) -> None:
        self.name, self.backbone, self.n_slots = name, backbone, n_slots
        self.geometry = geometry
        self.token_shape = (n_slots, dim + (GEOMETRY_DIM if geometry else 0))
        self.mask_shape = (n_slots, *backbone.grid)
        self.network = freeze(network)
        self.weights_sha256 = weights_sha256
        self.preprocessing = {"backbone": backbone.describe(), **describe, "geometry": geometry}

    def reset(self, n_streams: int) -> None:
        """Stateless by default: nothing to clear."""

    def restart(self, streams: Sequence[int]) -> None:
        """Stateless by default: nothing to clear."""

    def encode(
        self,
        frames: np.ndarray,
        seg: np.ndarray | None = None,
        streams: Sequence[int] | None = None,
    ) -> np.ndarray:
        """(B, H, W, 3) uint8 [+ (B, H, W) ids] -> (B, K, D) float32."""
        return self.encode_with_masks(frames, seg, streams)[0]

    def encode_with_masks(
        self,
        frames: np.ndarray,
        seg: np.ndarray | None = None,
        streams: Sequence[int] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """-> tokens (B, K, D [+ G]) float32 and masks (B, K, h, w) float32 on the patch grid;
        `streams` (stateful encoders): the stream of each frame, all in order when None."""
        with torch.inference_mode():
            features = self.backbone(frames)
            tokens, masks = self._slots(features, seg, streams)
            masks = masks.reshape(len(frames), *self.mask_shape).float()
            if self.geometry:
                tokens = torch.cat([tokens.float(), mask_geometry(masks)], dim=-1)
        return tokens.float().numpy(), masks.numpy()

    def _slots(
        self, features: torch.Tensor, seg: np.ndarray | None, streams: Sequence[int] | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError


def pool(features: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """(B, N, D) features, (B, K, N) non-negative masks -> (B, K, D) mask-weighted means (0 if
    empty)."""
    mass = masks.sum(-1, keepdim=True)
    return torch.einsum("bkn,bnd->bkd", masks, features) / mass.clamp_min(1e-6)


def mask_geometry(masks: torch.Tensor) -> torch.Tensor:
    """(B, K, h, w) non-negative masks -> (B, K, G): centroid x, y in [-1, 1] (image x to the
    right, y down), spread (standard deviation) x, y, and the mask's share of the grid's mass.
    An empty mask gives zeros."""
    b, k, h, w = masks.shape
    ys = torch.linspace(-1.0, 1.0, h, dtype=masks.dtype)[:, None].expand(h, w)
    xs = torch.linspace(-1.0, 1.0, w, dtype=masks.dtype)[None, :].expand(h, w)
    mass = masks.sum((2, 3))  # (B, K)
    weights = masks / mass.clamp_min(1e-6)[..., None, None]
    cx, cy = (weights * xs).sum((2, 3)), (weights * ys).sum((2, 3))
    sx = ((weights * (xs - cx[..., None, None]) ** 2).sum((2, 3))).clamp_min(0).sqrt()
    sy = ((weights * (ys - cy[..., None, None]) ** 2).sum((2, 3))).clamp_min(0).sqrt()
    area = mass / mass.sum(1, keepdim=True).clamp_min(1e-6)
    return torch.stack([cx, cy, sx, sy, area], dim=-1)


class KMeansSlots(SlotEncoder):
    def __init__(self, backbone: Any, n_slots: int, iters: int, geometry: bool = True) -> None:
        super().__init__(
            "kmeans_slots",
            backbone,
            n_slots,
            backbone.dim,
            backbone.network,
            backbone.weights_sha256,
            {"kmeans_iters": iters},
            geometry,
        )
        self.iters = iters

    def _slots(
        self, features: torch.Tensor, seg: np.ndarray | None, streams: Sequence[int] | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        assign = kmeans(torch.nn.functional.normalize(features, dim=-1), self.n_slots, self.iters)
        masks = torch.nn.functional.one_hot(assign, self.n_slots).permute(0, 2, 1).float()
        return pool(features, masks), masks


class OracleSlots(SlotEncoder):
    needs_segmentation = True

    def __init__(self, backbone: Any, n_slots: int, geometry: bool = True) -> None:
        if n_slots < 2:
            raise InputError(f"oracle slots need at least 2 slots (robot, table), got {n_slots}")
        self.ids = [2, 1, *range(3, n_slots + 1)]  # robot, table, then objects and distractors
        super().__init__(
            "oracle_slots",
            backbone,
            n_slots,
            backbone.dim,
            backbone.network,
            backbone.weights_sha256,
            {"slot_entities": ["robot", "table", "entity ids 3.."]},
            geometry,
        )

    def _slots(
        self, features: torch.Tensor, seg: np.ndarray | None, streams: Sequence[int] | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if seg is None:
            raise InputError(
                "oracle_slots needs the segmentation map (render the demos with segmentation: true)"
            )
        if len(seg) != len(features):
            raise InputError(f"{len(features)} frames but {len(seg)} segmentation maps")
        fractions = entity_fractions(
            seg_to_input(seg, self.backbone.preprocess), self.ids, self.backbone.grid
        )
        masks = fractions.flatten(2)
        return pool(features, masks), masks


class LearnedSlots(SlotEncoder):
    """DINOSAUR (per frame) or VIDEOSAUR (stateful across frames) over the backbone's grid."""

    def __init__(
        self,
        name: str,
        backbone: Any,
        model: nn.Module,
        sha: str,
        video: bool,
        masks: str,
        describe: dict[str, Any],
        geometry: bool = True,
    ) -> None:
        if masks not in ("decoder", "grouping"):
            raise InputError(f"masks must be 'decoder' or 'grouping', got {masks!r}")
        slot_dim = model.initializer.dim
        super().__init__(
            name,
            backbone,
            model.n_slots,
            slot_dim,
            model,
            sha,
            {**describe, "masks": masks},
            geometry,
        )
        self.model, self.video, self.masks = model, video, masks
        self.stateful = video
        self._generator = torch.Generator().manual_seed(0)
        self.reset(1)

    def reset(self, n_streams: int) -> None:
        """`n_streams` new episodes: VIDEOSAUR forgets every stream's slots."""
        self._state = None  # (n_streams, K, S): the slots predicted for each stream's next frame
        self._fresh = np.ones(n_streams, bool)  # streams whose next frame starts an episode

    def restart(self, streams: Sequence[int]) -> None:
        """New episodes in `streams`: their next frame starts from the initializer."""
        self._fresh[self._stream_index(streams, len(streams))] = True

    def _stream_index(self, streams: Sequence[int] | None, n_frames: int) -> np.ndarray:
        n = len(self._fresh)
        index = np.arange(n_frames) if streams is None else np.asarray(streams, np.int64)
        if len(index) != n_frames or (index.size and (index.min() < 0 or index.max() >= n)):
            raise InputError(f"{n_frames} frames for streams {index.tolist()}, but "
                             f"reset({n}) started streams 0..{n - 1}; call reset")  # fmt: skip
        return index

    def _initial(self, streams: np.ndarray) -> torch.Tensor:
        """Each stream's initial slots: (E, K, S). A stream starting an episode draws them as
        the first frame of an encode-stage episode does (one stream, the generator at seed 0)."""
        first = (
            self.model.initializer(1, self._generator.manual_seed(0))[0]
            if self._fresh[streams].any()
            else None
        )
        return torch.stack([first if self._fresh[s] else self._state[s] for s in streams])

    def _shared_init(self, features: torch.Tensor) -> torch.Tensor | None:
        """(B, K, S) initial slots, one draw (the generator at seed 0) for every frame, so a
        frame's slots do not depend on its batch or its row in it; None for k-means init, which
        starts from each frame's own features."""
        if isinstance(self.model.initializer, RandomInit):
            first = self.model.initializer(1, self._generator.manual_seed(0))
            return first.expand(len(features), -1, -1)
        return None

    def _step(
        self, features: torch.Tensor, init: torch.Tensor, fresh: np.ndarray
    ) -> dict[str, torch.Tensor]:
        """One VIDEOSAUR step for (E, N, D) features from (E, K, S) initial slots; streams that
        start an episode (`fresh`) run the first frame's iterations, the others the later ones."""
        if fresh.all() or not fresh.any() or self.model.first_iters == self.model.iters:
            return self.model.step(features, init, self._generator, first=bool(fresh.all()))
        rows = torch.from_numpy(fresh)
        parts = {first: self.model.step(features[rows == first], init[rows == first],
                                        self._generator, first=first)
                 for first in (True, False)}  # fmt: skip
        out = {}
        for key, value in parts[True].items():
            merged = value.new_empty((len(features), *value.shape[1:]))
            merged[rows], merged[~rows] = value, parts[False][key]
            out[key] = merged
        return out

    def _slots(
        self, features: torch.Tensor, seg: np.ndarray | None, streams: Sequence[int] | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if not self.video:
            out = self.model.group(features, init=self._shared_init(features))
        else:
            index = self._stream_index(streams, len(features))
            out = self._step(features, self._initial(index), self._fresh[index])
            if self._state is None:
                shape = (len(self._fresh), *out["predicted"].shape[1:])
                self._state = out["predicted"].new_zeros(shape)
            self._state[index] = out["predicted"]
            self._fresh[index] = False
        masks = (
            self.model.decoder(out["slots"])["masks"] if self.masks == "decoder" else out["masks"]
        )
        return out["slots"], masks


def _geometry(options: EncoderOptions) -> bool:
    value = options.extra.get("geometry", True)
    if not isinstance(value, bool):
        raise InputError(f"extra.geometry must be true or false, got {value!r}")
    return value


def _backbone(name: str, stride: int, size: int, options: EncoderOptions) -> Any:
    return build_backbone(name, stride, size, options.extra.get("backbone_weights"),
                          options.random_init, runtime=options.runtime)  # fmt: skip


def _lite0(options: EncoderOptions) -> Any:
    size = options.image_size or DEFAULT_SIZE
    return _backbone("efficientnet_lite0", int(options.extra.get("stride", 16)), size, options)


@ENCODERS.register("kmeans_slots")
def kmeans_slots(options: EncoderOptions) -> KMeansSlots:
    """Slots: per-frame k-means of Lite0 stride-16 patch features (K=8), mask-pooled (112-d)."""
    return KMeansSlots(
        _lite0(options),
        int(options.extra.get("slots", DEFAULT_SLOTS)),
        int(options.extra.get("iters", 10)),
        _geometry(options),
    )


@ENCODERS.register("oracle_slots")
def oracle_slots(options: EncoderOptions) -> OracleSlots:
    """Slots: Lite0 features pooled in ground-truth masks (robot, table, objects; needs segmentation)."""  # noqa: E501
    return OracleSlots(
        _lite0(options), int(options.extra.get("slots", DEFAULT_SLOTS)), _geometry(options)
    )


def _checkpoint_folder(options: EncoderOptions) -> Path:
    path = options.extra.get("checkpoint") or options.weights
    if path is None:
        raise InputError(
            "a trained slot model needs extra: {checkpoint: <folder of manirep pretrain>}"
        )
    path = Path(path).expanduser()
    return path.parent if path.is_file() else path


def _learned(
    name: str,
    backbone: Any,
    model: nn.Module,
    sha: str,
    video: bool,
    options: EncoderOptions,
    describe: dict[str, Any],
) -> LearnedSlots:
    """`LearnedSlots` with the mask source and geometry that `options.extra` asks for."""
    masks = options.extra.get("masks", "decoder")
    return LearnedSlots(name, backbone, model, sha, video, masks, describe, _geometry(options))


def _untrained(
    name: str, cfg: PretrainConfig, video: bool, options: EncoderOptions, describe: dict[str, Any]
) -> LearnedSlots:
    """The model of `cfg` with random weights over its backbone, randomly initialised (tests)."""
    backbone = build_backbone(cfg.backbone, cfg.feature_stride, cfg.image_size, random_init=True,
                              final_norm=cfg.backbone_final_norm,
                              runtime=options.runtime)  # fmt: skip
    model = build_model(cfg, backbone.dim, backbone.grid[0] * backbone.grid[1]).eval()
    return _learned(name, backbone, model, "random-init", video, options, describe)


def _ours(name: str, video: bool, options: EncoderOptions) -> LearnedSlots:
    if options.random_init:
        cfg = PretrainConfig(
            model="videosaur" if video else "dinosaur",
            image_size=options.image_size or DEFAULT_SIZE,
            n_slots=int(options.extra.get("slots", DEFAULT_SLOTS)),
        )
        return _untrained(name, cfg, video, options, {"checkpoint": None})
    folder = _checkpoint_folder(options)
    model, cfg, meta = load_checkpoint(folder)
    if cfg.model != ("videosaur" if video else "dinosaur"):
        raise InputError(f"{folder} holds a {cfg.model} model, not {name}")
    want = meta["backbone"]
    backbone = build_backbone(
        want["name"],
        want["stride"],
        want["preprocess"]["crop"],
        options.extra.get("backbone_weights"),
        final_norm=want.get("final_norm", True),
        runtime=options.runtime,
    )
    if backbone.weights_sha256 != want["weights_sha256"]:
        raise InputError(
            f"{folder} was trained on backbone weights {want['weights_sha256'][:12]}, "
            f"these are {backbone.weights_sha256[:12]}"
        )
    describe = {"checkpoint": str(folder)}
    return _learned(name, backbone, model, sha256_file(folder / WEIGHTS), video, options, describe)


@ENCODERS.register("dinosaur")
def dinosaur(options: EncoderOptions) -> LearnedSlots:
    """Slots: our DINOSAUR* (checkpoint of `manirep pretrain`, extra.checkpoint), per frame."""
    return _ours("dinosaur", False, options)


@ENCODERS.register("videosaur")
def videosaur(options: EncoderOptions) -> LearnedSlots:
    """Slots: our VIDEOSAUR* (checkpoint of `manirep pretrain`), stateful across the frames of an episode."""  # noqa: E501
    return _ours("videosaur", True, options)


RELEASED_VITS = {14: "dinov2_vitb14", 16: "dino_vitb16"}  # patch size -> backbone


def _released_backbone(vit_state: dict[str, Any], default: str) -> tuple[str, int]:
    """(backbone name, patch size) of the ViT a released file holds (`default` where it holds
    none): DINOv2 ViT-B/14 or DINO ViT-B/16, told apart by the patch embedding."""
    weight = vit_state.get("patch_embed.proj.weight")
    if weight is None:
        return default, {v: k for k, v in RELEASED_VITS.items()}[default]
    patch = int(weight.shape[-1])
    if patch not in RELEASED_VITS:
        raise InputError(f"a released backbone with {patch} px patches; known: "
                         f"{ {k: v for k, v in RELEASED_VITS.items()} }")  # fmt: skip
    return RELEASED_VITS[patch], patch


def _released(
    name: str, video: bool, options: EncoderOptions, default_backbone: str = "dinov2_vitb14"
) -> LearnedSlots:
    n_slots = int(options.extra.get("slots", 7))
    if options.random_init:
        cfg = PAPER if video else dataclasses.replace(PAPER, model="dinosaur")
        if default_backbone != cfg.backbone:
            cfg = dataclasses.replace(cfg, backbone=default_backbone, feature_stride=16,
                                      image_size=224)  # fmt: skip
        return _untrained(name, cfg, video, options, {})
    path = options.extra.get("checkpoint") or options.weights
    if path is None:
        raise InputError(
            f"{name} needs the released .ckpt (extra.checkpoint); fetch it from the Hugging Face "
            "hub user andriizadaianchuk (e.g. dinosaur_dinov2/coco_dinosaur_base14_dinov2.ckpt)"
        )
    # official iterations: VIDEOSAUR 3 on an episode's first frame then 2, DINOSAUR 3
    iters = int(options.extra.get("iters", 2 if video else 3))
    first_iters = int(options.extra.get("first_iters", 3 if video else 0))
    model, vit_state = load_released(path, video, n_slots, iters, first_iters)
    side = math.isqrt(model.n_patches)
    if side * side != model.n_patches:
        raise InputError(f"{path} decodes {model.n_patches} patches, not a square grid")
    # the image size the model was trained at: its decoder's grid times the patch size
    vit, patch = _released_backbone(vit_state, default_backbone)
    backbone = build_backbone(vit, patch, patch * side, options.extra.get("backbone_weights"),
                              random_init=bool(vit_state), final_norm=False)  # fmt: skip
    if vit_state:
        try:
            load_block_weights(backbone.network.vit, vit_state)
        except UnknownNameError as error:
            raise UnknownNameError(f"{path}: {error.args[0]}") from None
    describe = {"checkpoint": str(path), "released": True}
    return _learned(name, backbone, model, sha256_file(path), video, options, describe)


@ENCODERS.register("dinosaur_dinov2")
def dinosaur_dinov2(options: EncoderOptions) -> LearnedSlots:
    """Slots: the released DINOSAUR (COCO) over DINOv2 ViT-B/14 (extra.checkpoint: the .ckpt)."""
    return _released("dinosaur_dinov2", False, options)


@ENCODERS.register("videosaur_dinov2")
def videosaur_dinov2(options: EncoderOptions) -> LearnedSlots:
    """Slots: the released VIDEOSAUR (YT-VIS) over DINOv2 ViT-B/14, stateful (extra.checkpoint: the .ckpt)."""  # noqa: E501
    return _released("videosaur_dinov2", True, options)


@ENCODERS.register("videosaur_dino")
def videosaur_dino(options: EncoderOptions) -> LearnedSlots:
    """Slots: the released VIDEOSAUR (YT-VIS, `videosaur-ytvis.ckpt`) over DINO ViT-B/16 at
    224 px, stateful (extra.checkpoint: the .ckpt)."""
    return _released("videosaur_dino", True, options, default_backbone="dino_vitb16")
