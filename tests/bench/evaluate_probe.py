"""One timed evaluate workload, run in a subprocess against whichever `pipeline` is on the path.

`bench_evaluate.py` runs it against this tree and against an older commit's tree (the same
calls exist in both), and in `bare` mode. The workload is the default profile's evaluate shape:
MetaWorld's three default tasks at 128 px, Lite0 global features and a 4-layer policy behind
them, `envs` env slots over `workers` processes. The encoder and the policy run every step for
every running env; the executed action is the scripted expert's on button-press and drawer-open
(which then succeed early) and the untrained policy's on hammer (which runs to the horizon), so
both sides do the same env steps. Prints one JSON line: seconds, env steps, episodes, successes.
The render quality is `fast`, or `MANIREP_PROBE_QUALITY` where set (this tree's qualities only).

Usage: python tests/bench/evaluate_probe.py {pipeline|bare} JOBS_PER_TASK ENVS WORKERS HORIZON
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np
import torch

TASKS = {"button-press": "press the button", "drawer-open": "open the drawer",
         "hammer": "hammer the nail"}  # fmt: skip
EXPERT_TASKS = {"button-press", "drawer-open"}
CAMERA = "corner2"
QUALITY = os.environ.get("MANIREP_PROBE_QUALITY", "fast")


def policy_actor():
    """Lite0 global at 128 px and an untrained 4-layer BAKU policy, as the stage builds them."""
    from pipeline.encoders.base import EncoderOptions
    from pipeline.eval.rollout import PolicyActor
    from pipeline.policies.baku import BakuConfig, BakuPolicy
    from pipeline.policies.checkpoint import PolicyBundle
    from pipeline.policies.normalize import Normalizer
    from pipeline.policies.runner import PolicyRunner
    from pipeline.zoo import build_encoder

    torch.manual_seed(0)
    encoder = build_encoder("efficientnet_lite0", EncoderOptions(image_size=128))
    cfg = BakuConfig(kind="global", views=1, tokens=1, token_dim=1280, proprio_dim=4,
                     text_dim=384, action_dim=4, layers=4)  # fmt: skip
    norm = Normalizer(np.zeros(4, np.float32), np.ones(4, np.float32))
    texts = list(TASKS.values())
    embeddings = np.random.default_rng(0).normal(size=(len(texts), 384)).astype(np.float32)
    bundle = PolicyBundle(BakuPolicy(cfg).eval(), norm, norm, texts, embeddings, {}, {})
    return PolicyActor(PolicyRunner(bundle), encoder, (CAMERA,))


class MixedActor:
    """Runs the policy actor for every env it is asked about; the expert acts on EXPERT_TASKS."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.timings = inner.timings
        self.expert_texts = {TASKS[t] for t in EXPERT_TASKS}

    @property
    def sees_frames(self) -> bool:
        return self.inner.sees_frames

    def reset(self, n_envs: int) -> None:
        self.inner.reset(n_envs)

    def restart(self, envs) -> None:
        self.inner.restart(envs)

    def act(self, observations, instructions, *envs):
        actions = self.inner.act(observations, instructions, *envs)
        return [
            None if text in self.expert_texts else a
            for a, text in zip(actions, instructions, strict=True)
        ]


def jobs(per_task: int):
    from pipeline.eval.rollout import Job
    from pipeline.seeding import seed_for

    return [Job(t, i, seed_for("eval", 0, t, i)) for t in TASKS for i in range(per_task)]


def through_the_pipeline(per_task: int, envs: int, workers: int, horizon: int) -> dict:
    from pipeline.envs.base import RenderSettings
    from pipeline.eval.rollout import run_rollouts
    from pipeline.eval.workers import start_hosts

    settings = RenderSettings((CAMERA,), 128, 128, QUALITY, False)
    actor = MixedActor(policy_actor())
    try:  # this tree's signature; the older tree measured beside it took the parts
        from pipeline.envs.scenes import SceneSpec

        hosts = start_hosts(workers, envs, SceneSpec("metaworld", "id", "train", settings))
    except ImportError:
        hosts = start_hosts(workers, envs, "id", "train", settings)
    try:
        run_rollouts(hosts[:1], jobs(1)[:1], actor, TASKS, 5, "id", progress=False)  # warm up
        started = time.perf_counter()
        episodes, _, timings = run_rollouts(hosts, jobs(per_task), actor, TASKS, horizon, "id",
                                            progress=False)  # fmt: skip
        seconds = time.perf_counter() - started
    finally:
        for host in hosts:
            host.close()
    return {"seconds": seconds, "steps": sum(e.steps for e in episodes),
            "episodes": len(episodes), "successes": sum(e.success for e in episodes),
            "timings": timings}  # fmt: skip


def bare(per_task: int, envs: int, horizon: int) -> dict:
    """The same env steps, renders, encoder forwards and policy steps (the runner: history,
    forward, chunk aggregation) in one process, `envs` jobs at a time, with nothing around
    them: no worker processes, no scheduler, no bookkeeping. Needs this tree's runner."""
    from pipeline.envs.base import RenderSettings
    from pipeline.envs.metaworld import MetaWorldEnv

    settings = RenderSettings((CAMERA,), 128, 128, QUALITY, False)
    actor = policy_actor()
    encoder, runner = actor.encoder, actor.runner
    all_jobs = jobs(per_task)
    built: dict[tuple[int, str], MetaWorldEnv] = {}  # (slot, task) -> env, built once
    steps = successes = 0
    started = time.perf_counter()
    for first in range(0, len(all_jobs), envs):
        batch = all_jobs[first : first + envs]
        for k, job in enumerate(batch):
            if (k, job.task) not in built:
                built[(k, job.task)] = MetaWorldEnv(job.task, settings)
        envs_now = [built[(k, job.task)] for k, job in enumerate(batch)]
        states = [env.reset(j.seed) for env, j in zip(envs_now, batch, strict=True)]
        runner.reset(len(batch))
        live = list(range(len(batch)))
        for _ in range(horizon):
            frames = np.stack([envs_now[i].render()[CAMERA] for i in live])
            tokens = encoder.encode(frames)[:, None]  # (E, V, N, D)
            proprio = np.stack([envs_now[i].proprio() for i in live])
            texts = [TASKS[batch[i].task] for i in live]
            actions = runner.act(tokens, proprio, texts, live)
            still = []
            for row, i in enumerate(live):
                env, job = envs_now[i], batch[i]
                action = env.expert_action(states[i]) if job.task in EXPERT_TASKS else actions[row]
                step = env.step(action)
                states[i], steps = step.state, steps + 1
                if step.success:
                    successes += 1
                else:
                    still.append(i)
            live = still
            if not live:
                break
    seconds = time.perf_counter() - started
    for env in built.values():
        env.close()
    return {"seconds": seconds, "steps": steps, "episodes": len(all_jobs), "successes": successes}


def main() -> None:
    mode, per_task, envs, workers, horizon = sys.argv[1], *map(int, sys.argv[2:6])
    result = (
        bare(per_task, envs, horizon)
        if mode == "bare"
        else through_the_pipeline(per_task, envs, workers, horizon)
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
