"""An evaluation's files and its summary: per condition, success per task, their mean and an
interval from `pipeline.eval.bootstrap` (one policy seed: scenes are its only resampled level).

An episode table is a list of rows with at least `task`, `condition`, `seed` and `success`.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.eval.bootstrap import design_of, intervals


def success_by_task(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """condition -> task -> success rate."""
    groups: dict[tuple[str, str], list[bool]] = defaultdict(list)
    for row in rows:
        groups[(row["condition"], row["task"])].append(bool(row["success"]))
    out: dict[str, dict[str, float]] = defaultdict(dict)
    for (condition, task), values in sorted(groups.items()):
        out[condition][task] = float(np.mean(values))
    return dict(out)


def summarize(
    rows: list[dict[str, Any]], confidence: float = 0.95, resamples: int = 2000
) -> dict[str, Any]:
    """Per condition: per-task success, their mean, its bootstrap interval over scenes and the
    episode count."""
    table = success_by_task(rows)
    design = design_of(rows)
    weights = {c: np.array([1 / len(table[c]) if s[1] == c else 0.0 for s in design.strata])
               for c in table}  # fmt: skip
    found = intervals(design, weights, confidence, resamples, np.random.default_rng(0))
    out: dict[str, Any] = {}
    for condition, tasks in table.items():
        ci = found[condition]
        out[condition] = {"success": float(np.mean(list(tasks.values()))), "ci95": [ci.lo, ci.hi],
                          "interval": {"confidence": confidence, "unit": "scene",
                                       "agreed": ci.agreed},
                          "episodes": sum(r["condition"] == condition for r in rows),
                          "per_task": tasks}  # fmt: skip
    return out


def across_seeds(summaries: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """condition -> mean and std (ddof 0, as the paper's tables) of the per-seed success."""
    values: dict[str, list[float]] = defaultdict(list)
    for summary in summaries:
        for condition, entry in summary.items():
            values[condition].append(entry["success"])
    return {
        c: {"mean": float(np.mean(v)), "std": float(np.std(v)), "seeds": len(v)}
        for c, v in values.items()
    }


def write_evaluation(
    out: Path, rows: list[dict[str, Any]], encoder: str, seed: int, timings: dict, check: dict
) -> dict[str, Any]:
    """An evaluation's files, as the report reads them: `episodes.parquet` (the rows with the
    encoder and policy seed) and `summary.json` (per-condition success); returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    table = [{**r, "encoder": encoder, "policy_seed": seed} for r in rows]
    pq.write_table(pa.Table.from_pylist(table), out / "episodes.parquet")
    summary = {"encoder": encoder, "seed": seed, "conditions": summarize(rows),
               "timings": timings, "check": check}  # fmt: skip
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
