"""Stage dependencies against what the stages really used.

`missing_deps` compares, for every stage run of a traced `dvc repro` (see tests/tracing), the
`pipeline/` modules it imported and the `data/` paths it read with the deps and outs that `dvc.lock`
records for that stage: anything used and not listed is a change that would rerun nothing.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Any

import yaml

# Read by stages without being a DVC input: a cache keyed by the content it was computed from.
NOT_INPUTS = ("data/cache/",)


def stage_runs(trace_dir: Path) -> list[dict[str, Any]]:
    """The trace records of processes started as `python stages/<name>.py ...`."""
    records = [json.loads(p.read_text()) for p in sorted(trace_dir.glob("*.json"))]
    return [r for r in records if r["argv"] and r["argv"][0].startswith("stages/")]


def locked_stages(lock: Path) -> dict[str, dict[str, Any]]:
    """Stage name -> {"cmd": argv list, "deps": [paths], "outs": [paths]} from `dvc.lock`."""
    stages = yaml.safe_load(lock.read_text())["stages"]
    return {
        name: {
            "cmd": shlex.split(entry["cmd"])[1:],  # without the leading `python`
            "deps": [d["path"] for d in entry.get("deps", [])],
            "outs": [o["path"] for o in entry.get("outs", [])],
        }
        for name, entry in stages.items()
    }


def own_output(path: str, outs: list[str]) -> bool:
    """Whether `path` is one of `outs` in the making: a hidden sibling `.<name>*` of an out or of a
    folder above it (the temporary store, resume checkpoint or partial folder a stage writes
    before its rename)."""
    for out in outs:
        parts = out.rstrip("/").split("/")
        for depth in range(2, len(parts) + 1):
            parent, name = "/".join(parts[: depth - 1]), parts[depth - 1]
            if path.startswith(f"{parent}/.{name}"):
                return True
    return False


def upstream(stage: str, stages: dict[str, dict[str, Any]]) -> list[str]:
    """The deps of every stage whose outs `stage` depends on, transitively: a data path read
    there reruns this stage through the outs made from it."""
    makers = {out: name for name, s in stages.items() for out in s["outs"]}
    seen, todo, found = {stage}, [stage], []
    while todo:
        for dep in stages[todo.pop()]["deps"]:
            maker = next((m for out, m in makers.items() if covered(dep, [out])), None)
            if maker is not None and maker not in seen:
                seen.add(maker)
                todo.append(maker)
                found += [d for d in stages[maker]["deps"] if d.startswith("data/")]
    return found


def format_gaps(gaps: dict[str, list[str]]) -> str:
    """One line per stage and missing path, for an assertion message."""
    return "\n".join(f"{stage}: {path}" for stage, paths in gaps.items() for path in paths)


def covered(path: str, listed: list[str]) -> bool:
    """Whether `path` is one of `listed` or lies inside one of them."""
    return any(path == p.rstrip("/") or path.startswith(p.rstrip("/") + "/") for p in listed)


def missing_deps(
    runs: list[dict[str, Any]], stages: dict[str, dict[str, Any]]
) -> dict[str, list[str]]:
    """Stage name -> what its run used and its deps do not list: `pipeline/` modules it imported,
    and `data/` paths it read that are neither its deps, its outs, nor the inputs of the stages
    that made its deps."""
    by_cmd = {tuple(s["cmd"]): name for name, s in stages.items()}
    found: dict[str, list[str]] = {}
    for run in runs:
        name = by_cmd.get(tuple(run["argv"]))
        if name is None:
            continue  # a stage not in this lock (a test's own run)
        stage = stages[name]
        reads = [p for p in run["reads"] if not p.startswith(NOT_INPUTS)]
        reads = [p for p in reads if not own_output(p, stage["outs"])]
        gaps = [m for m in run["modules"] if not covered(m, stage["deps"])]
        data_listed = stage["deps"] + stage["outs"] + upstream(name, stages)
        gaps += [p for p in reads if not covered(p, data_listed)]
        if gaps:
            found[name] = sorted(set(gaps))
    return found


def unmatched_stages(runs: list[dict[str, Any]], stages: dict[str, dict[str, Any]]) -> list[str]:
    """Stages of the lock that no traced run matched (their trace was lost)."""
    ran = {tuple(r["argv"]) for r in runs}
    return sorted(name for name, s in stages.items() if tuple(s["cmd"]) not in ran)
