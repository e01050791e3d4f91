"""The pretrain job: backbone features of robot video, a slot model fit on them, its masks scored.

The features come from a disk cache of every frame (`FeatureCache`) or, for video too large to
cache (`feature_cache`, `cache_limit_gb`), straight from the sources (`StreamedFeatures`).

Outputs in the checkpoint folder: `model.safetensors` + `config.json` (see `checkpoint.py`),
`loss.csv` / `loss.json` (the curve, for `dvc plots`), with `score_every` also `scores.csv` /
`scores.json` (held-out FG-ARI and mBO over training), `masks.png` (gallery), `segmentation.json`
(the final held-out scores below, with the run's seed, slots and precision; the report reads it),
and the returned metrics: FG-ARI and mBO on held-out frames of the learned model's decoder and
grouping masks, next to a random-mask baseline, per-frame k-means slots and oracle
(ground-truth) slots; each also scored with the table as background (`*_no_table`). VIDEOSAUR's
masks are scored as its slot encoder makes them: streamed over each held-out episode from its
first frame. Training keeps a resume checkpoint beside `out` (`.<name>.resume/`, see resume.py)
and removes it when the run is complete.
Shape legend: F eval frames, L clip length, N patches, D dim, K slots, S input size.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.demos.reader import DemoStore
from pipeline.errors import InputError
from pipeline.precision import precision_record, use_bf16
from pipeline.scale.distributed import Dist
from pipeline.slots import SEGMENTATION_FILE
from pipeline.slots.augment import CropViews
from pipeline.slots.checkpoint import build_model, save_checkpoint
from pipeline.slots.config import PretrainConfig
from pipeline.slots.data import (
    ClipSampler,
    FeatureBackbone,
    FeatureCache,
    VideoSource,
    build_backbone,
    entity_fractions,
    open_source,
    seg_to_input,
    split_episodes,
    upsample_masks,
)
from pipeline.slots.metrics import entity_scores, hard_labels, random_masks
from pipeline.slots.resume import ResumeCheckpoint, resume_folder, run_fingerprint
from pipeline.slots.slot_attention import kmeans
from pipeline.slots.stream import (
    Features,
    StreamedClipSampler,
    StreamedFeatures,
    cache_estimate_gb,
    use_cache,
)
from pipeline.slots.train import train

GALLERY_ROWS = 6


def open_sources(
    cfg: PretrainConfig, demos: Path | None, views: Path | None = None
) -> tuple[list[VideoSource], list[float]]:
    """The configured mixture, or the one demo store `demos` when `cfg.sources` is empty, with
    each camera of the `views` store beside it at `cfg.views_weight` (none when it is `demos`)."""
    if cfg.sources:
        return [open_source(s.path, s.format, s.camera) for s in cfg.sources], [
            s.weight for s in cfg.sources
        ]
    if demos is None:
        raise InputError("pretrain has no sources: list them under `sources:` or pass --demos")
    sources, weights = [open_source(demos, "demos")], [1.0]
    if views is not None and views.resolve() != demos.resolve():
        for camera in DemoStore(views).cameras:
            sources.append(open_source(views, "demos", camera))
            weights.append(cfg.views_weight)
    return sources, weights


Pick = tuple[int, int, int, int]
"""A scored held-out frame: source, local frame, cache row, and its episode's first cache row."""


def eval_rows(
    sources: list[VideoSource], held: list[np.ndarray], cache: Features, n: int
) -> list[Pick]:
    """Up to `n` segmented held-out frames, evenly spread."""
    rows = []
    for s, (source, episodes) in enumerate(zip(sources, held, strict=False)):
        if getattr(source, "has_seg", False):
            for e in episodes:
                local = source.starts[e] + np.arange(source.lengths[e])
                first = int(cache.offsets[s] + source.starts[e])
                rows += [(s, int(t), int(cache.offsets[s] + t), first) for t in local]
    if not rows:
        return []
    pick = np.linspace(0, len(rows) - 1, min(n, len(rows))).round().astype(int)
    return [rows[i] for i in pick]


