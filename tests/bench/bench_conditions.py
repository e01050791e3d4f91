"""Bench of the visual conditions: expert success per task x condition, and render cost vs `id`.

Each episode draws its own eval value (seeds from `seed_for("eval", ...)`) and runs the scripted
expert until success or the horizon. Render cost: per task, one env per condition is reset to the
first eval episode and the envs render in turn, frame by frame, so that machine load hits all of
them alike; each condition's cost is its median frame time over all tasks as a ratio to `id`'s.

    pytest tests/bench/bench_conditions.py -s -m bench
    python tests/bench/bench_conditions.py --episodes 5 --size 128
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, field

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from pipeline.envs.base import RenderSettings
from pipeline.envs.conditions import CONDITIONS, make_env
from pipeline.envs.metaworld_tasks import PAPER_TASKS
from pipeline.seeding import seed_for


@dataclass
class Cell:
    """The results of one task x condition."""

    successes: int = 0
    episodes: int = 0
    steps: list[int] = field(default_factory=list)  # steps to success of the successful episodes
    frame_s: list[float] = field(default_factory=list)  # seconds per rendered frame


def run_episode(task: str, condition: str, settings: RenderSettings, seed: int) -> tuple[bool, int]:
    """One expert episode without rendering; returns (success, steps)."""
    env, _ = make_env(task, settings, condition, "eval", seed)
    try:
        state = env.reset(seed)
        for step in range(1, env.max_steps + 1):
            result = env.step(env.expert_action(state))
            state = result.state
            if result.success:
                return True, step
        return False, env.max_steps
    finally:
        env.close()


def time_renders(
    task: str, conditions: tuple[str, ...], settings: RenderSettings, rounds: int
) -> dict[str, list[float]]:
    """Seconds per frame of each condition's env, rendering in turn for `rounds` rounds."""
    seed = seed_for("eval", 0, task, 0)
    envs = {c: make_env(task, settings, c, "eval", seed)[0] for c in conditions}
    times: dict[str, list[float]] = {c: [] for c in conditions}
    try:
        for env in envs.values():
            env.reset(seed)
            env.render()  # warm up: first frames upload textures
        for _ in range(rounds):
            for condition, env in envs.items():
                start = time.perf_counter()
                env.render()
                times[condition].append(time.perf_counter() - start)
    finally:
        for env in envs.values():
            env.close()
    return times


def run_bench(
    tasks: tuple[str, ...],
    conditions: tuple[str, ...],
    episodes: int,
    settings: RenderSettings,
    rounds: int = 40,
) -> dict[tuple[str, str], Cell]:
    """Every task x condition for `episodes` expert episodes, and `rounds` timed frames."""
    cells = {(t, c): Cell() for t in tasks for c in conditions}
    for task in tasks:
        for condition, frame_s in time_renders(task, conditions, settings, rounds).items():
            cells[task, condition].frame_s = frame_s
        for index in range(episodes):
            seed = seed_for("eval", 0, task, index)
            for condition in conditions:
                cell = cells[task, condition]
                success, steps = run_episode(task, condition, settings, seed)
                cell.episodes += 1
                cell.successes += int(success)
                cell.steps += [steps] if success else []
    return cells


def render_ratios(
    cells: dict[tuple[str, str], Cell], conditions: tuple[str, ...]
) -> dict[str, tuple[float, float]]:
    """Median seconds per frame of each condition over all tasks, and its ratio to `id`'s."""
    medians = {
        c: float(np.median([s for (_, cc), cell in cells.items() if cc == c for s in cell.frame_s]))
        for c in conditions
    }
    base = medians.get("id", float("nan"))
    return {c: (medians[c], medians[c] / base) for c in conditions}


def format_table(
    cells: dict[tuple[str, str], Cell], tasks: tuple[str, ...], conditions: tuple[str, ...]
) -> str:
    """Success counts per task x condition, then the render cost row."""
    width = max(len(c) for c in conditions) + 2
    lines = [f"{'task':<16}" + "".join(f"{c:>{width}}" for c in conditions)]
    for task in tasks:
        row = [f"{cells[task, c].successes}/{cells[task, c].episodes}" for c in conditions]
        lines.append(f"{task:<16}" + "".join(f"{r:>{width}}" for r in row))
    totals = [
        sum(cells[t, c].successes for t in tasks) / sum(cells[t, c].episodes for t in tasks)
        for c in conditions
    ]
    lines.append(f"{'success rate':<16}" + "".join(f"{r:>{width}.2f}" for r in totals))
    steps = [np.mean([n for t in tasks for n in cells[t, c].steps] or [np.nan]) for c in conditions]
    lines.append(f"{'steps to succ.':<16}" + "".join(f"{n:>{width}.1f}" for n in steps))
    ratios = render_ratios(cells, conditions)
    lines.append(
        f"{'render ms':<16}" + "".join(f"{1e3 * ratios[c][0]:>{width}.2f}" for c in conditions)
    )
    lines.append(
        f"{'render / id':<16}" + "".join(f"{ratios[c][1]:>{width}.2f}" for c in conditions)
    )
    return "\n".join(lines)


def bench(episodes: int = 3, size: int = 128, camera: str = "corner") -> dict:
    """Run the bench over the paper's tasks and every condition; print and return the results."""
    settings = RenderSettings(cameras=(camera,), height=size, width=size, quality="fast")
    conditions = CONDITIONS.names()
    start = time.perf_counter()
    cells = run_bench(PAPER_TASKS, conditions, episodes, settings)
    print(f"\nexpert success, {episodes} eval episodes per cell; {camera} {size}px fast render")
    print(format_table(cells, PAPER_TASKS, conditions))
    print(f"bench took {time.perf_counter() - start:.0f} s")
    return cells


def _bench_selected(config: pytest.Config) -> bool:
    return "bench" in (config.getoption("markexpr") or "")


@pytest.mark.bench
def test_bench_conditions(request: pytest.FixtureRequest) -> None:
    if not _bench_selected(request.config):
        pytest.skip("a bench: run it with -m bench")
    episodes = int(os.environ.get("BENCH_EPISODES", "3"))
    cells = bench(episodes=episodes)
    assert len(cells) == len(PAPER_TASKS) * len(CONDITIONS)
    assert all(cell.episodes == episodes and cell.frame_s for cell in cells.values())


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--camera", default="corner")
    args = parser.parse_args()
    bench(args.episodes, args.size, args.camera)
