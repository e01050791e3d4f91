"""The table columns of the paper's layout and the weights that make them from (task, condition)
strata: Distractors (the mean of the distractor conditions), Textures, Lighting, Overall (the mean
of the shifted columns) and ID (in distribution); within a condition every task weighs the same.
Shape legend: S strata.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

ID = "id"
COLUMNS = ("Distractors", "Textures", "Lighting", "Overall", "ID")
SHIFTED = ("Distractors", "Textures", "Lighting")
Stratum = tuple[str, str]  # task, condition


def column_of(condition: str) -> str:
    """The table column a condition belongs to."""
    if condition == ID:
        return "ID"
    if condition.startswith("distractors"):
        return "Distractors"
    return {"textures": "Textures", "lighting": "Lighting"}.get(condition, condition.title())


def column_weights(strata: list[Stratum]) -> dict[str, np.ndarray]:
    """column -> (S,) weights over strata: equal per condition of the column, equal per task of
    a condition; Overall is the mean of the shifted columns present."""
    tasks_of: dict[str, int] = defaultdict(int)
    conditions_of: dict[str, set[str]] = defaultdict(set)
    for _, condition in strata:
        tasks_of[condition] += 1
        conditions_of[column_of(condition)].add(condition)
    weights: dict[str, np.ndarray] = {}
    for column, conditions in conditions_of.items():
        weights[column] = np.array(
            [1 / (len(conditions) * tasks_of[c]) if c in conditions else 0.0 for _, c in strata]
        )
    shifted = [weights[c] for c in SHIFTED if c in weights]
    if shifted:
        weights["Overall"] = np.mean(shifted, axis=0)
    return {c: weights[c] for c in COLUMNS if c in weights}


def task_weights(strata: list[Stratum], condition: str = ID) -> dict[str, np.ndarray]:
    """task -> (S,) one-hot weights on its stratum under `condition`."""
    return {
        task: np.array([float(s == (task, condition)) for s in strata])
        for task, c in sorted(strata)
        if c == condition
    }