def _learned_masks(
    model: torch.nn.Module, cfg: PretrainConfig, cache: Features, picks: list[Pick]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Decoder and grouping masks (F, K, N) of the picked frames, made as the slot encoder makes
    them: DINOSAUR per frame; VIDEOSAUR streamed over each frame's episode from its first frame,
    one step a frame (its scores cover the whole episode's recurrence, not a training clip)."""
    rows = np.array([p[2] for p in picks])
    if cfg.model == "dinosaur":
        x = torch.from_numpy(np.asarray(cache.features[rows], dtype=np.float32))
        out = model(x, generator=torch.Generator().manual_seed(0))
        return out["decoder_masks"], out["masks"]
    streamed = {}  # episode's first row -> the model run over the episode up to its last pick
    for first in sorted({p[3] for p in picks}):
        last = max(p[2] for p in picks if p[3] == first)
        x = torch.from_numpy(np.asarray(cache.features[first : last + 1], dtype=np.float32))
        streamed[first] = model(x[None], generator=torch.Generator().manual_seed(0))
    decoder = torch.stack([streamed[f]["decoder_masks"][0, r - f] for _, _, r, f in picks])
    grouping = torch.stack([streamed[f]["masks"][0, r - f] for _, _, r, f in picks])
    return decoder, grouping


def held_out_truth(
    sources: list[VideoSource], picks: list[Pick], preprocess: Any
) -> tuple[np.ndarray, np.ndarray, torch.Tensor]:
    """Cache rows (F,), raw segmentation (F, H, W) and ids at network input (F, S, S) of `picks`."""
    rows = np.array([p[2] for p in picks])
    seg = np.concatenate([sources[s].seg(slice(t, t + 1)) for s, t, *_ in picks])
    return rows, seg, seg_to_input(seg, preprocess)


@torch.inference_mode()
def evaluate(
    model: torch.nn.Module,
    cfg: PretrainConfig,
    cache: Features,
    backbone: Any,
    sources: list[VideoSource],
    picks: list[Pick],
    gallery: Path | None,
) -> dict[str, Any]:
    """Scores of learned / random / k-means / oracle masks on the picked frames (+ the gallery)."""
    if not picks:
        return {"note": "no held-out frames with segmentation: segmentation scores skipped"}
    rows, seg, truth = held_out_truth(sources, picks, backbone.preprocess)
    size, grid, k = backbone.preprocess.crop, backbone.grid, cfg.n_slots
    decoder, grouping = _learned_masks(model, cfg, cache, picks)
    feats = torch.from_numpy(np.asarray(cache.features[rows], dtype=np.float32))
    assign = kmeans(torch.nn.functional.normalize(feats, dim=-1), k)
    oracle_ids = [0, *sorted(int(i) for i in np.unique(seg) if i != 0)]
    masks = {
        "learned": decoder,
        "learned_grouping": grouping,
        "random": random_masks(len(rows), k, grid, cfg.seed),
        "kmeans": torch.nn.functional.one_hot(assign, k).permute(0, 2, 1).float(),
        "oracle": entity_fractions(truth, oracle_ids, grid).flatten(2),
    }
    labels = {name: hard_labels(upsample_masks(m, grid, size)) for name, m in masks.items()}
    scores = {name: entity_scores(lab, truth.numpy()) for name, lab in labels.items()}
    scores["eval_frames"] = len(rows)
    if gallery is not None:
        shown = np.linspace(0, len(rows) - 1, min(GALLERY_ROWS, len(rows))).round().astype(int)
        frames = np.concatenate(
            [sources[picks[i][0]].frames(slice(picks[i][1], picks[i][1] + 1)) for i in shown]
        )
        from pipeline.slots.gallery import save_mask_gallery

        soft = upsample_masks(decoder[shown], grid, size).numpy()
        save_mask_gallery(
            input_view(frames, backbone.preprocess),
            truth[shown].numpy(),
            {n: labels[n][shown] for n in ("learned", "kmeans", "oracle")},
            soft,
            gallery,
        )
    return scores


def held_out_scorer(
    cfg: PretrainConfig,
    cache: Features,
    backbone: Any,
    sources: list[VideoSource],
    picks: list[Pick],
) -> Callable[[torch.nn.Module], dict[str, float]] | None:
    """model -> {fg_ari, mbo} of its decoder masks and {grouping_fg_ari, grouping_mbo} of its
    grouping masks on the picked held-out frames (None if none)."""
    if not picks:
        return None
    _, _, truth_ids = held_out_truth(sources, picks, backbone.preprocess)
    truth = truth_ids.numpy()
    size, grid = backbone.preprocess.crop, backbone.grid

    def score(model: torch.nn.Module) -> dict[str, float]:
        decoder, grouping = _learned_masks(model, cfg, cache, picks)
        scores = entity_scores(hard_labels(upsample_masks(decoder, grid, size)), truth)
        by_group = entity_scores(hard_labels(upsample_masks(grouping, grid, size)), truth)
        return {"fg_ari": scores["fg_ari"], "mbo": scores["mbo"],
                "grouping_fg_ari": by_group["fg_ari"], "grouping_mbo": by_group["mbo"]}  # fmt: skip

    return score


def input_view(frames: np.ndarray, preprocess: Any) -> np.ndarray:
    """(B, H, W, 3) uint8 -> the (B, S, S, 3) uint8 crop the network sees."""
    x = preprocess(frames)
    mean, std = (
        torch.tensor(preprocess.mean).view(1, 3, 1, 1),
        torch.tensor(preprocess.std).view(1, 3, 1, 1),
    )
    return ((x * std + mean).clamp(0, 1) * 255).round().byte().permute(0, 2, 3, 1).numpy()


SCORE_KEYS = ("fg_ari", "mbo", "grouping_fg_ari", "grouping_mbo")


def write_segmentation(
    path: Path, cfg: PretrainConfig, precision: dict[str, Any], scores: dict[str, Any]
) -> None:
    """The final held-out scores of a trained model, with what identifies its run."""
    run = {"model": cfg.model, "seed": cfg.seed, "n_slots": cfg.n_slots, "steps": cfg.steps,
           "threads": cfg.threads, **precision}  # fmt: skip
    path.write_text(json.dumps({**run, **scores}, indent=1) + "\n")


def write_curve(curve: list[dict[str, float]], out: Path) -> None:
    """`loss.csv` / `loss.json` (training rows) and, when scored, `scores.csv` / `scores.json`
    (step, held-out FG-ARI and mBO of the decoder and the grouping masks) for `dvc plots`."""
    losses = [{k: v for k, v in row.items() if k not in SCORE_KEYS} for row in curve]
    scores = [{k: row[k] for k in ("step", *SCORE_KEYS) if k in row} for row in curve
              if "fg_ari" in row]  # fmt: skip
    _write_rows(losses, out / "loss")
    if scores:
        _write_rows(scores, out / "scores")


def _write_rows(rows: list[dict[str, float]], stem: Path) -> None:
    keys = list(dict.fromkeys(k for row in rows for k in row))
    with open(stem.with_suffix(".csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    stem.with_suffix(".json").write_text(json.dumps(rows, indent=1) + "\n")


def train_image_then_clips(
    model: torch.nn.Module,
    frames: ClipSampler,
    clips: ClipSampler,
    cfg: PretrainConfig,
    progress: bool,
    score: Callable[[torch.nn.Module], dict[str, float]] | None,
    checkpoint: ResumeCheckpoint | None = None,
    dist: Dist = Dist(),
) -> tuple[list[dict[str, float]], float]:
    """VIDEOSAUR's image phase, then its clips: two runs of `train`, each with a fresh optimiser.

    The image phase feeds batch_size * clip_len single frames (feature reconstruction alone, as
    DINOSAUR); the clip phase trains the predictor and the temporal loss at `clip_lr`. Returns
    the joined curve (steps counted over both phases) and the mean steps per second."""
    image = dataclasses.replace(
        cfg,
        steps=cfg.image_steps,
        batch_size=cfg.batch_size * cfg.clip_len,
        image_steps=0,
        clip_lr=0.0,
    )
    video = dataclasses.replace(
        cfg,
        steps=cfg.steps - cfg.image_steps,
        lr=cfg.clip_lr or cfg.lr,
        image_steps=0,
        clip_lr=0.0,
        query_noise=0.0,  # the noise falls to 0 within the image phase's first steps
    )
    first, image_rate = train(model, frames.sample, image, progress, score, checkpoint, 0, dist)
    second, clip_rate = train(model, clips.sample, video, progress, score, checkpoint, 1, dist)
    curve = first + [{**row, "step": row["step"] + image.steps} for row in second]
    phases = ((image.steps, image_rate), (video.steps, clip_rate))
    seconds = sum(steps / rate for steps, rate in phases if rate > 0)
    return curve, cfg.steps / seconds if seconds > 0 else 0.0


def open_features(
    cfg: PretrainConfig,
    sources: list[VideoSource],
    backbone: FeatureBackbone,
    crops: CropViews,
    folder: Path,
    progress: bool,
) -> tuple[Features, dict[str, Any]]:
    """The features training reads, cached in `folder` or streamed as `cfg.feature_cache` and
    the cache's estimated size decide (refused before any work when `always` is over the limit),
    and for the metrics which it is and the estimate."""
    frames = sum(int(s.lengths.sum()) for s in sources)
    patches = backbone.grid[0] * backbone.grid[1]
    estimate = cache_estimate_gb(frames, patches, backbone.width, crops.count)
    cached = use_cache(cfg.feature_cache, estimate, cfg.cache_limit_gb)
    how = f"cached in {folder}" if cached else "streamed from the sources (no cache on disk)"
    print(
        f"pretrain: features {how}; the cache would take {estimate:.3g} GB "
        f"(feature_cache {cfg.feature_cache!r}, cache_limit_gb {cfg.cache_limit_gb:g})",
        file=sys.stderr,
        flush=True,
    )
    if cached:
        features = FeatureCache.build(sources, backbone, folder, cfg.cache_batch, progress, crops)
    else:
        features = StreamedFeatures(sources, backbone, cfg.cache_batch, crops)
    return features, {
        "features": "cached" if cached else "streamed",
        "cache_estimate_gb": round(estimate, 6),
    }


def pretrain(
    cfg: PretrainConfig,
    out: Path,
    demos: Path | None = None,
    cache_dir: Path | None = None,
    progress: bool = True,
    dist: Dist = Dist(),
    views: Path | None = None,
) -> dict[str, Any]:
    """Run the whole job into the folder `out`; returns the metrics (on rank 0; {} on the other
    ranks under torchrun, which train alongside and write nothing). `views`: the store of extra
    video (`cfg.views`) mixed in beside `demos`."""
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    bf16 = use_bf16(cfg.bf16, dist.device, "slot pretraining")
    precision = precision_record(cfg.bf16, bf16, dist.device)
    cfg = dataclasses.replace(cfg, bf16=bf16)  # the run, its resume key and its config: what ran
    sources, weights = open_sources(cfg, demos, views)
    backbone = build_backbone(cfg.backbone, cfg.feature_stride, cfg.image_size,
                              final_norm=cfg.backbone_final_norm,
                              keys=cfg.sim_target == "keys")  # fmt: skip
    crops = CropViews(cfg.crop_views, cfg.crop_min_scale, cfg.seed, cfg.crop_flip)
    folder = cache_dir or out.parent / ".feature-cache"
    if not dist.main:
        dist.barrier()  # rank 0 builds the feature cache; the others then read it
    cache, storage = open_features(cfg, sources, backbone, crops, folder, progress and dist.main)
    if dist.main:
        dist.barrier()
    splits = [split_episodes(len(s.starts), cfg.holdout_fraction, cfg.seed) for s in sources]
    train_eps, held_eps = [a for a, _ in splits], [b for _, b in splits]
    torch.manual_seed(cfg.seed)
    model = build_model(cfg, backbone.dim, backbone.grid[0] * backbone.grid[1])
    if cfg.channel_norm:
        train_rows = np.concatenate(
            [
                off + s.starts[e] + np.arange(s.lengths[e])
                for s, eps, off in zip(sources, train_eps, cache.offsets, strict=False)
                for e in eps
            ]
        )
        sub = np.random.default_rng(cfg.seed).choice(
            train_rows, min(len(train_rows), 2000), replace=False
        )
        mean, std = cache.channel_stats(sub)  # over the features, not any keys beside them
        model.feature_mean, model.feature_std = mean[: backbone.dim], std[: backbone.dim]
    step = cfg.frame_step if cfg.model == "videosaur" else 1
    sampling = StreamedClipSampler if isinstance(cache, StreamedFeatures) else ClipSampler
    sampler = sampling(cache, sources, train_eps, weights, cfg.frames_per_sample, step, cfg.seed)
    picks = eval_rows(sources, held_eps, cache, cfg.eval_frames)
    score = held_out_scorer(cfg, cache, backbone, sources, picks) if cfg.score_every else None
    fingerprint = run_fingerprint(cfg, FeatureCache.key(sources, backbone))
    if cfg.image_steps:
        frames = sampling(cache, sources, train_eps, weights, 1, 1, cfg.seed + 1)
        checkpoint = ResumeCheckpoint(resume_folder(out), fingerprint, [frames, sampler])
        fit = train_image_then_clips(
            model, frames, sampler, cfg, progress, score, checkpoint, dist
        )
    else:
        checkpoint = ResumeCheckpoint(resume_folder(out), fingerprint, [sampler])
        fit = train(model, sampler.sample, cfg, progress, score, checkpoint, dist=dist)
    curve, steps_per_second = fit
    if not dist.main:
        dist.barrier()  # rank 0 writes the outputs and removes the resume checkpoint
        return {}
    out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(model, cfg, backbone.describe(), out)
    write_curve(curve, out)
    scores = evaluate(model, cfg, cache, backbone, sources, picks, out / "masks.png")
    write_segmentation(out / SEGMENTATION_FILE, cfg, precision, scores)
    checkpoint.remove()
    dist.barrier()
    last = curve[-1]
    return {
        "model": cfg.model,
        "steps": cfg.steps,
        "processes": dist.world,
        "steps_per_second": round(steps_per_second, 3),
        **precision,
        "final_loss": last["loss"],
        "final_mask_max": last["mask_max"],
        "cache_frames": len(cache.features),
        **storage,
        "sources": [s.name for s in sources],
        **scores,
    }
