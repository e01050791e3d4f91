"""A PNG gallery of slot masks: per row one held-out frame, its ground truth, the argmax masks of
each method, and the learned model's soft mask of every slot.

Shape legend: R rows, S input size, K slots.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

PALETTE = np.array(
    [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
        [0, 128, 128],
        [220, 190, 255],
        [170, 110, 40],
        [128, 0, 0],
    ],
    dtype=np.uint8,
)


def colorize(labels: np.ndarray) -> np.ndarray:
    """(S, S) ids -> (S, S, 3) uint8."""
    return PALETTE[labels % len(PALETTE)]


def save_mask_gallery(
    images: np.ndarray,
    truth: np.ndarray,
    labels: dict[str, np.ndarray],
    soft: np.ndarray,
    out_png: Path,
) -> Path:
    """images (R, S, S, 3) uint8, truth (R, S, S) ids, labels {name: (R, S, S)}, soft (R,K,S,S)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows, k = len(images), soft.shape[1]
    columns = ["frame", "ground truth", *labels, *[f"slot {i}" for i in range(k)]]
    fig = Figure(figsize=(1.3 * len(columns), 1.35 * rows))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, len(columns), squeeze=False)
    for r in range(rows):
        cells = [images[r], colorize(truth[r]), *[colorize(v[r]) for v in labels.values()]]
        cells += [(images[r] * soft[r, i][..., None]).astype(np.uint8) for i in range(k)]
        for c, cell in enumerate(cells):
            ax = axes[r, c]
            ax.imshow(cell, interpolation="nearest")
            ax.set_xticks([]), ax.set_yticks([])
            if r == 0:
                ax.set_title(columns[c], fontsize=7)
    fig.tight_layout(pad=0.2)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=80)
    return out_png
