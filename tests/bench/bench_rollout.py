"""Rollout throughput by (workers, envs per wave) against a bare env + render loop.

Workers 0 steps every env in this process; envs > 1 batches the encoder and the policy over
the envs of a wave.

Run: `pytest tests/bench/bench_rollout.py -m bench -s`. Same task, camera, size and quality on
every side; the rollout side also runs the frozen encoder and the policy every step. Prints
steps/s, ratios to the bare loop, and where the time of a step goes (env incl. render, encode,
policy).
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import pytest
import torch

from pipeline.encoders.base import EncoderOptions
from pipeline.envs.base import RenderSettings
from pipeline.envs.metaworld import MetaWorldEnv
from pipeline.envs.scenes import SceneSpec
from pipeline.eval.rollout import Job, PolicyActor, run_rollouts
from pipeline.eval.workers import start_hosts
from pipeline.policies.baku import BakuConfig, BakuPolicy
from pipeline.policies.checkpoint import PolicyBundle
from pipeline.policies.normalize import Normalizer
from pipeline.policies.runner import PolicyRunner
from pipeline.zoo import build_encoder

SETTINGS = RenderSettings(("corner2",), 128, 128, "fast")
TASK, STEPS, EPISODES = "drawer-open", 60, 8
LAYOUTS = [(0, 1), (1, 1), (2, 2), (0, 8), (2, 8)]  # (workers, envs)
INSTRUCTION = "open the drawer"


def bare_loop() -> float:
    env = MetaWorldEnv(TASK, SETTINGS)
    rng = np.random.default_rng(0)
    started, steps = time.perf_counter(), 0
    for episode in range(EPISODES):
        env.reset(episode)
        for _ in range(STEPS):
            env.render()
            env.step(rng.uniform(-1, 1, 4))
            steps += 1
    env.close()
    return steps / (time.perf_counter() - started)


def actor() -> PolicyActor:
    encoder = build_encoder("efficientnet_lite0", EncoderOptions(image_size=128))
    cfg = BakuConfig(
        kind="global",
        views=1,
        tokens=1,
        token_dim=1280,
        proprio_dim=4,
        text_dim=384,
        action_dim=4,
        layers=4,
    )
    bundle = PolicyBundle(
        BakuPolicy(cfg).eval(),
        Normalizer(np.zeros(4, np.float32), np.ones(4, np.float32)),
        Normalizer(np.zeros(4, np.float32), np.ones(4, np.float32)),
        [INSTRUCTION],
        np.zeros((1, 384), np.float32),
        {},
        {},
    )
    return PolicyActor(PolicyRunner(bundle), encoder, SETTINGS.cameras)


def rollouts(workers: int, envs: int) -> tuple[float, dict]:
    hosts = start_hosts(workers, envs, SceneSpec("metaworld", "id", "train", SETTINGS))
    act = actor()
    try:
        jobs = [Job(TASK, i, 1000 + i) for i in range(EPISODES)]
        started = time.perf_counter()
        episodes, _, timings = run_rollouts(
            hosts, jobs, act, {TASK: INSTRUCTION}, STEPS, "id", progress=False
        )
        seconds = time.perf_counter() - started
    finally:
        for host in hosts:
            host.close()
    steps = sum(e.steps for e in episodes)
    return steps / seconds, {k: v / steps * 1e3 for k, v in timings.items()}


@pytest.mark.bench
def test_rollout_workers_vs_bare_loop():
    torch.set_num_threads(1)
    bare, runs = [], {layout: [] for layout in LAYOUTS}
    shares = {}
    for _ in range(2):
        bare.append(bare_loop())
        for layout in runs:
            speed, per_step = rollouts(*layout)
            runs[layout].append(speed)
            shares[layout] = per_step
    b = statistics.median(bare)
    print(f"\nbare env + render loop: {b:.1f} steps/s ({TASK}, 1 camera, 128 px, fast)")
    for (workers, envs), speeds in runs.items():
        s = statistics.median(speeds)
        parts = ", ".join(f"{k} {v:.1f} ms" for k, v in shares[(workers, envs)].items())
        print(
            f"rollouts, {workers} worker(s) x {envs} env(s) per wave: {s:.1f} steps/s, "
            f"ratio {s / b:.2f}; per env step: {parts}"
        )
