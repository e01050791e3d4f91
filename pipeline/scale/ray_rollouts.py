"""The evaluate stage's rollouts run by Ray actors, each with its own envs, encoder and policy.

The jobs are cut into chunks of `envs`; an actor runs a chunk whole on its own `envs` env slots,
as a local run does (an env that finishes starts the chunk's next job), and the driver gathers
the chunks in job order. The videos are those of the first jobs, as in a local run. A crashed
actor is restarted and its chunk rerun once.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from pipeline.config import Params
from pipeline.envs.scenes import SceneSpec
from pipeline.eval.rollout import Episode, Job
from pipeline.scale.ray_cluster import connect, start_actors, worker_failed

Chunk = tuple[list[Episode], list[tuple[Episode, np.ndarray]], dict[str, float]]
"""A chunk's episodes, its videos and its timings, as `run_rollouts` returns them."""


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
        self.scene: SceneSpec | None = None

    def _hosts(self, spec: SceneSpec, n: int) -> list[Any]:
        from pipeline.eval.workers import LocalHost

        if self.scene != spec or len(self.hosts) < n:
            for host in self.hosts:
                host.close()
            self.hosts = [LocalHost(spec) for _ in range(n)]
            self.scene = spec
        return self.hosts

    def chunk(
        self,
        spec: SceneSpec,
        jobs: list[Job],
        instructions: dict[str, str],
        horizon: int,
        videos: int,
        video_camera: str | None,
    ) -> Chunk:
        """Run `jobs` on this actor's env slots, as `run_rollouts` does in a local run."""
        from pipeline.eval.rollout import run_rollouts

        hosts = self._hosts(spec, len(jobs))
        return run_rollouts(hosts[: len(jobs)], jobs, self.actor, instructions, horizon,
                            spec.condition, videos, video_camera, progress=False)  # fmt: skip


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
        spec: SceneSpec,
        jobs: list[Job],
        instructions: dict[str, str],
        horizon: int,
        envs: int,
        videos: int,
        video_camera: str | None,
        progress: bool = True,
    ) -> tuple[list[Episode], list[tuple[Episode, np.ndarray]], dict[str, float]]:
        """Every job in chunks of `envs`; returns what `run_rollouts` returns."""
        from ray.util import ActorPool

        chunks = [jobs[i : i + envs] for i in range(0, len(jobs), envs)]
        # the first `videos` jobs are filmed, as in a local run
        films = [min(len(c), max(0, videos - i * envs)) for i, c in enumerate(chunks)]
        episodes: list[Episode] = []
        recorded: list[tuple[Episode, np.ndarray]] = []
        timings: dict[str, float] = {"env": 0.0}
        bar = tqdm(total=len(jobs), desc=f"rollouts {spec.condition}", unit="ep",
                   disable=not progress)  # fmt: skip
        submit = lambda actor, c: actor.chunk.remote(  # noqa: E731
            spec, chunks[c], instructions, horizon, films[c], video_camera
        )
        try:
            results = ActorPool(self.actors).map(submit, range(len(chunks)))
            for done, clips, spent in results:
                episodes += done
                recorded += clips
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
