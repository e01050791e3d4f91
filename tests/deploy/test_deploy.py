"""`manirep deploy` against a LeRobot robot that replays a recorded episode (no arm attached)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.config import Params, TrainConfig
from pipeline.demos.reader import DemoStore
from pipeline.deploy.build import build_deployment
from pipeline.deploy.clamp import JointClamp
from pipeline.deploy.replay import ReplayRobot, ReplayRobotConfig
from pipeline.encoders.base import EncoderOptions
from pipeline.errors import InputError
from pipeline.features.encode import encode_store
from pipeline.policies.checkpoint import load_checkpoint
from pipeline.policies.config import ActArch
from pipeline.policies.fit import fit_policy
from pipeline.policies.registry import POLICIES
from pipeline.policies.runner import PolicyRunner
from pipeline.zoo import build_encoder

OPTIONS = EncoderOptions(image_size=64)
ACT = ActArch(chunk_size=4, n_action_steps=2, dim_model=32, n_heads=2, dim_feedforward=64,
              n_encoder_layers=1, n_vae_encoder_layers=1, latent_dim=8)  # fmt: skip
TRAIN = TrainConfig(steps=10, batch_size=16, width=32, layers=1, heads=2, head_hidden=32,
                    eval_every=10, checkpoint_every=10, history=2, chunk=4, act=ACT)  # fmt: skip


@pytest.fixture(scope="module", params=POLICIES.names())
def trained(tiny_store, tmp_path_factory, request):
    root = tmp_path_factory.mktemp("deploy")
    encode_store(DemoStore(tiny_store), build_encoder("efficientnet_lite0", OPTIONS), OPTIONS,
                 root / "f.zarr", progress=False)  # fmt: skip
    train = dataclasses.replace(TRAIN, policy=request.param)
    params = Params(encoders={"efficientnet_lite0": OPTIONS, "kmeans_slots": OPTIONS}, train=train)
    fit_policy(params, "efficientnet_lite0", 0, tiny_store, root / "f.zarr", root / "p",
               progress=False)  # fmt: skip
    return params, root / "p" / "policy"


def replay(store, episode: int = 0, connect: bool = True) -> ReplayRobot:
    robot = ReplayRobot(ReplayRobotConfig(store=str(store), episode=episode))
    if connect:
        robot.connect()
    return robot


def test_the_arm_gets_what_the_policy_runner_gives_on_the_same_frames(tiny_store, trained):
    params, policy = trained
    robot = replay(tiny_store, episode=1)
    run = build_deployment(params, "efficientnet_lite0", policy, robot, limits_from=tiny_store)
    report = run.run(robot.instruction, steps=8, fps=30, dry_run=False, pace=False)
    assert report.steps == 8 and len(robot.sent) == 8
    np.testing.assert_array_equal(np.stack(robot.sent), np.stack(report.actions))
    # the same encoder and runner, fed the recorded steps directly
    store = DemoStore(tiny_store)
    start = int(store.episodes["start"][1])
    encoder, runner = (
        build_encoder("efficientnet_lite0", OPTIONS),
        PolicyRunner(load_checkpoint(policy)),
    )
    encoder.reset(1)
    for t in range(8):
        views = [encoder.encode(store.array(f"frames/{c}")[start + t][None], None)
                 for c in store.cameras]  # fmt: skip
        proprio = store.array("proprio")[start + t][None]
        expected = runner.act(np.stack(views, axis=1), proprio, [robot.instruction])[0]
        want = np.clip(expected, run.clamp.low, run.clamp.high)
        np.testing.assert_allclose(robot.sent[t], want, rtol=1e-5, atol=1e-6)


def test_a_dry_run_sends_nothing_and_the_clamp_holds_every_target(tiny_store, trained):
    params, policy = trained
    robot = replay(tiny_store)
    run = build_deployment(params, "efficientnet_lite0", policy, robot)
    report = run.run(robot.instruction, 4, 30, dry_run=True, pace=False)
    assert report.steps == 4 and robot.sent == []
    tight = JointClamp(run.clamp.low * 0, run.clamp.low * 0 + 1e-3)
    run = build_deployment(params, "efficientnet_lite0", policy, replay(tiny_store))
    run.clamp = tight
    report = run.run(run.robot.instruction, 5, 30, dry_run=False, pace=False)
    sent = np.stack(run.robot.sent)
    assert report.clamped == 5 and sent.min() >= 0 and sent.max() <= 1e-3


def test_position_targets_move_at_most_max_step_from_the_present_joints():
    clamp = JointClamp(np.full(3, -10.0, np.float32), np.full(3, 10.0, np.float32), max_step=0.5)
    out, hit = clamp.apply(np.array([3.0, -20.0, 0.1], np.float32), np.zeros(3, np.float32))
    np.testing.assert_allclose(out, [0.5, -0.5, 0.1])
    assert hit
    assert not clamp.apply(np.array([0.2, 0.0, -0.3], np.float32), np.zeros(3, np.float32))[1]
    with pytest.raises(InputError, match="low <= high"):
        JointClamp(np.ones(2, np.float32), np.zeros(2, np.float32))


def test_bad_deployments_are_refused_before_anything_is_sent(tiny_store, trained):
    params, policy = trained
    with pytest.raises(InputError, match="not connected: nothing was sent"):
        build_deployment(params, "efficientnet_lite0", policy, replay(tiny_store, connect=False))
    robot = replay(tiny_store)
    with pytest.raises(InputError, match="trained on features with name='efficientnet_lite0'"):
        build_deployment(params, "kmeans_slots", policy, robot)
    at_96 = dataclasses.replace(
        params, encoders={"efficientnet_lite0": EncoderOptions(image_size=96)}
    )
    with pytest.raises(InputError, match="trained on features with fingerprint="):
        build_deployment(at_96, "efficientnet_lite0", policy, robot)  # the same (1, 1280) tokens
    with pytest.raises(
        InputError, match=r"has no \['wrist'\] \(its cameras: \['corner2', 'gripperPOV'\]\)"
    ):
        build_deployment(params, "efficientnet_lite0", policy, robot, cameras=("corner2", "wrist"))
    run = build_deployment(params, "efficientnet_lite0", policy, robot)
    with pytest.raises(InputError, match="was not trained on 'fly'"):
        run.run("fly", 3, 30, dry_run=False)
    assert robot.sent == []


def test_the_command_reports_latency_per_part(tiny_store, trained, tmp_path, monkeypatch):
    params, policy = trained
    monkeypatch.chdir(tmp_path)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(
        {"encoders": {"efficientnet_lite0": {"image_size": 64}}}))  # fmt: skip
    args = ["deploy", "--policy", str(policy), "--encoder", "efficientnet_lite0", "--replay",
            str(tiny_store), "--steps", "6", "--fps", "200", "--log", "log.csv",
            "--metrics", "m.json"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "encode" in result.output and "over budget" in result.output
    summary = json.loads((tmp_path / "m.json").read_text())
    assert summary["steps"] == 6 and summary["budget_ms"] == 5.0
    assert summary["total_ms"]["median"] >= summary["encode_ms"]["median"] > 0
    assert len((tmp_path / "log.csv").read_text().splitlines()) == 7  # a header and 6 steps
    result = CliRunner().invoke(app, ["deploy", "--policy", str(policy), "--encoder", "blind"])
    assert result.exit_code == 2 and "pass --port for the robot" in result.output
    result = CliRunner().invoke(app, ["deploy", "--policy", str(policy), "--encoder", "blind",
                                      "--robot", "so1000", "--port", "x"])  # fmt: skip
    assert result.exit_code == 2 and "unknown robot type 'so1000'" in result.output
    assert "so100_follower" in result.output
