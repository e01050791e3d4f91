"""The LeRobot policy plugin: `lerobot-train --policy.type=manirep_act` on an exported dataset
with feature columns, then the trained policy acting through LeRobot's own interface."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pipeline.demos.reader import DemoStore
from pipeline.features.reader import FeatureStore
from pipeline.lerobot.export import export_lerobot
from tests.lerobot.test_roundtrip import TOKENS, fake_features

SMALL = ["--policy.chunk_size=4", "--policy.n_action_steps=4", "--policy.dim_model=32",
         "--policy.n_heads=2", "--policy.dim_feedforward=64", "--policy.n_encoder_layers=1",
         "--policy.n_vae_encoder_layers=1", "--policy.latent_dim=8"]  # fmt: skip


@pytest.fixture(scope="module")
def dataset(tiny_store, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("plugin")
    features = fake_features(DemoStore(tiny_store), folder / "fake.zarr")
    return export_lerobot(tiny_store, folder / "with_features", features=features)


def lerobot_train(dataset: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    command = Path(sys.executable).with_name("lerobot-train")
    return subprocess.run(
        [str(command), "--policy.type=manirep_act", f"--dataset.repo_id=manirep/{dataset.name}",
         f"--dataset.root={dataset}", "--dataset.video_backend=pyav", "--steps=3",
         "--batch_size=4", "--num_workers=0", "--save_freq=3", "--log_freq=1",
         f"--output_dir={out}", "--policy.device=cpu", "--policy.push_to_hub=false",
         "--wandb.enable=false", *SMALL, *extra],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip


def test_lerobot_train_trains_the_plugin_policy_on_feature_columns(dataset, tmp_path):
    from lerobot_policy_manirep.modeling_manirep_act import ManirepActPolicy

    out = tmp_path / "run"
    done = lerobot_train(dataset, out)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    saved = out / "checkpoints" / "000003" / "pretrained_model"
    assert (saved / "model.safetensors").is_file()
    policy = ManirepActPolicy.from_pretrained(saved)
    assert policy.model.cfg.kind == "slots" and policy.model.cfg.views == 2
    cameras = FeatureStore(dataset.parent / "fake.zarr").cameras
    batch = {f"observation.features.{c}": torch.randn(2, *TOKENS) for c in cameras}
    batch["observation.state"] = torch.randn(2, policy.config.robot_state_feature.shape[0])
    batch["task"] = ["press the button", "open the drawer"]
    first = policy.select_action(batch)
    assert first.shape == (2, policy.config.action_feature.shape[0]) and len(policy._queue) == 3


def test_a_dataset_without_feature_columns_is_refused_by_name(tiny_store, tmp_path):
    plain = export_lerobot(tiny_store, tmp_path / "plain")
    done = lerobot_train(plain, tmp_path / "run")
    assert done.returncode != 0
    assert "observation.features.<camera>" in done.stdout + done.stderr


@pytest.fixture(scope="module")
def lite0_trained(tiny_store, tmp_path_factory) -> Path:
    """The plugin's policy trained by lerobot-train on real Lite0 tokens of the tiny store."""
    from pipeline.encoders.base import EncoderOptions
    from pipeline.features.encode import encode_store
    from pipeline.zoo import build_encoder

    folder = tmp_path_factory.mktemp("plugin_lite0")
    options = EncoderOptions(image_size=64)
    encode_store(DemoStore(tiny_store), build_encoder("efficientnet_lite0", options), options,
                 folder / "lite0.zarr", progress=False)  # fmt: skip
    dataset = export_lerobot(tiny_store, folder / "lite0", features=folder / "lite0.zarr")
    # --policy.encoder: the saved preprocessor runs Lite0 on a robot's frames (lerobot-rollout)
    done = lerobot_train(dataset, folder / "run", "--policy.encoder=efficientnet_lite0",
                         "--policy.encoder_image_size=64")  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return folder / "run" / "checkpoints" / "000003" / "pretrained_model"


def test_deploy_runs_a_lerobot_trained_policy_through_its_own_processors(tiny_store, lite0_trained):
    import numpy as np

    from pipeline.config import Params
    from pipeline.deploy.build import build_deployment
    from pipeline.deploy.lerobot_runner import LeRobotRunner
    from pipeline.deploy.replay import ReplayRobot, ReplayRobotConfig
    from pipeline.encoders.base import EncoderOptions
    from pipeline.errors import InputError
    from pipeline.zoo import build_encoder

    options = EncoderOptions(image_size=64)
    params = Params(encoders={"efficientnet_lite0": options, "kmeans_slots": options})
    robot = ReplayRobot(ReplayRobotConfig(store=str(tiny_store), episode=1))
    robot.connect()
    run = build_deployment(params, "efficientnet_lite0", lite0_trained, robot,
                           limits_from=tiny_store)  # fmt: skip
    report = run.run(robot.instruction, steps=6, fps=30, dry_run=False, pace=False)
    assert report.steps == 6 and len(robot.sent) == 6
    np.testing.assert_array_equal(np.stack(robot.sent), np.stack(report.actions))
    # the same policy and processors, fed the recorded frames directly
    store, runner = DemoStore(tiny_store), LeRobotRunner(lite0_trained)
    encoder = build_encoder("efficientnet_lite0", options)
    runner.reset(1)
    start = int(store.episodes["start"][1])
    for t in range(6):
        views = [encoder.encode(store.array(f"frames/{c}")[start + t][None], None)
                 for c in runner.cameras]  # fmt: skip
        proprio = store.array("proprio")[start + t][None]
        expected = runner.act(np.stack(views, axis=1), proprio, [robot.instruction])[0]
        want = np.clip(expected, run.clamp.low, run.clamp.high)
        np.testing.assert_allclose(robot.sent[t], want, rtol=1e-5, atol=1e-5)
    # slots of another shape are refused before anything is sent
    other = ReplayRobot(ReplayRobotConfig(store=str(tiny_store), episode=1))
    other.connect()
    with pytest.raises(InputError, match="tokens of shape"):
        build_deployment(params, "kmeans_slots", lite0_trained, other)
    # Lite0 at 96 px gives tokens of the same (1, 1280) shape: refused by its fingerprint
    at_96 = Params(encoders={"efficientnet_lite0": EncoderOptions(image_size=96)})
    with pytest.raises(InputError, match="encoder fingerprint"):
        build_deployment(at_96, "efficientnet_lite0", lite0_trained, other)
    assert not other.sent


