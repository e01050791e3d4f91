"""The render job: N successful scripted-expert demonstrations per task into a demo store.

Each demonstration is tried with seeds from `seed_for("demo", base, task, index, attempt)`; a
failed try is counted and retried with the next attempt's seed. A try runs the expert once without
rendering (cheap), and only a successful one is replayed with rendering (the episode of a seed is
bit-identical across runs), so failures never cost render time. `workers` processes can render
demonstrations side by side (render_pool.py).
Shape legend: L episode length, H, W image size, S state, P proprio, A action.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from pipeline.config import RenderConfig
from pipeline.demos.render_pool import RenderPool
from pipeline.demos.schema import SCHEMA, demo_arrays
from pipeline.demos.writer import StoreWriter
from pipeline.envs.base import SUITES, Env, RenderSettings, require_known
from pipeline.envs.scenes import CleanScene, EnvCache, SceneFactory
from pipeline.errors import InputError
from pipeline.mapping import to_mapping
from pipeline.seeding import seed_for


@dataclass(frozen=True)
class RenderSummary:
    """What a render run did."""

    episodes: int
    rendered_episodes: int
    frames: int
    retries: int
    seconds: float
    tries: dict[str, tuple[int, int]] = field(default_factory=dict)
    """task -> (successful tries, tries) of the expert over the demos rendered now."""

    def expert_success(self) -> dict[str, float]:
        """The expert's success rate per task over this run's tries."""
        return {task: ok / n for task, (ok, n) in self.tries.items() if n}

    @property
    def steps_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0

    def as_dict(self) -> dict[str, float]:
        return {
            "episodes": self.episodes,
            "rendered_episodes": self.rendered_episodes,
            "frames": self.frames,
            "retries": self.retries,
            "seconds": round(self.seconds, 2),
            "frames_per_second": round(self.steps_per_second, 2),
            "expert_success": {t: round(r, 4) for t, r in self.expert_success().items()},
        }


def expert_succeeds(env: Env, seed: int, horizon: int) -> int | None:
    """Run the expert without rendering; the step of first success, or None."""
    state = env.reset(seed)
    for t in range(horizon):
        step = env.step(env.expert_action(state))
        state = step.state
        if step.success:
            return t
    return None


def record_episode(env: Env, seed: int, steps: int, segmentation: bool) -> dict[str, np.ndarray]:
    """Run the expert for `steps` steps, rendering every camera before each action."""
    cameras = env.settings.cameras
    out: dict[str, list] = {
        name: [] for name in ("state", "proprio", "action", "reward", "success")
    }
    for camera in cameras:
        out[f"frames/{camera}"] = []
        if segmentation:
            out[f"seg/{camera}"] = []
    state = env.reset(seed)
    for _ in range(steps):
        for camera, frame in env.render().items():
            out[f"frames/{camera}"].append(frame)
        if segmentation:
            for camera, ids in env.segment().items():
                out[f"seg/{camera}"].append(ids)
        action = env.expert_action(state)
        out["state"].append(state)
        out["proprio"].append(env.proprio())
        step = env.step(action)
        out["action"].append(action)
        out["reward"].append(step.reward)
        out["success"].append(step.success)
        state = step.state
    return {name: np.stack(values) for name, values in out.items()}


def render_request(suite: str, cfg: RenderConfig, tasks: tuple[str, ...]) -> dict[str, Any]:
    """Everything that determines a demo store's content (its attributes' 'request')."""
    request = to_mapping(cfg)
    request.update(suite=suite, tasks=list(tasks), schema=SCHEMA, fps=SUITES.get(suite).fps)
    for layout_only in ("chunk_frames", "shard_frames", "workers"):
        request.pop(layout_only)
    return request


def render_demos(
    suite_name: str,
    cfg: RenderConfig,
    out: Path,
    scenes: SceneFactory | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> RenderSummary:
    """Render `cfg.demos_per_task` demonstrations of every task of `cfg` into the store at `out`.

    Args:
        suite_name: a registered suite, e.g. 'metaworld'.
        cfg: the suite's render section.
        out: the finished store's path; must not exist unless `overwrite`.
        scenes: draws and builds the scene of each episode; the clean scene by default.
        overwrite: replace an existing store (only once the new one is complete).
        progress: show a progress bar.

    With `cfg.workers` > 1 the demonstrations are rendered in that many spawned processes (the
    scene factory is pickled to each) and written in the same order, so the store is the same.
    """
    suite = SUITES.get(suite_name)
    tasks = check_request(suite_name, cfg)
    settings = RenderSettings(cfg.cameras, *cfg.resolution, cfg.quality, cfg.segmentation)
    arrays = demo_arrays(
        cfg.cameras, *cfg.resolution, cfg.segmentation,
        suite.state_dim, suite.proprio_dim, suite.action_dim,
    )  # fmt: skip
    request = render_request(suite_name, cfg, tasks)
    writer = StoreWriter(
        out, SCHEMA, arrays, request, cfg.chunk_frames, cfg.shard_frames, overwrite
    )
    envs = EnvCache(scenes or CleanScene(suite_name, settings))
    done = writer.done()
    jobs = [(task, task_id, index) for task_id, task in enumerate(tasks)
            for index in range(cfg.demos_per_task) if (task, index) not in done]  # fmt: skip
    workers = min(cfg.workers, len(jobs))
    frames_before = writer.frames
    retries, rendered = 0, 0
    tries: dict[str, tuple[int, int]] = {}
    started = time.perf_counter()
    bar = tqdm(total=len(tasks) * cfg.demos_per_task, initial=len(done), unit="demo",
               desc=f"render {suite_name}", disable=not progress)  # fmt: skip
    keys = [(task, envs.scenes.draw(task, seed_for("demo", cfg.seed, task, 0))) for task in tasks]
    entities: dict[str, list[str]] = {}
    pool = None
    try:
        pool = RenderPool(envs.scenes, _one_demo, workers) if workers > 1 else None
        demos = pool.demos(jobs, cfg) if pool else (_one_demo(envs, *job, cfg) for job in jobs)
        for task, key in zip(tasks, keys, strict=True):
            for _ in range(sum(job[0] == task for job in jobs)):
                row, episode, failed = next(demos)
                writer.add_episode(row, episode)
                retries, rendered = retries + failed, rendered + 1
                ok, n = tries.get(task, (0, 0))
                tries[task] = (ok + 1, n + failed + 1)
                bar.update(1)
                bar.set_postfix(task=task, retries=retries)
            if not pool:  # the task's env is still in the cache
                entities[task] = list(envs.get(*key).entities)
        if pool:
            entities = dict(zip(tasks, pool.entities(keys), strict=True))
    finally:
        bar.close()
        envs.close()
        if pool:
            pool.close()
    seconds = time.perf_counter() - started
    frames = writer.frames - frames_before
    instructions = {row["task"]: row["instruction"] for row in writer.rows}
    producer = {p: version(p) for p in ("manirep", *suite.packages)}
    writer.finish(
        {
            "entities": entities,
            "instructions": instructions,
            "producer": producer,
            "arrays": [spec.name for spec in arrays],
        }
    )
    return RenderSummary(len(writer.rows), rendered, frames, retries, seconds, tries)


def _one_demo(
    envs: EnvCache, task: str, task_id: int, index: int, cfg: RenderConfig
) -> tuple[dict[str, Any], dict[str, np.ndarray], int]:
    """The first successful attempt of demo (task, index): its table row, arrays and failures."""
    for attempt in range(cfg.max_attempts):
        seed = seed_for("demo", cfg.seed, task, index, attempt)
        value = envs.scenes.draw(task, seed)
        env = envs.get(task, value)
        success_at = expert_succeeds(env, seed, cfg.horizon)
        if success_at is None:
            continue
        steps = min(success_at + 1 + cfg.post_success_steps, cfg.horizon)
        arrays = record_episode(env, seed, steps, cfg.segmentation)
        if not arrays["success"][success_at]:
            raise RuntimeError(
                f"{task} seed {seed}: the rendered replay diverged from the probe run"
            )
        row = {
            "task": task, "task_id": task_id, "index": index, "instruction": env.instruction,
            "seed": seed, "attempts": attempt + 1, "success": True,
            "condition": cfg.condition, "condition_value": value,
        }  # fmt: skip
        return row, arrays, attempt
    raise RuntimeError(
        f"the scripted expert failed {cfg.max_attempts} times on {task} demo {index}; "
        f"raise max_attempts or drop the task"
    )


def check_request(suite_name: str, cfg: RenderConfig) -> tuple[str, ...]:
    """Canonical task names; unknown tasks or cameras, or a horizon past the suite's limit, are
    errors that list what is allowed."""
    suite = SUITES.get(suite_name)
    known = suite.tasks()
    tasks = tuple(suite.canonical_task(t) for t in cfg.tasks)
    if len(set(tasks)) != len(tasks):
        raise InputError(f"tasks repeat: {list(cfg.tasks)}")
    require_known(f"{suite_name} task", tasks, known)
    require_known(f"{suite_name} camera", cfg.cameras, suite.cameras)
    if cfg.horizon > suite.horizon:
        raise InputError(f"horizon {cfg.horizon} exceeds {suite_name}'s limit of {suite.horizon}")
    no_expert = [t for t in tasks if not suite.has_expert(t)]
    if no_expert:
        raise InputError(
            f"no scripted expert for {suite_name} task(s) {no_expert}; tasks with one: "
            f"{', '.join(suite.experts() if suite.experts else ())}"
        )
    return tasks
