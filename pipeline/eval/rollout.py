"""The rollout loop: env -> renderer -> the frozen encoder -> the policy -> action, batched.

Jobs run on a fixed set of env slots: an episode ends at its first success or at the horizon,
and its slot starts the next job at once. Every step the encoder and the policy see the envs that
are running as one batch (each env its own stream), so no env waits for the slowest episode of a
wave and no finished env is encoded. Envs render only where something reads the frames: an actor
with an encoder, or the video of a filmed episode. The scripted expert can stand in for the
policy, which tests the loop, the seeding and the success bookkeeping against the expert's known
success rate.
Shape legend: B env slots, E of them running, V views, N tokens, D dim, A action.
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
    start: int = -1  # the suite's bundled start state to begin from (-1: drawn from the seed)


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
    start: int = -1  # the bundled start state it began from (-1: the suite has none)


class Actor(Protocol):
    """What drives the envs: a trained policy behind its encoder, or the scripted expert."""

    @property
    def sees_frames(self) -> bool:
        """Whether `act` reads the observations' frames (if not, envs skip their renders)."""
        ...

    def reset(self, n_envs: int) -> None: ...

    def restart(self, envs: list[int]) -> None: ...

    def act(
        self, observations: list[Observation], instructions: list[str], envs: list[int]
    ) -> list[np.ndarray | None]: ...


class ExpertActor:
    """Each env's own scripted expert (None tells the worker to use it)."""

    timings: dict[str, float] = {}
    sees_frames = False  # the experts act on the simulator state

    def reset(self, n_envs: int) -> None:
        self.n = n_envs

    def restart(self, envs: list[int]) -> None:
        """The experts keep no state between steps."""

    def act(
        self, observations: list[Observation], instructions: list[str], envs: list[int]
    ) -> list[np.ndarray | None]:
        return [None] * len(observations)


@dataclass
class PolicyActor:
    """A trained policy fed by the same frozen encoder object as the encode stage."""

    runner: PolicyRunner
    encoder: FrozenEncoder | None  # None for the blind policy
    cameras: tuple[str, ...]
    timings: dict[str, float] = field(default_factory=lambda: defaultdict(float))

    @property
    def sees_frames(self) -> bool:
        """The blind policy reads proprio and the instruction only."""
        return self.encoder is not None

    def reset(self, n_envs: int) -> None:
        self.runner.reset(n_envs)
        if self.encoder is not None:
            self.encoder.reset(n_envs * len(self.cameras))

    def streams(self, envs: list[int], view: int) -> list[int]:
        """The encoder streams of camera `view` of `envs`: one stream per env and camera, as the
        encode stage runs each camera of an episode as its own stream."""
        return [e * len(self.cameras) + view for e in envs]

    def restart(self, envs: list[int]) -> None:
        """New episodes in `envs`: their histories, chunk queues and encoder streams start over."""
        self.runner.restart(envs)
        if self.encoder is not None:
            views = range(len(self.cameras))
            self.encoder.restart([s for v in views for s in self.streams(envs, v)])

    def tokens(self, observations: list[Observation], envs: list[int]) -> np.ndarray | None:
        """(E, V, N, D) tokens, one encoder batch per camera. Where the policy reads tokens only
        at the steps it plans and the encoder keeps no state across frames, only the envs that
        plan now are encoded (the other rows stay zero and are never read)."""
        if self.encoder is None:
            return None
        if not getattr(self.encoder, "stateful", False) and self.runner.reads_tokens_only_when_due:
            due = np.flatnonzero(self.runner.due(envs))
            out = np.zeros((len(envs), len(self.cameras), *self.encoder.token_shape), np.float32)
            if len(due):
                out[due] = self._encode([observations[i] for i in due], [envs[i] for i in due])
            return out
        return self._encode(observations, envs)

    def _encode(self, observations: list[Observation], envs: list[int]) -> np.ndarray:
        views = []
        for view, camera in enumerate(self.cameras):
            frames = np.stack([o.frames[camera] for o in observations])
            seg = (
                np.stack([o.seg[camera] for o in observations])
                if self.encoder.needs_segmentation
                else None
            )
            views.append(self.encoder.encode(frames, seg, self.streams(envs, view)))
        return np.stack(views, axis=1)

    def act(
        self, observations: list[Observation], instructions: list[str], envs: list[int]
    ) -> list[np.ndarray | None]:
        t0 = time.perf_counter()
        tokens = self.tokens(observations, envs)
        t1 = time.perf_counter()
        proprio = np.stack([o.proprio for o in observations])
        actions = self.runner.act(tokens, proprio, instructions, envs)
        self.timings["encode"] += t1 - t0
        self.timings["policy"] += time.perf_counter() - t1
        return list(actions)


