"""Segmentation scores of slot masks against ground-truth entity maps: FG-ARI and mBO.

FG-ARI: the adjusted Rand index between predicted and true labels over foreground pixels (ids not
in `ignore`, by default the background 0), averaged over images. mBO: for each true entity, the best
IoU of any predicted mask, averaged over entities (and per group: table 1, robot 2, objects 3..).
Inputs are hard label maps: (B, H, W) predicted slot ids and (B, H, W) true entity ids.
"""

from __future__ import annotations

import numpy as np
import torch

TABLE_ID, ROBOT_ID = 1, 2  # entity ids of the stored segmentation (0 background, 3.. objects)
ENTITY_GROUPS = {"table": (TABLE_ID,), "robot": (ROBOT_ID,)}  # every other id is an object


def _pairs(x: np.ndarray) -> float:
    return float((x * (x - 1) / 2).sum())


def adjusted_rand_index(true: np.ndarray, pred: np.ndarray) -> float:
    """ARI of two flat labelings (1.0 when both put everything in one group)."""
    _, t = np.unique(true, return_inverse=True)
    _, p = np.unique(pred, return_inverse=True)
    table = np.zeros((t.max() + 1, p.max() + 1), dtype=np.float64)
    np.add.at(table, (t, p), 1)
    index = _pairs(table)
    a, b, n = (
        _pairs(table.sum(1)),
        _pairs(table.sum(0)),
        _pairs(np.array([len(t)], dtype=np.float64)),
    )
    expected = a * b / n if n > 0 else 0.0
    top = 0.5 * (a + b) - expected
    return 1.0 if top == 0 else (index - expected) / top


def fg_ari(pred: np.ndarray, true: np.ndarray, ignore: tuple[int, ...] = (0,)) -> float:
    """Mean over images of the ARI on pixels whose true id is not in `ignore` (NaN if none)."""
    scores = []
    for p, t in zip(pred, true, strict=False):
        keep = ~np.isin(t, ignore)
        if keep.sum() > 1:
            scores.append(adjusted_rand_index(t[keep], p[keep]))
    return float(np.mean(scores)) if scores else float("nan")


def best_overlaps(
    pred: np.ndarray, true: np.ndarray, ignore: tuple[int, ...] = (0,)
) -> list[tuple[int, float]]:
    """(entity id, best IoU over predicted masks) for every true entity of every image."""
    out = []
    for p, t in zip(pred, true, strict=False):
        labels = np.unique(p)
        for entity in np.unique(t):
            if entity in ignore:
                continue
            gt = t == entity
            ious = [(gt & (p == k)).sum() / (gt | (p == k)).sum() for k in labels]
            out.append((int(entity), float(max(ious))))
    return out


def mbo(pred: np.ndarray, true: np.ndarray, ignore: tuple[int, ...] = (0,)) -> float:
    """Mean best overlap over all true entities of all images (NaN if none)."""
    overlaps = best_overlaps(pred, true, ignore)
    return float(np.mean([iou for _, iou in overlaps])) if overlaps else float("nan")


def segmentation_scores(
    pred: np.ndarray, true: np.ndarray, ignore: tuple[int, ...] = (0,)
) -> dict[str, float]:
    """FG-ARI, mBO and the mean best overlap per group (table, robot, objects)."""
    overlaps = best_overlaps(pred, true, ignore)
    scores = {"fg_ari": fg_ari(pred, true, ignore), "mbo": mbo(pred, true, ignore)}
    grouped: dict[str, list[float]] = {"table": [], "robot": [], "objects": []}
    for entity, iou in overlaps:
        group = next((g for g, ids in ENTITY_GROUPS.items() if entity in ids), "objects")
        grouped[group].append(iou)
    scores.update({f"bo_{g}": float(np.mean(v)) if v else float("nan") for g, v in grouped.items()})
    return {k: round(v, 4) for k, v in scores.items()}


def entity_scores(labels: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """The standard scores (background ignored) plus FG-ARI and mBO with the table counted as
    background too (`*_no_table`: how well the robot and the objects are grouped)."""
    no_table = segmentation_scores(labels, truth, ignore=(0, TABLE_ID))
    return {
        **segmentation_scores(labels, truth),
        "fg_ari_no_table": no_table["fg_ari"],
        "mbo_no_table": no_table["mbo"],
    }


def hard_labels(masks: torch.Tensor) -> np.ndarray:
    """(B, K, H, W) soft masks -> (B, H, W) argmax slot ids."""
    return masks.argmax(dim=1).numpy()


def random_masks(batch: int, n_slots: int, grid: tuple[int, int], seed: int = 0) -> torch.Tensor:
    """The random baseline: (B, K, N) masks with an independent random slot per patch."""
    g = torch.Generator().manual_seed(seed)
    ids = torch.randint(n_slots, (batch, grid[0] * grid[1]), generator=g)
    return torch.nn.functional.one_hot(ids, n_slots).permute(0, 2, 1).float()
