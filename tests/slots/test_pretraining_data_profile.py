"""The pretraining-data profile: VIDEOSAUR* on each robot-video source and their mixture, with one
recipe; a shrunk copy of its mixture model pretrains here on LeRobot datasets the test writes."""

from __future__ import annotations

import numpy as np
import yaml
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.config import load_params, to_mapping
from pipeline.profiles import profile_path

MODELS = ("videosaur_bridge", "videosaur_fractal", "videosaur_droid", "videosaur_mixture")
SHRINK = {"backbone": "efficientnet_lite0", "feature_stride": 16, "image_size": 64, "n_slots": 3,
          "slot_dim": 16, "decoder_hidden": 16, "renderer_hidden": 16, "predictor_hidden": 16,
          "allocator_layers": 1, "batch_size": 2, "steps": 3, "warmup_steps": 1,
          "schedule_steps": 3, "log_every": 1, "score_every": 3, "eval_frames": 4, "bf16": False,
          "threads": 1}  # fmt: skip


def recipe(section) -> dict:
    return {k: v for k, v in to_mapping(section).items() if k not in ("sources", "suite")}


def test_only_the_training_video_differs_and_it_is_the_papers_recipe():
    params = load_params(profile_path("pretraining-data"))
    paper = load_params(profile_path("paper")).pretrain["videosaur_star"]
    assert list(params.pretrain) == list(MODELS)
    assert all(recipe(params.pretrain[m]) == recipe(paper) for m in MODELS)
    mixture = [s.path for s in params.pretrain["videosaur_mixture"].sources]
    singles = [params.pretrain[m].sources[0].path for m in MODELS[:3]]
    assert sorted(mixture) == sorted(singles) and len(set(singles)) == 3
    assert params.sweep.encoders[0] == params.report.reference == "videosaur_dinov2"
    assert params.sweep.suites == ("metaworld", "libero")


def write_lerobot(root, seed: int) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {"observation.images.cam": {"dtype": "image", "shape": (64, 64, 3),
                                           "names": ["height", "width", "channels"]},
                "action": {"dtype": "float32", "shape": (2,), "names": None}}  # fmt: skip
    ds = LeRobotDataset.create(f"local/{root.name}", fps=10, root=root, robot_type="test",
                               use_videos=False, features=features)  # fmt: skip
    rng = np.random.default_rng(seed)
    for length in (6, 5):
        for _ in range(length):
            frame = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
            ds.add_frame({"observation.images.cam": frame, "action": np.zeros(2, np.float32),
                          "task": "t"})  # fmt: skip
        ds.save_episode()
    ds.finalize()


def test_the_mixture_model_pretrains_on_lerobot_datasets(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    profile = yaml.safe_load(profile_path("pretraining-data").read_text())
    section = profile["pretrain"]["videosaur_mixture"]
    for name in ("bridge_v2", "fractal", "droid"):
        write_lerobot(tmp_path / "data" / "robot_video" / name, seed=len(name))
    section.update(SHRINK)
    section.pop("backbone_final_norm")  # ViT options: Lite0 has no final norm and no keys
    section.pop("sim_target")
    params = {"render": {"metaworld": {"tasks": ["button-press"]}},
              "pretrain": {"videosaur_mixture": section}}  # fmt: skip
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    result = CliRunner().invoke(app, ["pretrain", "--name", "videosaur_mixture", "--no-progress",
                                      "--metrics", "m.json"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert (tmp_path / "data/models/slots/videosaur_mixture").is_dir()
    assert "videosaur_mixture: 3 steps" in result.output
