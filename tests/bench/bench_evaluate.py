"""Evaluate throughput: this tree against an older commit's on the same work, and a bare loop.

Each side runs `evaluate_probe.py` in its own process, interleaved, `MANIREP_BENCH_REPEATS`
times (default 3): the rollout loop of the commit `MANIREP_BENCH_OLD` (default 63f6a22, the last
one whose env slots waited for the slowest episode of a wave and encoded finished envs) rendering
`fast`, this tree's loop rendering `fast`, this tree's loop at the default profile's render
quality (`render.metaworld.quality` in params.yaml), and the bare loop at that quality (same env
steps, renders, encoder and policy steps, nothing around them). Prints median env steps/s,
new/old and new/bare, and checks that every side did the same env steps with the same successes
(the experts act on the state and the untrained policy never succeeds, whatever the renders).

Run: `pytest tests/bench/bench_evaluate.py -m bench -s` (about 45 min with both workloads at 3
repeats on 2 cores; the first workload's lines come after about 15).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.conftest import REPO

PROBE = Path(__file__).with_name("evaluate_probe.py")
OLD = os.environ.get("MANIREP_BENCH_OLD", "63f6a22")
REPEATS = int(os.environ.get("MANIREP_BENCH_REPEATS", "3"))
WORKLOADS = {  # name -> (rollouts per task, env slots, worker processes, horizon)
    "default profile: 4 per task, 12 envs, 2 workers": (4, 12, 2, 200),
    "more rollouts: 10 per task, 12 envs, 2 workers": (10, 12, 2, 200),
}
DEFAULT_QUALITY = yaml.safe_load((REPO / "params.yaml").read_text())["render"]["metaworld"][
    "quality"
]


def tree_at(commit: str, into: Path) -> Path:
    """The `pipeline` package of `commit`, unpacked into `into`."""
    into.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", commit, "pipeline"], cwd=REPO, capture_output=True,
                             check=True).stdout  # fmt: skip
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def probe(
    tree: Path, mode: str, workload: tuple[int, ...], cwd: Path, quality: str = "fast"
) -> dict:
    """One timed run of the probe with `tree`'s `pipeline` first on the path."""
    env = {**os.environ, "PYTHONPATH": str(tree), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "MANIREP_PROBE_QUALITY": quality}  # fmt: skip
    done = subprocess.run([sys.executable, str(PROBE), mode, *map(str, workload)], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=1800)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.bench
def test_evaluate_against_the_old_loop_and_a_bare_loop(tmp_path):
    old = tree_at(OLD, tmp_path / "old")
    sides = {  # side -> (tree, probe mode, render quality)
        "old": (old, "pipeline", "fast"),
        "new, fast": (REPO, "pipeline", "fast"),
        "new": (REPO, "pipeline", DEFAULT_QUALITY),
        "bare": (REPO, "bare", DEFAULT_QUALITY),
    }
    for name, workload in WORKLOADS.items():
        runs: dict[str, list[dict]] = {side: [] for side in sides}
        for _ in range(REPEATS):
            for side, (tree, mode, quality) in sides.items():
                runs[side].append(probe(tree, mode, workload, tmp_path, quality))
        work = {side: {(r["steps"], r["successes"]) for r in rs} for side, rs in runs.items()}
        assert len(set().union(*work.values())) == 1, f"the sides did different work: {work}"
        rate = {side: statistics.median(r["steps"] / r["seconds"] for r in rs)
                for side, rs in runs.items()}  # fmt: skip
        steps, successes = next(iter(work["new"]))
        print(f"\n{name}: {steps} env steps, {successes} successes, median of {REPEATS}")
        print(f"  (new and bare render {DEFAULT_QUALITY!r}, old and 'new, fast' render 'fast')")
        for side in sides:
            print(f"  {side:9s} {rate[side]:6.1f} env steps/s")
        print(f"  new / old  {rate['new'] / rate['old']:.2f}")
        print(f"  new, fast / old  {rate['new, fast'] / rate['old']:.2f}")
        print(f"  new / bare {rate['new'] / rate['bare']:.2f}")
        timings = runs["new"][0].get("timings", {})
        went = ", ".join(f"{k} {v:.1f}" for k, v in timings.items())
        print(f"  new, where the time went (s): {went}")


@pytest.mark.bench
def test_light_quality_against_fast(tmp_path):
    """The default profile's evaluate work rendered `light` against `fast`, this tree, one run."""
    workload = WORKLOADS["default profile: 4 per task, 12 envs, 2 workers"]
    runs: dict[str, list[dict]] = {"fast": [], "light": []}
    for _ in range(REPEATS):
        for quality in runs:
            runs[quality].append(probe(REPO, "pipeline", workload, tmp_path, quality))
    steps = {quality: {r["steps"] for r in rs} for quality, rs in runs.items()}
    assert steps["fast"] == steps["light"], f"the qualities did different work: {steps}"
    rate = {quality: statistics.median(r["steps"] / r["seconds"] for r in rs)
            for quality, rs in runs.items()}  # fmt: skip
    print(f"\nlight against fast: {next(iter(steps['fast']))} env steps, median of {REPEATS}")
    for quality, rs in runs.items():
        env = statistics.median(r["timings"]["env"] for r in rs)
        print(f"  {quality:5s} {rate[quality]:6.1f} env steps/s (env {env:.1f} s)")
    print(f"  light / fast {rate['light'] / rate['fast']:.2f}")
    assert rate["light"] > rate["fast"]
