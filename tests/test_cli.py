"""The `manirep` command line: help, clear errors with non-zero exit codes, the render command."""

from __future__ import annotations

import json

import yaml
from typer.testing import CliRunner

from pipeline.cli import app

runner = CliRunner()


def test_help_explains_commands():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for command in ("render", "preview", "info", "tasks"):
        assert command in result.output


def test_render_info_preview(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"render": {"metaworld": {
        "tasks": ["button-press"], "demos_per_task": 1, "cameras": ["corner2"],
        "resolution": [32, 32], "segmentation": False}}}))  # fmt: skip
    out, sheets, metrics = tmp_path / "demos", tmp_path / "sheets", tmp_path / "m.json"
    args = ["render", "-p", str(params), "--out", str(out), "--previews", str(sheets),
            "--metrics", str(metrics), "--no-progress"]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    summary = json.loads(metrics.read_text())
    assert summary["episodes"] == 1 and summary["frames"] > 10 and summary["frames_per_second"] > 0
    assert summary["expert_success"] == {"button-press": 1.0}
    assert "expert on button-press: 1/1 tries succeeded (100%)" in result.output
    assert (sheets / "button-press.png").stat().st_size > 1000
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "already exists" in again.output
    assert "button-press" in runner.invoke(app, ["info", str(out)]).output
    assert runner.invoke(app, ["preview", str(out), "--out", str(tmp_path / "p")]).exit_code == 0


def test_bad_params_exit_2_with_message(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"render": {"metaworld": {"demos_per_task": -1}}}))
    result = runner.invoke(app, ["render", "-p", str(params), "--out", str(tmp_path / "s")])
    assert result.exit_code == 2
    assert "demos_per_task must be positive, got -1" in result.output


def test_unknown_suite_exit_2(tmp_path):
    result = runner.invoke(app, ["tasks", "--suite", "libero-1000"])
    assert result.exit_code == 2 and "known: libero, metaworld" in result.output


def test_missing_store_exit_2(tmp_path):
    result = runner.invoke(app, ["info", str(tmp_path / "none")])
    assert result.exit_code == 2 and "does not exist" in result.output


def test_evaluate_unknown_encoder_names_the_known_ones(tmp_path, tiny_store):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"encoders": {"efficientnet_lite0": {"image_size": 64}}}))
    result = runner.invoke(app, ["evaluate", "--encoder", "nope", "-p", str(params), "--demos",
                                 str(tiny_store), "--out", str(tmp_path / "e")])  # fmt: skip
    assert result.exit_code == 2 and "no encoder 'nope'" in result.output
    assert "efficientnet_lite0" in result.output and not (tmp_path / "e").exists()


def test_missing_policy_checkpoint_exit_2(tmp_path, tiny_store):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"encoders": {"efficientnet_lite0": {"image_size": 64}}}))
    result = runner.invoke(app, ["evaluate", "--encoder", "efficientnet_lite0", "-p", str(params),
                                 "--demos", str(tiny_store), "--policy", str(tmp_path / "none"),
                                 "--out", str(tmp_path / "e")])  # fmt: skip
    assert result.exit_code == 2 and "run the train stage" in result.output


def test_yaml_syntax_error_names_file_line_and_column(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("render:\n  metaworld:\n    tasks: [button-press\n    demos_per_task: 1\n")
    result = runner.invoke(app, ["render", "-p", str(params), "--out", str(tmp_path / "s")])
    assert result.exit_code == 2
    assert f"{params}:4:" in result.output and "YAML syntax error" in result.output
    assert "Traceback" not in result.output and result.exception.__class__ is SystemExit


def test_a_key_given_twice_is_refused_with_both_lines(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("train:\n  steps: 5\nevaluate: {}\ntrain:\n  steps: 9\n")
    result = runner.invoke(app, ["render", "-p", str(params), "--out", str(tmp_path / "s")])
    assert result.exit_code == 2
    assert f"{params}:4:" in result.output
    assert "'train' given twice (first on line 1)" in result.output


def test_unexpected_errors_keep_their_traceback(tmp_path, monkeypatch):
    """Only the project's own errors become one-line messages; a bug's ValueError propagates."""
    import pipeline.envs

    def broken(name):
        raise ValueError("a bug, not bad input")

    monkeypatch.setattr(pipeline.envs.SUITES, "get", broken)
    result = runner.invoke(app, ["tasks", "--suite", "metaworld"])
    assert result.exit_code == 1 and isinstance(result.exception, ValueError)


def test_unknown_condition_fails_before_any_rollout(tmp_path, tiny_store, monkeypatch):
    import pipeline.eval.evaluate

    def no_rollouts(*args, **kwargs):
        raise AssertionError("rollouts started before every condition was checked")

    monkeypatch.setattr(pipeline.eval.evaluate, "start_hosts", no_rollouts)
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"evaluate": {"conditions": ["id", "fog"]}}))
    result = runner.invoke(app, ["evaluate", "--encoder", "expert", "-p", str(params), "--demos",
                                 str(tiny_store), "--out", str(tmp_path / "e")])  # fmt: skip
    assert result.exit_code == 2 and "'fog'" in result.output and "lighting" in result.output
    assert not (tmp_path / "e").exists()