def clocks(actor: Actor) -> dict[str, float]:
    """A copy of the actor's encode / policy clocks, which run across calls ({} for the expert)."""
    return dict(getattr(actor, "timings", {}))


def clocks_since(actor: Actor, before: dict[str, float]) -> dict[str, float]:
    """Seconds each of the actor's clocks advanced since `before` (from `clocks`)."""
    return {k: v - before.get(k, 0.0) for k, v in clocks(actor).items()}


@dataclass
class Running:
    """An episode in progress on an env slot."""

    order: int  # the job's place in the job list
    job: Job
    obs: Observation
    value: str  # the condition's scene value drawn for the job
    started: float
    steps: int = 0
    frames: list[np.ndarray] | None = None  # the filmed camera's frames, when filmed

    def episode(self, condition: str) -> Episode:
        return Episode(self.job.task, self.job.index, self.job.seed, condition, self.value,
                       bool(self.obs.success), self.steps,
                       time.perf_counter() - self.started, self.job.start)  # fmt: skip


def start_jobs(
    hosts: list[Any],
    slots: list[int],
    pending: list[tuple[int, Job]],
    film: tuple[str | None, int],
    sees_frames: bool = True,
) -> dict[int, Running]:
    """Reset the env of each free slot in `slots` to the next pending job (taken from the end of
    `pending`); `film` = (camera, n): the first n jobs are filmed. Slots left over stay idle.
    Without `sees_frames` only filmed envs render."""
    taken = [(slot, *pending.pop()) for slot in slots[: len(pending)]]
    camera, n_films = film
    filmed = {order: bool(camera) and order < n_films for _, order, _ in taken}
    for slot, order, job in taken:
        hosts[slot].send("reset", job.task, job.seed, sees_frames or filmed[order], job.start)
    started = {}
    for slot, order, job in taken:
        obs, value = hosts[slot].receive()
        frames = [obs.frames[camera]] if filmed[order] else None
        started[slot] = Running(order, job, obs, value, time.perf_counter(), frames=frames)
    return started


def step_running(
    hosts: list[Any],
    running: dict[int, Running],
    actions: list[np.ndarray | None],
    horizon: int,
    camera: str | None,
    sees_frames: bool = True,
) -> list[int]:
    """One env step in every running slot (all sent, then all received; `actions` in slot
    order); returns the slots whose episode just ended (success or horizon). Without
    `sees_frames` only filmed envs render."""
    live = sorted(running)
    for slot, action in zip(live, actions, strict=True):
        render = sees_frames or running[slot].frames is not None
        hosts[slot].send("step", action, render)
    ended = []
    for slot in live:
        r = running[slot]
        r.obs, r.steps = hosts[slot].receive(), r.steps + 1
        if r.frames is not None:
            r.frames.append(r.obs.frames[camera])
        if r.obs.success or r.steps >= horizon:
            ended.append(slot)
    return ended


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
    """Every job on the env slots `hosts`; returns the episodes in job order, the videos of the
    first `videos` jobs, and timings (env seconds, the actor's encode / policy seconds)."""
    pending = list(enumerate(jobs))[::-1]
    finished: list[tuple[Running, Episode]] = []
    env_seconds, before = 0.0, clocks(actor)
    actor.reset(len(hosts))
    bar = tqdm(total=len(jobs), desc=f"rollouts {condition}", unit="ep", disable=not progress)
    t0 = time.perf_counter()
    film, sees = (video_camera, videos), actor.sees_frames
    running = start_jobs(hosts, list(range(len(hosts))), pending, film, sees)
    env_seconds += time.perf_counter() - t0
    while running:
        live = sorted(running)
        actions = actor.act([running[s].obs for s in live],
                            [instructions[running[s].job.task] for s in live], live)  # fmt: skip
        t0 = time.perf_counter()
        ended = step_running(hosts, running, actions, horizon, video_camera, sees)
        for slot in ended:
            done = running.pop(slot)
            finished.append((done, done.episode(condition)))
        restarted = start_jobs(hosts, ended, pending, film, sees)
        env_seconds += time.perf_counter() - t0
        if restarted:
            actor.restart(sorted(restarted))
            running.update(restarted)
        if ended:
            bar.update(len(ended))
            bar.set_postfix(success=f"{np.mean([e.success for _, e in finished]):.2f}")
    bar.close()
    finished.sort(key=lambda pair: pair[0].order)
    episodes = [e for _, e in finished]
    recorded = [(e, np.stack(r.frames)) for r, e in finished if r.frames is not None]
    return episodes, recorded, {"env": env_seconds, **clocks_since(actor, before)}
