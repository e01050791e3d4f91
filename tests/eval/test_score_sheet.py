"""Hand-scored real-arm rollouts: a CSV in, the evaluate stage's files out, paired in the report."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.config import ConfigError, Params, from_mapping
from pipeline.errors import InputError
from pipeline.eval.score_sheet import read_sheet
from pipeline.report.build import build_report

TASKS = ("banana_bowl", "close_drawer")


def sheet(path, wins: int, extra: str = "") -> None:
    """3 rollouts per task under id and lighting; the first `wins` of each succeed."""
    lines = ["task,condition,rollout,success,notes"]
    lines += [f"{t},{c},{r},{'yes' if r < wins else 'no'},"
              for t in TASKS for c in ("id", "lighting") for r in range(3)]  # fmt: skip
    path.write_text("\n".join(lines) + "\n" + extra)


def test_scored_rollouts_land_in_the_report_beside_each_other(tmp_path):
    runner = CliRunner()
    for encoder, wins in (("resnet50", 1), ("videosaur_star", 3)):
        sheet(tmp_path / f"{encoder}.csv", wins)
        out = tmp_path / "eval" / "so100_real" / encoder / "0"
        result = runner.invoke(app, ["score", str(tmp_path / f"{encoder}.csv"), "--encoder",
                                     encoder, "--out", str(out)])  # fmt: skip
        assert result.exit_code == 0, result.output
        assert "lighting" in result.output and "over 6 rollouts" in result.output
    summary = json.loads((tmp_path / "eval/so100_real/resnet50/0/summary.json").read_text())
    assert summary["conditions"]["id"]["success"] == pytest.approx(1 / 3)
    again = runner.invoke(app, ["score", str(tmp_path / "resnet50.csv"), "--encoder", "resnet50",
                                "--out", str(tmp_path / "eval/so100_real/resnet50/0")])  # fmt: skip
    assert again.exit_code == 2 and "--overwrite" in again.output
    evals = {"so100_real": tmp_path / "eval" / "so100_real"}
    settings = from_mapping(Params, {"report": {"reference": "resnet50"}}).report
    metrics = build_report(evals, tmp_path / "report", [], "real", settings=settings)
    diff = metrics["so100_real"]["difference_vs_reference"]["encoders"]["videosaur_star"]
    assert diff["ID"]["difference"] == pytest.approx(2 / 3, abs=1e-4)  # paired per rollout
    assert diff["ID"]["episodes"] == 6
    assert "| encoder | SO-100 (real) |" in (tmp_path / "report" / "report.md").read_text()


@pytest.mark.parametrize(
    "extra,match",
    [("banana_bowl,id,0,yes,\n", r":14: rollout 0 of 'banana_bowl' under 'id' is scored twice"),
     ("banana_bowl,rain,7,yes,\n", r":14: condition 'rain' is not one of id, distractors"),
     ("banana_bowl,id,7,maybe,\n", r":14: success 'maybe' is not one of"),
     ("banana_bowl,id,x,yes,\n", r":14: rollout and steps must be integers")],
)  # fmt: skip
def test_a_bad_row_names_its_line(tmp_path, extra, match):
    sheet(tmp_path / "s.csv", 1, extra)
    with pytest.raises(InputError, match=match):
        read_sheet(tmp_path / "s.csv")


def test_a_sheet_of_another_layout_and_a_scored_simulated_suite_are_refused(tmp_path):
    (tmp_path / "s.csv").write_text("task,ok\nbanana_bowl,1\n")
    with pytest.raises(InputError, match=r"required \['task', 'condition', 'rollout', 'success'\]"):
        read_sheet(tmp_path / "s.csv")
    with pytest.raises(ConfigError, match=r"report.scored \['metaworld'\] are swept"):
        from_mapping(Params, {"report": {"scored": ["metaworld"]}})
