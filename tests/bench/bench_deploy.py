"""Deploy latency per control step, by encoder, against a 30 Hz budget (33.3 ms).

    MUJOCO_GL=egl python tests/bench/bench_deploy.py [--steps 90] [--size 128]

Renders one MetaWorld demonstration (corner2 and gripperPOV, `--size` px) and replays it as a
LeRobot robot (`ReplayRobot`), then runs the deploy loop (capture, encode, policy, clamp, send)
for `--steps` unpaced steps with the default profile's policy (3 layers, 192 wide, history 2,
chunk 10, untrained) on each encoder that runs offline here. Prints median and p95 per part and
in all, and the share of steps over the budget.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch

ENCODERS = {"efficientnet_lite0": 96, "efficientnet_lite0_dense": 96, "kmeans_slots": 160}


def replay_store(folder: Path, size: int) -> Path:
    from pipeline.config import RenderConfig
    from pipeline.demos.render import render_demos

    cfg = RenderConfig(tasks=("button-press",), demos_per_task=1, cameras=("corner2", "gripperPOV"),
                       resolution=(size, size), segmentation=False)  # fmt: skip
    render_demos("metaworld", cfg, folder / "demos", progress=False)
    return folder / "demos"


def deployment(name: str, image_size: int, store: Path):
    from pipeline.deploy.clamp import JointClamp
    from pipeline.deploy.loop import Deployment
    from pipeline.deploy.replay import ReplayRobot, ReplayRobotConfig
    from pipeline.deploy.robot_io import RobotIO
    from pipeline.encoders.base import EncoderOptions
    from pipeline.policies.baku import BakuConfig, BakuPolicy
    from pipeline.policies.checkpoint import PolicyBundle
    from pipeline.policies.normalize import Normalizer
    from pipeline.policies.runner import PolicyRunner
    from pipeline.zoo import build_encoder

    torch.manual_seed(0)
    robot = ReplayRobot(ReplayRobotConfig(store=str(store)))
    robot.connect()
    encoder = build_encoder(name, EncoderOptions(image_size=image_size))
    p, a = robot.proprio.shape[1], robot.actions.shape[1]
    cfg = BakuConfig(kind=encoder.kind, views=2, tokens=encoder.token_shape[0],
                     token_dim=encoder.token_shape[1], proprio_dim=p, text_dim=384, action_dim=a,
                     width=192, layers=3, history=2, chunk=10)  # fmt: skip
    unit_p = Normalizer(np.zeros(p, np.float32), np.ones(p, np.float32))
    unit_a = Normalizer(np.zeros(a, np.float32), np.ones(a, np.float32))
    bundle = PolicyBundle(BakuPolicy(cfg).eval(), unit_p, unit_a, [robot.instruction],
                          np.zeros((1, 384), np.float32), {}, {})  # fmt: skip
    io = RobotIO.for_policy(robot, tuple(robot.cameras), p, a)
    clamp = JointClamp(np.full(a, -1.0, np.float32), np.full(a, 1.0, np.float32))
    return Deployment(robot, PolicyRunner(bundle), encoder, io, clamp)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=90)
    parser.add_argument("--size", type=int, default=128)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        store = replay_store(Path(tmp), args.size)
        print(f"{'encoder':26s} {'capture':>9s} {'encode':>9s} {'policy':>9s} {'send':>9s} "
              f"{'total':>9s} {'p95':>9s}  over 33.3 ms")  # fmt: skip
        for name, image_size in ENCODERS.items():
            run = deployment(name, image_size, store)
            run.run(run.robot.instruction, 5, 30, dry_run=False, pace=False)  # warm-up
            s = run.run(run.robot.instruction, args.steps, 30, dry_run=False, pace=False).summary()
            parts = " ".join(
                f"{s[f'{p}_ms']['median']:9.2f}"
                for p in ("capture", "encode", "policy", "send", "total")
            )
            print(
                f"{name:26s} {parts} {s['total_ms']['p95']:9.2f}  {s['over_budget_fraction']:.0%}"
            )
            run.robot.disconnect()


if __name__ == "__main__":
    main()
