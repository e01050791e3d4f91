"""Success metrics: per task and condition, the mean over tasks, mean +/- std across seeds, and a
stratified bootstrap confidence interval.

An episode table is a list of rows with at least `task`, `condition` and `success`.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


def success_by_task(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """condition -> task -> success rate."""
    groups: dict[tuple[str, str], list[bool]] = defaultdict(list)
    for row in rows:
        groups[(row["condition"], row["task"])].append(bool(row["success"]))
    out: dict[str, dict[str, float]] = defaultdict(dict)
    for (condition, task), values in sorted(groups.items()):
        out[condition][task] = float(np.mean(values))
    return dict(out)


def bootstrap_ci(
    rows: list[dict[str, Any]], level: float = 0.95, samples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """CI of the mean over tasks of per-task success, resampling episodes within each task."""
    by_task: dict[str, list[bool]] = defaultdict(list)
    for row in rows:
        by_task[row["task"]].append(bool(row["success"]))
    if not by_task:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = np.zeros(samples)
    for values in by_task.values():
        v = np.asarray(values, dtype=float)
        means += v[rng.integers(0, len(v), (samples, len(v)))].mean(1)
    means /= len(by_task)
    alpha = (1 - level) / 2
    return float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha))


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per condition: per-task success, their mean, a 95% bootstrap CI and the episode count."""
    table = success_by_task(rows)
    out: dict[str, Any] = {}
    for condition, tasks in table.items():
        picked = [r for r in rows if r["condition"] == condition]
        lo, hi = bootstrap_ci(picked)
        out[condition] = {"success": float(np.mean(list(tasks.values()))), "ci95": [lo, hi],
                          "episodes": len(picked), "per_task": tasks}  # fmt: skip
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
