"""The render stage in two worker processes against one, on the same demonstrations.

Run: `pytest tests/bench/bench_render_workers.py -s -m bench`. Per suite, renders the same
demonstrations with `workers: 1` and `workers: 2`, interleaved, and prints the median frames/s of
each and their ratio (goal >= 1.4 on 2 cores; the two stores are byte-identical, tested in
tests/demos/test_render_pool.py). Worker start-up (spawn, imports, env builds) is counted.
"""

from __future__ import annotations

import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import pytest

from pipeline.config import RenderConfig
from pipeline.demos.render import render_demos

CFGS = {
    "metaworld": RenderConfig(tasks=("button-press", "drawer-open", "hammer"), demos_per_task=10,
                              cameras=("corner2",), quality="light"),  # the default's
    "libero": RenderConfig(tasks=("k1-put-the-black-bowl-on-the-plate",
                                  "k7-put-the-white-bowl-on-the-plate"), demos_per_task=3,
                           cameras=("agentview",), quality="fast", horizon=300),
}  # fmt: skip
GOAL = 1.4


def frames_per_second(suite: str, cfg: RenderConfig) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        summary = render_demos(suite, cfg, Path(tmp) / "demos", progress=False)
        return summary.frames / (time.perf_counter() - started)


@pytest.mark.bench
@pytest.mark.parametrize("suite", sorted(CFGS))
def test_two_render_workers_against_one(suite):
    import warnings

    warnings.simplefilter("ignore", UserWarning)
    one, two = [], []
    for _ in range(2):  # interleaved, so machine noise hits both sides alike
        one.append(frames_per_second(suite, CFGS[suite]))
        two.append(frames_per_second(suite, dataclasses.replace(CFGS[suite], workers=2)))
    ratio = statistics.median(two) / statistics.median(one)
    print(f"\nrender {suite}: 2 workers {statistics.median(two):.1f} frames/s, 1 worker "
          f"{statistics.median(one):.1f} frames/s: ratio {ratio:.2f} (goal {GOAL})")  # fmt: skip
    assert ratio >= GOAL
