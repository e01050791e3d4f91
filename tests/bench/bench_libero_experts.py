"""Success rate of the LIBERO scripted experts on the bundled init states, per task.

    MUJOCO_GL=egl python tests/bench/bench_libero_experts.py [--split demo] [--tasks a,b] [--out F]

Runs each task's expert from every start state of the split without rendering, judged by LIBERO's
own goal predicates, and prints success rate, median steps to success and seconds per episode.
A task is listed in `EXPERT_TASKS` only at >= 90% here on the demo split.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from pipeline.envs.base import RenderSettings
from pipeline.envs.libero import HORIZON, LiberoEnv
from pipeline.envs.libero_experts import EXPERT_TASKS
from pipeline.envs.libero_tasks import alias


def measure(task: str, split: str, episodes: int | None) -> dict:
    """Run the expert from each start state of `split`; success and timing."""
    env = LiberoEnv(task, RenderSettings(("agentview",), 64, 64), episodes=split)
    n = len(env._starts) if episodes is None else min(episodes, len(env._starts))
    steps, started = [], time.perf_counter()
    for seed in range(n):
        state = env.reset(seed)
        for t in range(HORIZON):
            result = env.step(env.expert_action(state))
            state = result.state
            if result.success:
                steps.append(t + 1)
                break
    seconds = (time.perf_counter() - started) / n
    env.close()
    return {"task": env.task, "alias": alias(env.task), "split": split, "episodes": n,
            "successes": len(steps), "rate": len(steps) / n,
            "median_steps": float(np.median(steps)) if steps else None,
            "seconds_per_episode": round(seconds, 2)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", default="demo", choices=["demo", "rollout"])
    parser.add_argument("--tasks", default=",".join(EXPERT_TASKS))
    parser.add_argument("--episodes", type=int, default=None)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    rows = []
    for task in filter(None, args.tasks.split(",")):
        row = measure(task, args.split, args.episodes)
        rows.append(row)
        print(f"{row['alias']:<60} {row['successes']:>3}/{row['episodes']} "
              f"({row['rate']:.0%})  median {row['median_steps']} steps  "
              f"{row['seconds_per_episode']} s/episode", flush=True)  # fmt: skip
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
