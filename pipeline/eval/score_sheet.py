"""Hand-scored rollouts (a real arm) as an evaluation: the same episode table and summary as the
evaluate stage writes, so the report puts them beside the simulated ones.

A score sheet is a CSV with a header and one row per rollout: `task`, `condition` (`id`, a name
starting with `distractors`, `textures` or `lighting`), `rollout` (the index of the start the
operator set up; the same index is the same start for every encoder, which pairs the episodes)
and `success` (1/0, true/false, yes/no); `steps` and `notes` are optional.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from pipeline.errors import InputError, MissingInputError, OutputExistsError
from pipeline.eval.metrics import write_evaluation

REQUIRED = ("task", "condition", "rollout", "success")
OPTIONAL = ("steps", "notes")
TRUE, FALSE = ("1", "true", "yes", "y"), ("0", "false", "no", "n")


def _condition(value: str, where: str) -> str:
    if value == "id" or value.startswith("distractors") or value in ("textures", "lighting"):
        return value
    raise InputError(f"{where}: condition {value!r} is not one of id, distractors[-<level>], "
                     "textures, lighting")  # fmt: skip


def _success(value: str, where: str) -> bool:
    text = value.strip().lower()
    if text in TRUE or text in FALSE:
        return text in TRUE
    raise InputError(f"{where}: success {value!r} is not one of {list(TRUE + FALSE)}")


def read_sheet(path: Path) -> list[dict[str, Any]]:
    """The sheet's rows as episode rows; a bad column, value or repeated rollout names its line."""
    if not path.is_file():
        raise MissingInputError(f"score sheet {path} does not exist")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        columns = list(reader.fieldnames or [])
        missing = [c for c in REQUIRED if c not in columns]
        extra = [c for c in columns if c not in REQUIRED + OPTIONAL]
        if missing or extra:
            raise InputError(f"{path}: columns {columns}; required {list(REQUIRED)}, optional "
                             f"{list(OPTIONAL)}")  # fmt: skip
        rows, seen = [], set()
        for line, raw in enumerate(reader, start=2):
            where = f"{path}:{line}"
            task, condition = raw["task"].strip(), _condition(raw["condition"].strip(), where)
            try:
                rollout = int(raw["rollout"])
                steps = int(raw.get("steps") or 0)
            except ValueError:
                raise InputError(f"{where}: rollout and steps must be integers, got "
                                 f"{raw['rollout']!r}, {raw.get('steps')!r}") from None  # fmt: skip
            if not task:
                raise InputError(f"{where}: empty task")
            if (task, condition, rollout) in seen:
                raise InputError(f"{where}: rollout {rollout} of {task!r} under {condition!r} "
                                 "is scored twice")  # fmt: skip
            seen.add((task, condition, rollout))
            rows.append({"task": task, "index": rollout, "seed": rollout, "condition": condition,
                         "condition_value": "{}", "success": _success(raw["success"], where),
                         "steps": steps, "seconds": 0.0})  # fmt: skip
    if not rows:
        raise InputError(f"{path} scores no rollout")
    return rows


def write_scored(sheet: Path, encoder: str, seed: int, out: Path, overwrite: bool = False) -> dict:
    """`out/episodes.parquet` and `out/summary.json` from a score sheet; returns the summary."""
    if (out / "summary.json").exists() and not overwrite:
        raise OutputExistsError(
            f"{out} already holds an evaluation; pass --overwrite to replace it"
        )
    rows = read_sheet(sheet)
    return write_evaluation(out, rows, encoder, seed, {}, {"scored_by_hand": sheet.name})
