"""The evaluate stage's rollout waves run by Ray actors, each with its own envs, encoder and policy.

A wave is the same `envs` episodes a local run steps in lockstep; an actor runs it whole, envs in
its own process, and the driver gathers the waves in order. The encoder and the policy see the
same batches as in a local run, so with the same thread count the episodes are the same; the
videos are those of the same leading waves. A crashed actor is restarted and its wave rerun once.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from pipeline.config import Params
from pipeline.envs.base import RenderSettings
from pipeline.eval.rollout import Episode, Job
from pipeline.scale.ray_cluster import connect, start_actors, worker_failed

Wave = tuple[list[Episode], list[np.ndarray], float, dict[str, float]]
"""A wave's episodes, its videos, env seconds and the actor's encode / policy seconds."""


class RolloutActor:
    """A policy behind its frozen encoder and the envs of a condition (the body of a Ray actor)."""

    def __init__(
        self,
        cwd: str,
        params: Params,
        encoder_name: str,
        seed: int,
        demos_path: str,
        policy: str | None,
        threads: int,
    ) -> None:
        import torch

        from pipeline.demos.reader import DemoStore
        from pipeline.eval.actors import build_actor

        os.chdir(cwd)  # data/ paths resolve as in the driver
        torch.set_num_threads(max(1, threads))
        demos = DemoStore(Path(demos_path))
        policy_path = Path(policy) if policy else None
        self.actor, _ = build_actor(params, encoder_name, seed, demos, policy_path, check=False)
        self.hosts: list[Any] = []
        self.scene: tuple | None = None

    def _hosts(self, condition: str, pool: str, settings: RenderSettings, n: int) -> list[Any]:
        from pipeline.eval.workers import LocalHost

        if self.scene != (condition, pool, settings) or len(self.hosts) < n:
            for host in self.hosts:
                host.close()
            self.hosts = [LocalHost(condition, pool, settings) for _ in range(n)]
            self.scene = (condition, pool, settings)
        return self.hosts

    def wave(
        self,
        condition: str,
        pool: str,
        settings: RenderSettings,
        jobs: list[Job],
        instructions: dict[str, str],
        horizon: int,
        video_camera: str | None,
    ) -> Wave:
        """Run `jobs` in lockstep to the end, as `run_wave` does in a local run."""
        from pipeline.eval.rollout import clocks, clocks_since, run_wave

        before = clocks(self.actor)
        hosts = self._hosts(condition, pool, settings, len(jobs))
        episodes, clips, env_seconds = run_wave(
            hosts, jobs, self.actor, instructions, horizon, condition, video_camera
        )
        return episodes, clips, env_seconds, clocks_since(self.actor, before)


class RayRollouts:
    """`workers` `RolloutActor`s kept for every condition of one evaluate run."""

    def __init__(
        self,
        params: Params,
        encoder_name: str,
        seed: int,
        demos_path: Path,
        policy: Path | None,
    ) -> None:
        cfg = params.evaluate
        self.ray = connect(cfg.ray_address)
        args = (os.getcwd(), params, encoder_name, seed, str(Path(demos_path).resolve()),
                str(policy.resolve()) if policy else None, cfg.threads)  # fmt: skip
        self.actors = start_actors(self.ray, RolloutActor, cfg.workers, *args)

    def run(
        self,
        condition: str,
        pool: str,
        settings: RenderSettings,
        jobs: list[Job],
        instructions: dict[str, str],
        horizon: int,
        envs: int,
        videos: int,
        video_camera: str | None,
        progress: bool = True,
    ) -> tuple[list[Episode], list[tuple[Episode, np.ndarray]], dict[str, float]]:
        """Every job in waves of `envs`; returns what `run_rollouts` returns."""
        from ray.util import ActorPool

        waves = [jobs[i : i + envs] for i in range(0, len(jobs), envs)]
        # a local run films a wave while fewer than `videos` clips are kept: the leading waves
        cameras = [video_camera if i * envs < videos else None for i in range(len(waves))]
        episodes: list[Episode] = []
        recorded: list[tuple[Episode, np.ndarray]] = []
        timings: dict[str, float] = {"env": 0.0}
        bar = tqdm(total=len(jobs), desc=f"rollouts {condition}", unit="ep", disable=not progress)
        submit = lambda actor, w: actor.wave.remote(  # noqa: E731
            condition, pool, settings, waves[w], instructions, horizon, cameras[w]
        )
        try:
            results = ActorPool(self.actors).map(submit, range(len(waves)))
            for done, clips, env_seconds, spent in results:
                episodes += done
                recorded += list(zip(done, clips, strict=False))[: max(0, videos - len(recorded))]
                timings["env"] += env_seconds
                for key, value in spent.items():
                    timings[key] = timings.get(key, 0.0) + value
                bar.update(len(done))
                bar.set_postfix(success=f"{np.mean([e.success for e in episodes]):.2f}")
        except self.ray.exceptions.RayError as error:
            raise worker_failed("evaluate", error) from None
        finally:
            bar.close()
        return episodes, recorded, timings

    def close(self) -> None:
        """Stop the actors (the cluster stays up for the next stage of this process)."""
        for actor in self.actors:
            self.ray.kill(actor)
