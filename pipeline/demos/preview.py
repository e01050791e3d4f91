"""Contact sheets: what a demo store holds, at a glance, one PNG per task.

Rows are episodes, columns evenly spaced steps from the first frame to the last; every camera of
the store is shown side by side in each cell.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from pipeline.demos.reader import DemoStore


def _cell(store: DemoStore, index: int) -> np.ndarray:
    """All cameras of frame `index`, side by side: (H, V*W, 3)."""
    return np.concatenate([store.array(f"frames/{c}")[index] for c in store.cameras], axis=1)


def contact_sheet(store: DemoStore, task: str, episodes: int = 4, steps: int = 8) -> Image.Image:
    """A grid of `episodes` rows x `steps` columns of frames of `task`, labelled with step
    numbers."""
    chosen = store.episodes_of(task)[:episodes]
    rows = []
    for episode in chosen:
        window = store.episode_slice(int(episode))
        picks = np.linspace(window.start, window.stop - 1, steps).round().astype(int)
        rows.append(np.concatenate([_cell(store, int(i)) for i in picks], axis=1))
    sheet = Image.fromarray(np.concatenate(rows, axis=0))
    draw = ImageDraw.Draw(sheet)
    cell_h = sheet.height // len(rows)
    cell_w = sheet.width // steps
    for r, episode in enumerate(chosen):
        window = store.episode_slice(int(episode))
        picks = np.linspace(0, window.stop - window.start - 1, steps).round().astype(int)
        for c, t in enumerate(picks):
            draw.text(
                (c * cell_w + 3, r * cell_h + 2), f"ep{int(episode)} t={t}", fill=(255, 255, 0)
            )
    return sheet


def write_contact_sheets(
    store: DemoStore, out_dir: Path, episodes: int = 4, steps: int = 8
) -> list[Path]:
    """One `<task>.png` contact sheet per task of `store` under `out_dir`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for task in store.tasks:
        path = out_dir / f"{task}.png"
        contact_sheet(store, task, episodes, steps).save(path)
        paths.append(path)
    return paths
