"""The pretrain command end to end on the tiny demo store (a few steps)."""

from __future__ import annotations

import json

import pytest
import torch
import yaml
from typer.testing import CliRunner

from pipeline.cli import app

SECTION = {
    "image_size": 64,
    "steps": 4,
    "warmup_steps": 1,
    "log_every": 2,
    "batch_size": 4,
    "eval_frames": 6,
    "n_slots": 4,
    "decoder_hidden": 32,
    "predictor_hidden": 32,
}


@pytest.mark.parametrize("model", ["dinosaur", "videosaur"])
def test_pretrain_writes_every_output(tiny_store, tmp_path, model):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"pretrain": {"tiny": {**SECTION, "model": model}}}))
    out, metrics = tmp_path / "model", tmp_path / "metrics.json"
    result = CliRunner().invoke(
        app,
        [
            "pretrain",
            "--name",
            "tiny",
            "--params",
            str(params),
            "--demos",
            str(tiny_store),
            "--out",
            str(out),
            "--metrics",
            str(metrics),
            "--cache",
            str(tmp_path / "cache"),
            "--no-progress",
        ],
    )
    assert result.exit_code == 0, result.output
    for name in ("model.safetensors", "config.json", "loss.csv", "loss.json", "masks.png"):
        assert (out / name).is_file(), name
    scores = json.loads(metrics.read_text())
    for method in ("learned", "random", "kmeans", "oracle"):
        assert {"fg_ari", "mbo"} <= set(scores[method])
    assert scores["oracle"]["mbo"] > scores["random"]["mbo"]
    kept = json.loads((out / "segmentation.json").read_text())  # beside the model, for the report
    assert kept["kmeans"] == scores["kmeans"] and kept["learned"] == scores["learned"]
    assert (kept["model"], kept["seed"], kept["n_slots"], kept["precision"]) == (
        model, 0, 4, scores["precision"])
    curve = json.loads((out / "loss.json").read_text())
    assert [row["step"] for row in curve] == [2, 4]

    import numpy as np

    import pipeline.slots.encoders  # noqa: F401
    from pipeline.encoders.base import ENCODERS, EncoderOptions

    encoder = ENCODERS.get(model)(EncoderOptions(extra={"checkpoint": str(out)}))
    encoder.reset(1)
    tokens, masks = encoder.encode_with_masks(np.zeros((1, 48, 64, 3), np.uint8))
    assert tokens.shape == (1, *encoder.token_shape) and masks.shape == (1, *encoder.mask_shape)


def test_videosaur_image_phase_trains_on_frames_then_clips(tiny_store, tmp_path):
    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.pretrain import pretrain

    cfg = PretrainConfig(
        **{**SECTION, "model": "videosaur", "image_steps": 2, "clip_lr": 1e-4, "score_every": 2}
    )
    pretrain(cfg, tmp_path / "model", tiny_store, tmp_path / "cache", progress=False)
    curve = json.loads((tmp_path / "model" / "loss.json").read_text())
    assert [row["step"] for row in curve] == [2, 4]
    assert curve[0]["timesim"] == 0.0 and curve[1]["timesim"] > 0.0  # frames, then clips
    assert curve[0]["lr"] == pytest.approx(4e-4, rel=0.01)
    assert curve[1]["lr"] == pytest.approx(1e-4, rel=0.01)  # the clip phase's own rate
    scores = json.loads((tmp_path / "model" / "scores.json").read_text())
    assert [row["step"] for row in scores] == [2, 4]


def test_unknown_section_is_a_clear_error(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"pretrain": {"a": {}}}))
    result = CliRunner().invoke(app, ["pretrain", "--name", "b", "--params", str(params)])
    assert result.exit_code == 2 and "no pretrain.b section" in result.output


@pytest.mark.parametrize("model", ["dinosaur", "videosaur"])
def test_scores_in_the_curve_leave_the_training_unchanged(tiny_store, tmp_path, model):
    from safetensors.torch import load_file

    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.pretrain import pretrain

    runs = {}
    for every in (0, 2):
        cfg = PretrainConfig(**{**SECTION, "model": model, "score_every": every})
        out = tmp_path / f"every{every}"
        metrics = pretrain(cfg, out, tiny_store, tmp_path / "cache", progress=False)
        runs[every] = (
            load_file(out / "model.safetensors"),
            json.loads((out / "loss.json").read_text()),
            metrics,
        )
    (plain, plain_curve, _), (scored, curve, metrics) = runs[0], runs[2]
    assert plain.keys() == scored.keys()
    for key in plain:
        assert torch.equal(plain[key], scored[key]), key
    assert all("fg_ari" not in row for row in plain_curve + curve)
    assert plain_curve == curve  # no wall clock in the curve: a re-run repeats the outputs
    assert not (tmp_path / "every0" / "scores.json").exists()
    scores = json.loads((tmp_path / "every2" / "scores.json").read_text())
    assert [row["step"] for row in scores] == [2, 4]
    assert scores[-1]["mbo"] == pytest.approx(metrics["learned"]["mbo"], abs=1e-4)
    assert scores[-1]["grouping_mbo"] == pytest.approx(
        metrics["learned_grouping"]["mbo"], abs=1e-4
    )
    header = (tmp_path / "every2" / "scores.csv").read_text().splitlines()[0]
    assert header == "step,fg_ari,mbo,grouping_fg_ari,grouping_mbo"


def test_score_every_must_be_a_multiple_of_log_every():
    from pipeline.slots.config import PretrainConfig

    with pytest.raises(ValueError, match="score_every must be 0 or a multiple of log_every"):
        PretrainConfig(**{**SECTION, "score_every": 3})


def test_videosaur_scores_its_masks_streamed_over_the_whole_episode():
    import numpy as np

    from pipeline.slots.checkpoint import build_model
    from pipeline.slots.config import PretrainConfig
    from pipeline.slots.pretrain import _learned_masks

    class Cache:  # two episodes of 7 and 5 frames, rows 0-6 and 7-11
        features = np.random.default_rng(0).standard_normal((12, 9, 6)).astype(np.float16)

    cfg = PretrainConfig(model="videosaur", decoder="mlp", n_slots=3, slot_dim=8, feature_dim=8,
                         decoder_hidden=8, predictor_hidden=8, predictor_heads=2, steps=10,
                         warmup_steps=1)  # fmt: skip
    torch.manual_seed(0)
    model = build_model(cfg, 6, 9).eval()
    picks = [(0, 6, 6, 0), (0, 2, 2, 0), (0, 3, 10, 7)]  # late, early, second episode
    with torch.inference_mode():
        decoder, grouping = _learned_masks(model, cfg, Cache, picks)
        for i, (first, last) in enumerate([(0, 6), (0, 2), (7, 10)]):
            clip = torch.from_numpy(Cache.features[first : last + 1].astype(np.float32))[None]
            whole = model(clip)  # the episode from its first frame, a step a frame
            torch.testing.assert_close(decoder[i], whole["decoder_masks"][0, -1])
            torch.testing.assert_close(grouping[i], whole["masks"][0, -1])
    # a 3-frame training clip ending at frame 6 sees other slots than the whole episode does
    with torch.inference_mode():
        clip = torch.from_numpy(Cache.features[[2, 4, 6]].astype(np.float32))[None]
        assert not torch.allclose(model(clip)["masks"][0, -1], grouping[0])
