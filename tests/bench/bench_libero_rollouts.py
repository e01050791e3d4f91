"""LIBERO rollouts: env steps/s of the evaluate stage's loop against a bare loop, same run.

    MUJOCO_GL=egl python tests/bench/bench_libero_rollouts.py [--jobs 4] [--envs 4] [--workers 2]

Both sides run the same jobs (two tasks, the benchmark's rollout start states) for the same
horizon with Lite0 global features at 128 px and an untrained BAKU policy acting every step, so
every episode runs to the horizon. The pipeline side is `start_hosts` + `run_rollouts` (env slots
in worker processes, the scheduler); the bare side steps, renders, encodes and acts in one
process with nothing around it. Prints median steps/s of `--repeats` interleaved runs and the
ratio pipeline / bare.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

TASKS = {"KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet":
             "close the top drawer of the cabinet",
         "KITCHEN_SCENE3_turn_on_the_stove": "turn on the stove"}  # fmt: skip
CAMERA = "agentview"


def actor():
    from pipeline.encoders.base import EncoderOptions
    from pipeline.eval.rollout import PolicyActor
    from pipeline.policies.baku import BakuConfig, BakuPolicy
    from pipeline.policies.checkpoint import PolicyBundle
    from pipeline.policies.normalize import Normalizer
    from pipeline.policies.runner import PolicyRunner
    from pipeline.zoo import build_encoder

    torch.manual_seed(0)
    encoder = build_encoder("efficientnet_lite0", EncoderOptions(image_size=128))
    cfg = BakuConfig(kind="global", views=1, tokens=1, token_dim=1280, proprio_dim=9,
                     text_dim=384, action_dim=7, layers=3)  # fmt: skip
    norm_in = Normalizer(np.zeros(9, np.float32), np.ones(9, np.float32))
    norm_out = Normalizer(np.zeros(7, np.float32), np.full(7, 0.1, np.float32))
    texts = list(TASKS.values())
    embeddings = np.random.default_rng(0).normal(size=(len(texts), 384)).astype(np.float32)
    bundle = PolicyBundle(BakuPolicy(cfg).eval(), norm_in, norm_out, texts, embeddings, {}, {})
    return PolicyActor(PolicyRunner(bundle), encoder, (CAMERA,))


def jobs(per_task: int):
    from pipeline.eval.rollout import Job

    return [Job(t, i, 1000 + i) for t in TASKS for i in range(per_task)]


def pipeline_side(per_task: int, envs: int, workers: int, horizon: int) -> tuple[float, int]:
    from pipeline.envs.base import RenderSettings
    from pipeline.envs.scenes import SceneSpec
    from pipeline.eval.rollout import run_rollouts
    from pipeline.eval.workers import start_hosts

    spec = SceneSpec("libero", "id", "train", RenderSettings((CAMERA,), 128, 128, "fast", False))
    hosts = start_hosts(workers, envs, spec)
    policy = actor()
    try:
        run_rollouts(hosts[:1], jobs(1)[:1], policy, TASKS, 2, "id", progress=False)  # build envs
        started = time.perf_counter()
        episodes, _, _ = run_rollouts(hosts, jobs(per_task), policy, TASKS, horizon, "id",
                                      progress=False)  # fmt: skip
        seconds = time.perf_counter() - started
    finally:
        for host in hosts:
            host.close()
    return seconds, sum(e.steps for e in episodes)


def bare_side(per_task: int, envs: int, horizon: int) -> tuple[float, int]:
    from pipeline.envs.base import RenderSettings
    from pipeline.envs.libero import LiberoEnv

    settings = RenderSettings((CAMERA,), 128, 128, "fast", False)
    policy = actor()
    built = {(k, t): LiberoEnv(t, settings, episodes="rollout") for k in range(envs) for t in TASKS}
    all_jobs, steps = jobs(per_task), 0
    started = time.perf_counter()
    for first in range(0, len(all_jobs), envs):
        batch = all_jobs[first : first + envs]
        now = [built[(k, j.task)] for k, j in enumerate(batch)]
        for env, job in zip(now, batch, strict=True):
            env.reset(job.seed)
        policy.runner.reset(len(batch))
        live = list(range(len(batch)))
        for _ in range(horizon):
            frames = np.stack([now[i].render()[CAMERA] for i in live])
            tokens = policy.encoder.encode(frames)[:, None]
            proprio = np.stack([now[i].proprio() for i in live])
            actions = policy.runner.act(tokens, proprio, [TASKS[batch[i].task] for i in live], live)
            for row, i in enumerate(live):
                now[i].step(np.clip(actions[row], -1, 1))
                steps += 1
    seconds = time.perf_counter() - started
    for env in built.values():
        env.close()
    return seconds, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=4, help="rollouts per task")
    parser.add_argument("--envs", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--horizon", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rates: dict[str, list[float]] = {"pipeline": [], "bare": []}
    for _ in range(args.repeats):
        seconds, steps = pipeline_side(args.jobs, args.envs, args.workers, args.horizon)
        rates["pipeline"].append(steps / seconds)
        seconds, bare_steps = bare_side(args.jobs, args.envs, args.horizon)
        rates["bare"].append(bare_steps / seconds)
        assert steps == bare_steps, f"the sides did different work: {steps} vs {bare_steps} steps"
        print(f"pipeline {rates['pipeline'][-1]:.1f} steps/s, bare {rates['bare'][-1]:.1f} steps/s",
              flush=True)  # fmt: skip
    pipeline, bare = statistics.median(rates["pipeline"]), statistics.median(rates["bare"])
    print(f"median: pipeline {pipeline:.1f} steps/s, bare {bare:.1f} steps/s, "
          f"pipeline / bare = {pipeline / bare:.2f} ({args.jobs} jobs per task, {args.envs} envs, "
          f"{args.workers} workers, horizon {args.horizon})")  # fmt: skip


if __name__ == "__main__":
    main()
