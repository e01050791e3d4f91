"""Tables in the paper's layout, from the evaluate stage's summaries.

Generalization columns: Distractors (the mean of the distractor conditions), Textures, Lighting,
Overall (the mean of the shifted conditions) and ID (in distribution); mean +/- std over seeds.
A summary is the `summary.json` the evaluate stage writes for one (encoder, seed).
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.eval.columns import COLUMNS, ID, column_weights

__all__ = ["COLUMNS", "ID"]


def load_summaries(root: Path) -> dict[str, list[dict[str, Any]]]:
    """encoder -> its per-seed summaries, from `<root>/<encoder>/<seed>/summary.json`."""
    found: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for path in sorted(root.glob("*/*/summary.json")):
        summary = json.loads(path.read_text())
        summary["path"] = str(path.parent)
        found[summary["encoder"]].append(summary)
    return dict(found)


def seed_scores(summary: dict[str, Any]) -> dict[str, float]:
    """One seed's success per column, weighted as the report's intervals are."""
    strata = [(t, c) for c, entry in summary["conditions"].items() for t in entry["per_task"]]
    values = np.array([summary["conditions"][c]["per_task"][t] for t, c in strata])
    return {column: float(values @ w) for column, w in column_weights(strata).items()}


def generalization_table(
    summaries: dict[str, list[dict[str, Any]]],
) -> dict[str, dict[str, tuple[float, float]]]:
    """encoder -> column -> (mean, std over seeds)."""
    table = {}
    for encoder, runs in summaries.items():
        per_seed = [seed_scores(s) for s in runs]
        table[encoder] = {
            column: (float(np.mean([s[column] for s in per_seed])),
                     float(np.std([s[column] for s in per_seed])))
            for column in COLUMNS if all(column in s for s in per_seed)
        }  # fmt: skip
    return table


SUITE_TITLES = {"metaworld": "MetaWorld", "libero": "LIBERO-90", "so100": "SO-100 (sim)",
                "so100_real": "SO-100 (real)"}  # fmt: skip


def environment_table(
    suites: dict[str, dict[str, dict[str, tuple[float, float]]]],
) -> dict[str, dict[str, tuple[float, float]]]:
    """suite -> generalization table  ->  encoder -> environment -> in-distribution (mean, std);
    with more than one suite, an Average column (mean of the suites' means)."""
    table: dict[str, dict[str, tuple[float, float]]] = defaultdict(dict)
    for suite, general in suites.items():
        for encoder, row in general.items():
            if "ID" in row:
                table[encoder][SUITE_TITLES.get(suite, suite)] = row["ID"]
    if len(suites) > 1:
        for row in table.values():
            if len(row) == len(suites):
                row["Average"] = (float(np.mean([m for m, _ in row.values()])), float("nan"))
    return dict(table)


def per_task_table(
    summaries: dict[str, list[dict[str, Any]]], condition: str = ID
) -> dict[str, dict[str, tuple[float, float]]]:
    """encoder -> task -> (mean, std over seeds) under `condition`."""
    table = {}
    for encoder, runs in summaries.items():
        tasks: dict[str, list[float]] = defaultdict(list)
        for s in runs:
            for task, value in s["conditions"].get(condition, {}).get("per_task", {}).items():
                tasks[task].append(value)
        table[encoder] = {
            t: (float(np.mean(v)), float(np.std(v))) for t, v in sorted(tasks.items())
        }
    return table


def markdown_grid(cells: dict[str, list[str]], columns: list[str], first: str = "encoder") -> str:
    """A Markdown table: one row per key of `cells`, its texts under `columns`."""
    lines = [f"| {first} | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    lines += [f"| {name} | " + " | ".join(row) + " |" for name, row in cells.items()]
    return "\n".join(lines)


def markdown(
    table: dict[str, dict[str, tuple[float, float]]], columns: list[str], first: str = "encoder"
) -> str:
    """A Markdown table of mean +/- std cells (the best mean of each column in bold)."""
    best = {
        c: max((row[c][0] for row in table.values() if c in row), default=None) for c in columns
    }

    def cell(row: dict[str, tuple[float, float]], c: str) -> str:
        if c not in row:
            return ""
        mean, std = row[c]
        text = f"{mean:.2f}" if np.isnan(std) else f"{mean:.2f} ± {std:.2f}"
        return f"**{text}**" if mean == best[c] else text

    return markdown_grid(
        {n: [cell(r, c) for c in columns] for n, r in table.items()}, columns, first
    )
