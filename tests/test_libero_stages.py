"""LIBERO through every stage by params alone: render, encode, train, evaluate (with a visual
condition and the online-vs-stored feature check), report, on a tiny LIBERO profile."""

from __future__ import annotations

import json

import yaml
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.profiles import profile_path

runner = CliRunner()
TASK = "k10-close-the-top-drawer-of-the-cabinet"


def tiny_libero(path) -> None:
    params = yaml.safe_load(profile_path("tiny").read_text())
    params["render"] = {"libero": {"tasks": [TASK], "demos_per_task": 1, "cameras": ["agentview"],
                                   "resolution": [32, 32], "horizon": 300, "chunk_frames": 16,
                                   "shard_frames": 64}}  # fmt: skip
    for stage in ("encode", "train", "evaluate"):
        params[stage]["suite"] = "libero"
    params["sweep"]["encoders"] = ["efficientnet_lite0"]
    params["evaluate"].update(conditions=["id", "distractors-easy"], horizon=15)
    path.write_text(yaml.safe_dump(params))


def invoke(args: list[str]) -> str:
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return result.output


def test_every_stage_runs_on_libero(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tiny_libero(tmp_path / "params.yaml")
    invoke(["render", "--suite", "libero", "--no-progress"])
    invoke(["encode", "--encoder", "efficientnet_lite0", "--no-progress"])
    invoke(["train", "--encoder", "efficientnet_lite0", "--seed", "0", "--no-progress"])
    out = invoke(["evaluate", "--encoder", "efficientnet_lite0", "--seed", "0", "--no-progress"])
    assert "distractors-easy" in out and "id" in out
    summary = json.loads(
        (tmp_path / "data/eval/libero/efficientnet_lite0/0/summary.json").read_text()
    )
    assert summary["check"]["online_vs_stored_max_abs"] < 5e-2  # rollouts see what encode saw
    assert {"id", "distractors-easy"} <= set(summary["conditions"])
    invoke(["train", "--encoder", "blind", "--seed", "0", "--no-progress"])
    invoke(["evaluate", "--encoder", "blind", "--seed", "0", "--no-progress"])
    invoke(["report"])
    report = (tmp_path / "data/report/report.md").read_text()
    assert "LIBERO-90" in report and "KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet" in report
