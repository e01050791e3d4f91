"""The slot models' held-out segmentation beside the success of the policies trained on them.

Each pretrained model's folder holds `segmentation.json` (the pretrain stage writes it): FG-ARI
and mBO of its masks on held-out frames, with k-means and oracle slots scored on the same frames
at the same number of slots. A model is bold where it beats k-means on a score, the bar a learned
grouping has to clear to be worth its pretraining.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.report.tables import SUITE_TITLES, markdown_grid
from pipeline.slots import SEGMENTATION_FILE

SCORES = (("fg_ari", "FG-ARI"), ("mbo", "mBO"))
SUCCESS = ("Overall", "ID")


def load_slot_scores(folder: Path) -> dict[str, dict[str, Any]]:
    """model name -> its `segmentation.json`, for each `<folder>/<name>/` whose run scored
    held-out frames (a run on video without segmentation scores nothing)."""
    found = {}
    for path in sorted(folder.glob(f"*/{SEGMENTATION_FILE}")):
        try:
            record = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise InputError(f"{path} is not a JSON object of scores ({error}); rerun its "
                             "pretrain stage") from error  # fmt: skip
        if isinstance(record, dict) and isinstance(record.get("learned"), dict):
            found[path.parent.name] = record
    return found


def _score(record: dict[str, Any], masks: str, key: str) -> float | None:
    value = record.get(masks, {}).get(key)
    return float(value) if value is not None else None


def _pair(record: dict[str, Any], masks: str) -> str:
    values = [_score(record, masks, key) for key, _ in SCORES]
    return " / ".join("–" if v is None else f"{v:.3f}" for v in values)


def _learned(record: dict[str, Any], key: str) -> str:
    learned, kmeans = _score(record, "learned", key), _score(record, "kmeans", key)
    if learned is None:
        return "–"
    text = f"{learned:.3f}"
    return f"**{text}**" if kmeans is not None and learned > kmeans else text


def _run(record: dict[str, Any]) -> str:
    parts = [f"seed {record['seed']}" if "seed" in record else "",
             f"{record['n_slots']} slots" if "n_slots" in record else "",
             str(record.get("precision", ""))]  # fmt: skip
    return ", ".join(p for p in parts if p)


def slot_model_table(
    scores: dict[str, dict[str, Any]],
    general: dict[str, dict[str, dict[str, tuple[float, float]]]],
) -> str:
    """A Markdown table: one row per slot model with its run, held-out FG-ARI and mBO, k-means and
    oracle on the same frames, and, per suite of `general` (suite -> generalization table) where
    the model was an encoder, its policies' Overall and ID success (mean ± std over seeds)."""
    suites = [s for s in general if any(name in general[s] for name in scores)]
    columns = ["run", *(label for _, label in SCORES), "k-means FG-ARI / mBO",
               "oracle FG-ARI / mBO"]  # fmt: skip
    columns += [f"{SUITE_TITLES.get(s, s)} {c}" for s in suites for c in SUCCESS]
    cells = {}
    for name, record in scores.items():
        row = [_run(record), *(_learned(record, key) for key, _ in SCORES),
               _pair(record, "kmeans"), _pair(record, "oracle")]  # fmt: skip
        for suite in suites:
            success = general[suite].get(name, {})
            row += [f"{success[c][0]:.2f} ± {success[c][1]:.2f}" if c in success else "–"
                    for c in SUCCESS]  # fmt: skip
        cells[name] = row
    return markdown_grid(cells, columns, first="slot model")
