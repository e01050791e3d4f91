"""LIBERO through every stage by params alone: render, encode, train, evaluate (with a visual
condition and the online-vs-stored feature check), report, on a tiny profile of both suites."""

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
    params["render"]["libero"] = {"tasks": [TASK], "demos_per_task": 1, "cameras": ["agentview"],
                                   "resolution": [32, 32], "horizon": 300, "chunk_frames": 16,
                                   "shard_frames": 64}  # fmt: skip
    params["render"].pop("so100")  # the tiny profile's slice: not this test's
    params["sweep"].update(suites=["libero", "metaworld"], encoders=["efficientnet_lite0"],
                           slice={"suites": []})  # fmt: skip
    metaworld = {"conditions": ["id"], "horizon": 10}
    params["evaluate"].update(conditions=["id", "distractors-easy"], horizon=15,
                              per_suite={"metaworld": metaworld})  # fmt: skip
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
    mw = ["--suite", "metaworld", "--no-progress"]  # the second suite, beside it in one report
    invoke(["render", *mw])
    invoke(["encode", "--encoder", "efficientnet_lite0", *mw])
    invoke(["train", "--encoder", "efficientnet_lite0", *mw])
    out = invoke(["evaluate", "--encoder", "efficientnet_lite0", *mw])
    assert "distractors-easy" not in out  # evaluate.per_suite.metaworld: id only
    invoke(["report"])
    report = (tmp_path / "data/report/report.md").read_text()
    assert "KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet" in report
    assert "| encoder | LIBERO-90 | MetaWorld | Average |" in report
    assert "## LIBERO-90: generalization" in report and "## MetaWorld: generalization" in report
    assert (tmp_path / "data/report/metaworld-conditions.png").is_file()