def recorded_tokens(store: DemoStore, encoder, cameras, index: int):
    """(1, V, N, D) tokens of the store's frame `index`, as the feature store holds them."""
    import numpy as np

    return np.stack([encoder.encode(store.array(f"frames/{c}")[index][None], None)
                     for c in cameras], axis=1)  # fmt: skip


def test_lerobot_rollout_drives_the_plugin_policy_from_a_robots_frames(
    tiny_store, lite0_trained, tmp_path
):
    """`lerobot-rollout` on the replay robot: the saved preprocessor encodes each frame with
    Lite0, and the arm gets what the policy gives on the recorded tokens of the same frames."""
    import json

    import numpy as np

    from pipeline.deploy.lerobot_runner import LeRobotRunner
    from pipeline.encoders.base import EncoderOptions
    from pipeline.zoo import build_encoder

    store, log = DemoStore(tiny_store), tmp_path / "sent.jsonl"
    instruction = str(store.episodes["instruction"][1])
    command = Path(sys.executable).with_name("lerobot-rollout")
    done = subprocess.run(
        [str(command), f"--policy.path={lite0_trained}", "--policy.device=cpu",
         "--robot.type=manirep_replay", f"--robot.store={tiny_store}", "--robot.episode=1",
         f"--robot.sent_log={log}", "--fps=10", "--duration=1", f"--task={instruction}",
         "--play_sounds=false", "--return_to_initial_position=false"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    sent = [json.loads(line) for line in log.read_text().splitlines()]
    observed = [line["observed"] for line in sent]
    assert len(set(observed)) >= 3 and observed == sorted(observed), observed
    print(f"lerobot-rollout: {len(sent)} actions sent, recorded steps {observed}")
    runner = LeRobotRunner(lite0_trained)
    encoder = build_encoder("efficientnet_lite0", EncoderOptions(image_size=64))
    runner.reset(1)
    start = int(store.episodes["start"][1])
    for line in sent:
        index = start + line["observed"]
        tokens = recorded_tokens(store, encoder, runner.cameras, index)
        proprio = store.array("proprio")[index][None]
        expected = runner.act(tokens, proprio, [instruction])[0]
        np.testing.assert_allclose(line["action"], expected, rtol=1e-4, atol=1e-4)


def test_a_policy_trained_on_other_tokens_refuses_the_encoder_step(lite0_trained):
    """The saved step checks the encoder against the tokens the policy was trained on."""
    from lerobot_policy_manirep.processor_manirep_act import EncodeImagesStep

    with pytest.raises(ValueError, match=r"trained on tokens of shape \[1, 1280\]; "
                                         r"efficientnet_lite0_dense gives"):  # fmt: skip
        EncodeImagesStep("efficientnet_lite0_dense", 64, "", ["corner2"], [1, 1280])


def test_the_encoder_step_refuses_another_encoder_of_the_same_token_shape():
    """Lite0 at 64 and at 96 px both give (1, 1280): the saved fingerprint tells them apart."""
    from lerobot_policy_manirep.processor_manirep_act import EncodeImagesStep

    from pipeline.encoders.base import EncoderOptions
    from pipeline.encoders.identity import encoder_fingerprint
    from pipeline.zoo import build_encoder

    at_96 = encoder_fingerprint(build_encoder("efficientnet_lite0", EncoderOptions(image_size=96)))
    step = EncodeImagesStep("efficientnet_lite0", 96, "", ["corner2"], [1, 1280], at_96)
    assert step.get_config()["fingerprint"] == at_96
    with pytest.raises(ValueError, match="encoder fingerprint"):
        EncodeImagesStep("efficientnet_lite0", 64, "", ["corner2"], [1, 1280], at_96)


def test_the_encoder_step_fills_in_missing_tokens_only(tiny_store):
    """A robot's frames (LeRobot's float CHW, or uint8 HWC) become the camera's tokens; tokens
    already there are kept; a camera with neither is named."""
    import numpy as np
    from lerobot_policy_manirep.processor_manirep_act import EncodeImagesStep

    from pipeline.encoders.base import EncoderOptions
    from pipeline.zoo import build_encoder

    frame = DemoStore(tiny_store).array("frames/corner2")[0]  # (H, W, 3) uint8
    step = EncodeImagesStep("efficientnet_lite0", 64, "", ["corner2"], [1, 1280])
    want = build_encoder("efficientnet_lite0", EncoderOptions(image_size=64)).encode(frame[None])
    chw = torch.from_numpy(frame).permute(2, 0, 1)[None].float() / 255.0  # (1, 3, H, W)
    for image in (chw, frame[None]):
        out = step.observation({"observation.images.corner2": image})
        np.testing.assert_allclose(out["observation.features.corner2"].numpy(), want, atol=1e-4)
    kept = torch.zeros(1, 1, 1280)
    out = step.observation({"observation.features.corner2": kept})
    assert out["observation.features.corner2"] is kept
    with pytest.raises(ValueError, match=r"camera 'corner2'.*keys: \['observation.state'\]"):
        step.observation({"observation.state": torch.zeros(1, 4)})
