import numpy as np
import pytest

from pipeline.eval.metrics import across_seeds, success_by_task, summarize
from pipeline.report.paired import success_intervals


def rows(spec):
    return [
        {"task": t, "condition": c, "success": s, "seed": i} for i, (t, c, s) in enumerate(spec)
    ]


TABLE = rows(
    [
        ("a", "id", 1),
        ("a", "id", 1),
        ("a", "id", 0),
        ("a", "id", 1),
        ("b", "id", 0),
        ("b", "id", 1),
        ("a", "lighting", 0),
        ("a", "lighting", 0),
        ("b", "lighting", 1),
        ("b", "lighting", 1),
    ]
)


def test_success_per_task_and_mean_over_tasks():
    table = success_by_task(TABLE)
    assert table == {"id": {"a": 0.75, "b": 0.5}, "lighting": {"a": 0.0, "b": 1.0}}
    summary = summarize(TABLE)
    assert summary["id"]["success"] == pytest.approx(0.625)  # tasks weigh the same, not episodes
    assert summary["lighting"]["success"] == pytest.approx(0.5) and summary["id"]["episodes"] == 6


def test_the_summary_interval_brackets_the_mean_and_is_the_reports():
    summary = summarize(TABLE)
    lo, hi = summary["id"]["ci95"]
    assert lo <= 0.625 <= hi and hi - lo > 0.1
    assert summary["id"]["interval"] == {"confidence": 0.95, "unit": "scene", "agreed": False}
    columns, _ = success_intervals(TABLE, 0.95, 2000)
    assert (columns["ID"].lo, columns["ID"].hi) == (lo, hi)  # one statistics module for both
    certain = summarize(rows([("a", "id", 1)] * 10))["id"]
    assert certain["interval"]["agreed"] and 0.6 < certain["ci95"][0] < 1 == certain["ci95"][1]


def test_across_seeds_mean_and_std():
    seeds = [{"id": {"success": 0.5}}, {"id": {"success": 1.0}}, {"id": {"success": 0.75}}]
    result = across_seeds(seeds)["id"]
    assert result["mean"] == pytest.approx(0.75)
    assert result["std"] == pytest.approx(np.std([0.5, 1.0, 0.75]))
    assert result["seeds"] == 3
