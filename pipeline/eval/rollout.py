"""The rollout loop: env -> renderer -> the frozen encoder -> the policy -> action, batched.

Episodes run in waves of one episode per worker; the encoder and the policy see every env of a
wave as one batch (stream), reset together at the wave's start. An episode ends at its first
success or at the horizon. The scripted expert can stand in for the policy, which tests the loop,
the seeding and the success bookkeeping against the expert's known success rate.
Shape legend: B envs in a wave, V views, N tokens, D dim, A action.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from tqdm.auto import tqdm

from pipeline.encoders.base import FrozenEncoder
from pipeline.eval.workers import Observation
from pipeline.policies.runner import PolicyRunner


@dataclass(frozen=True)
class Job:
    """One rollout to run."""

    task: str
    index: int
    seed: int


@dataclass
class Episode:
    """One finished rollout (a row of the per-episode table)."""

    task: str
    index: int
    seed: int
    condition: str
    condition_value: str
    success: bool
    steps: int
    seconds: float


class Actor(Protocol):
    """What drives the envs: a trained policy behind its encoder, or the scripted expert."""

    def reset(self, n_envs: int) -> None: ...

    def act(
        self, observations: list[Observation], instructions: list[str]
    ) -> list[np.ndarray | None]: ...


class ExpertActor:
    """Each env's own scripted expert (None tells the worker to use it)."""

    timings: dict[str, float] = {}

    def reset(self, n_envs: int) -> None:
        self.n = n_envs

    def act(
        self, observations: list[Observation], instructions: list[str]
    ) -> list[np.ndarray | None]:
        return [None] * len(observations)


@dataclass
class PolicyActor:
    """A trained policy fed by the same frozen encoder object as the encode stage."""

    runner: PolicyRunner
    encoder: FrozenEncoder | None  # None for the blind policy
    cameras: tuple[str, ...]
    timings: dict[str, float] = field(default_factory=lambda: defaultdict(float))

    def reset(self, n_envs: int) -> None:
        self.runner.reset(n_envs)
        if self.encoder is not None:
            self.encoder.reset(n_envs)

    def tokens(self, observations: list[Observation]) -> np.ndarray | None:
        """(B, V, N, D) tokens, one encoder batch per camera."""
        if self.encoder is None:
            return None
        views = []
        for camera in self.cameras:
            frames = np.stack([o.frames[camera] for o in observations])
            seg = (
                np.stack([o.seg[camera] for o in observations])
                if self.encoder.needs_segmentation
                else None
            )
            views.append(self.encoder.encode(frames, seg))
        return np.stack(views, axis=1)

    def act(
        self, observations: list[Observation], instructions: list[str]
    ) -> list[np.ndarray | None]:
        t0 = time.perf_counter()
        tokens = self.tokens(observations)
        t1 = time.perf_counter()
        proprio = np.stack([o.proprio for o in observations])
        actions = self.runner.act(tokens, proprio, instructions)
        self.timings["encode"] += t1 - t0
        self.timings["policy"] += time.perf_counter() - t1
        return list(actions)


def clocks(actor: Actor) -> dict[str, float]:
    """A copy of the actor's encode / policy clocks, which run across calls ({} for the expert)."""
    return dict(getattr(actor, "timings", {}))


def clocks_since(actor: Actor, before: dict[str, float]) -> dict[str, float]:
    """Seconds each of the actor's clocks advanced since `before` (from `clocks`)."""
    return {k: v - before.get(k, 0.0) for k, v in clocks(actor).items()}


def run_wave(
    hosts: list[Any],
    jobs: list[Job],
    actor: Actor,
    instructions: dict[str, str],
    horizon: int,
    condition: str,
    video_camera: str | None = None,
) -> tuple[list[Episode], list[np.ndarray], float]:
    """Run `jobs` (at most one per host) to the end; returns episodes, videos, env seconds."""
    started = time.perf_counter()
    for host, job in zip(hosts, jobs):
        host.send("reset", job.task, job.seed)
    answers = [host.receive() for host in hosts[: len(jobs)]]
    obs = [a[0] for a in answers]
    values = [a[1] for a in answers]
    actor.reset(len(jobs))
    done = [False] * len(jobs)
    steps, success = [0] * len(jobs), [False] * len(jobs)
    finish = [0.0] * len(jobs)
    frames = [[o.frames[video_camera]] if video_camera else [] for o in obs]
    task_text = [instructions[job.task] for job in jobs]
    env_seconds = 0.0
    while not all(done):
        actions = actor.act(obs, task_text)
        t0 = time.perf_counter()
        live = [i for i in range(len(jobs)) if not done[i]]
        for i in live:
            hosts[i].send("step", actions[i])
        for i in live:
            obs[i] = hosts[i].receive()
            steps[i] += 1
            if video_camera:
                frames[i].append(obs[i].frames[video_camera])
            if obs[i].success or steps[i] >= horizon:
                done[i], success[i] = True, obs[i].success
                finish[i] = time.perf_counter() - started
        env_seconds += time.perf_counter() - t0
    episodes = [Episode(j.task, j.index, j.seed, condition, values[i], success[i], steps[i], finish[i])
                for i, j in enumerate(jobs)]  # fmt: skip
    return episodes, [np.stack(f) for f in frames if f], env_seconds


def run_rollouts(
    hosts: list[Any],
    jobs: list[Job],
    actor: Actor,
    instructions: dict[str, str],
    horizon: int,
    condition: str,
    videos: int = 0,
    video_camera: str | None = None,
    progress: bool = True,
) -> tuple[list[Episode], list[tuple[Episode, np.ndarray]], dict[str, float]]:
    """Every job, in waves of len(hosts); returns episodes, up to `videos` videos, timings."""
    episodes: list[Episode] = []
    recorded: list[tuple[Episode, np.ndarray]] = []
    env_seconds = 0.0
    before = clocks(actor)
    bar = tqdm(total=len(jobs), desc=f"rollouts {condition}", unit="ep", disable=not progress)
    for start in range(0, len(jobs), len(hosts)):
        wave = jobs[start : start + len(hosts)]
        camera = video_camera if len(recorded) < videos else None
        done, clips, seconds = run_wave(
            hosts, wave, actor, instructions, horizon, condition, camera
        )
        env_seconds += seconds
        episodes += done
        recorded += list(zip(done, clips))[: max(0, videos - len(recorded))]
        bar.update(len(wave))
        bar.set_postfix(success=f"{np.mean([e.success for e in episodes]):.2f}")
    bar.close()
    timings = {"env": env_seconds, **clocks_since(actor, before)}
    return episodes, recorded, timings
