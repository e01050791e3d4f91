"""End to end: `dvc repro` of the pipeline on a tiny profile, in a copy of the repository."""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from pipeline.profiles import profile_path
from tests.browser import visit_offline
from tests.conftest import REPO
from tests.stage_deps import (
    format_gaps,
    locked_stages,
    missing_deps,
    stage_runs,
    unmatched_stages,
)

TRACER = REPO / "tests" / "tracing"  # its sitecustomize.py records imports and reads

TINY = yaml.safe_load(profile_path("tiny").read_text())


def venv_env() -> dict[str, str]:
    """This environment with the interpreter's folder first on PATH (`dvc` spawns `dvc`)."""
    return {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}


def run(args: list[str], cwd: Path, trace: Path | None = None) -> str:
    """Run `args` in `cwd`; with `trace`, every Python process records what it used there."""
    env = venv_env()
    if trace is not None:
        trace.mkdir(parents=True, exist_ok=True)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(TRACER), env.get("PYTHONPATH")]))
        env["MANIREP_TRACE_DIR"] = str(trace)
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"{args} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout + done.stderr


def copy_repo(dest: Path) -> Path:
    """The committed and new (not ignored) files of the repository, as a fresh git repo."""
    listed = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, capture_output=True, text=True
    ).stdout.split()
    for name in listed:
        if (REPO / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, dest / name)
    run(["git", "init", "-q"], dest)
    return dest


def git_commit(cwd: Path) -> None:
    run(["git", "add", "-A"], cwd)
    run(["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "state"], cwd)


@pytest.mark.slow
def test_dvc_repro_tiny_profile(tmp_path):
    repo = copy_repo(tmp_path / "a")
    (repo / "params.yaml").write_text(yaml.safe_dump(TINY))
    dvc = [sys.executable, "-m", "dvc"]
    run(dvc + ["remote", "add", "--local", "-f", "-d", "shared", str(tmp_path / "remote")], repo)

    first = run(dvc + ["repro"], repo, trace=tmp_path / "trace")
    assert "Running stage 'render@metaworld'" in first
    assert (repo / "data/demos/metaworld/zarr.json").is_file()
    assert (repo / "data/previews/metaworld/button-press.png").is_file()
    assert "Running stage 'encode@metaworld-efficientnet_lite0'" in first
    assert (repo / "data/features/metaworld/efficientnet_lite0.zarr/zarr.json").is_file()
    assert "Running stage 'train@metaworld-efficientnet_lite0-0'" in first
    assert "Running stage 'train_blind@metaworld-0'" in first
    assert (
        repo / "data/models/policy/metaworld/efficientnet_lite0/0/policy/model.safetensors"
    ).is_file()
    assert "Running stage 'evaluate@metaworld-efficientnet_lite0-0'" in first
    assert "Running stage 'evaluate_blind@metaworld-0'" in first
    assert (repo / "data/eval/metaworld/efficientnet_lite0/0/episodes.parquet").is_file()
    assert "Running stage 'render@metaworld_views'" in first  # the slot model's extra video
    assert not (repo / "data/features/metaworld_views").exists(), "views are never encoded"
    assert "Running stage 'pretrain@dinosaur'" in first
    mixture = json.loads((repo / "data/metrics/pretrain/dinosaur.json").read_text())["sources"]
    assert mixture == ["metaworld/corner2", "metaworld_views/corner", "metaworld_views/topview"]
    assert "Running stage 'encode_slots@metaworld-dinosaur'" in first
    assert "Running stage 'evaluate@metaworld-dinosaur-0'" in first
    for stage in ("render@so100", "encode_slice@so100-efficientnet_lite0",
                  "train_slice@so100-efficientnet_lite0-0", "train_blind_slice@so100-0",
                  "evaluate_slice@so100-efficientnet_lite0-0", "evaluate_blind_slice@so100-0"):
        assert f"Running stage '{stage}'" in first  # the slice: a second, smaller grid
    assert "encode_slots@so100-dinosaur" not in first  # slot models are swept in the main grid
    assert "Running stage 'report'" in first
    assert (repo / "data/report/report.html").is_file()
    assert "so100" in (repo / "data/report/report.md").read_text()

    check_stage_deps(repo, tmp_path / "trace")
    check_report_in_browser(repo / "data/report/report.html", tmp_path / "report.png")

    second = run(dvc + ["repro"], repo)
    assert "Running stage" not in second, "a second repro must do nothing"

    git_commit(repo)
    run(dvc + ["push"], repo)
    teammate = tmp_path / "b"
    run(["git", "clone", "-q", str(repo), str(teammate)], tmp_path)
    run(
        dvc + ["remote", "add", "--local", "-f", "-d", "shared", str(tmp_path / "remote")], teammate
    )
    run(dvc + ["pull"], teammate)
    pulled = run(dvc + ["repro"], teammate)
    assert "Running stage" not in pulled, "a teammate's pull must make repro a no-op"

    check_queued_sweep(repo, dvc)

    changed = copy.deepcopy(TINY)
    changed["render"]["metaworld"]["demos_per_task"] = 2
    (repo / "params.yaml").write_text(yaml.safe_dump(changed))
    assert "render.metaworld.demos_per_task" in run(dvc + ["params", "diff"], repo)
    third = run(dvc + ["repro"], repo)
    assert "Running stage 'render@metaworld'" in third
    assert "Running stage 'render@metaworld_views'" not in third, "views have their own section"
    assert "Running stage 'encode@metaworld-efficientnet_lite0'" in third

    changed["encoders"]["efficientnet_lite0"]["dtype"] = "bfloat16"
    (repo / "params.yaml").write_text(yaml.safe_dump(changed))
    fourth = run(dvc + ["repro"], repo)
    assert "Running stage 'encode@metaworld-efficientnet_lite0'" in fourth
    assert "Running stage 'render@metaworld'" not in fourth, "an encoder option must not rerender"
    assert "Running stage 'train@metaworld-efficientnet_lite0-0'" in fourth
    assert "Running stage 'train_blind@metaworld-0'" not in fourth, (
        "an encoder option must not retrain blind"
    )
    assert "Running stage 'pretrain@dinosaur'" not in fourth
    assert "Running stage 'train@metaworld-dinosaur-0'" not in fourth, (
        "another encoder's chain must not rerun"
    )

    check_scaled_out_repro(repo, dvc, changed)


def check_scaled_out_repro(repo: Path, dvc: list[str], params: dict) -> None:
    """The same pipeline with encode and evaluate on a local Ray cluster and training under
    torchrun with 2 gloo processes, started by the stages themselves from params.yaml."""
    scaled = copy.deepcopy(params)
    scaled["encode"].update(backend="ray", workers=2, threads=1)
    scaled["evaluate"].update(backend="ray", workers=2, threads=1)
    scaled["train"].update(launcher="torchrun", nproc=2, threads=1)
    (repo / "params.yaml").write_text(yaml.safe_dump(scaled))
    fifth = run(dvc + ["repro"], repo)
    for stage in ("encode@metaworld-efficientnet_lite0", "train@metaworld-efficientnet_lite0-0",
                  "train_blind@metaworld-0", "evaluate@metaworld-efficientnet_lite0-0",
                  "evaluate@metaworld-dinosaur-0", "report"):  # fmt: skip
        assert f"Running stage '{stage}'" in fifth
    train = json.loads(
        (repo / "data/metrics/train/metaworld/efficientnet_lite0/0.json").read_text()
    )
    assert train["processes"] == 2
    episodes = repo / "data/eval/metaworld/dinosaur/0/episodes.parquet"
    assert episodes.is_file() and not list(episodes.parent.parent.glob(".0.partial-*"))


def check_report_in_browser(page: Path, screenshot: Path) -> None:
    """The real report in headless Chromium, network off: every image loads, nothing is fetched,
    the console stays clean; the screenshot is left in the test's folder."""
    visit = visit_offline(page, screenshot)
    assert visit.images and all(i["loaded"] for i in visit.images), visit.images
    assert not visit.fetched, f"the report fetched {visit.fetched}"
    assert not visit.console_errors and not visit.page_errors, visit
    assert screenshot.stat().st_size > 10_000


def check_queued_sweep(repo: Path, dvc: list[str]) -> None:
    """Two experiments queued with `-S` overrides run two at a time (`dvc queue start -j 2`),
    each in its own workspace from the shared cache: only the stages the override touches."""
    for horizon in (8, 12):
        run(dvc + ["exp", "run", "--queue", "-S", f"evaluate.horizon={horizon}",
                   "-n", f"eval-{horizon}"], repo)  # fmt: skip
    # The workers are forked children of `dvc queue start` that keep its stdout and stderr
    # open until the queue is drained, so its output goes to a file rather than a pipe.
    log = repo.parent / "queue-start.log"
    with log.open("w") as sink:
        started = subprocess.run(
            dvc + ["queue", "start", "-j", "2"], cwd=repo, env=venv_env(), stdout=sink,
            stderr=subprocess.STDOUT, timeout=120,
        )  # fmt: skip
    assert started.returncode == 0, log.read_text()
    began, deadline = time.monotonic(), time.monotonic() + 1500
    while time.monotonic() < deadline:
        status = run(dvc + ["queue", "status"], repo)
        if "Running" not in status and "Queued" not in status:
            break
        time.sleep(5)
    else:
        run(dvc + ["queue", "stop", "--kill"], repo)
    print(f"queued sweep: {time.monotonic() - began:.0f} s for 2 experiments on 2 workers")
    assert status.count("Success") == 2, status
    logs = run(dvc + ["queue", "logs", "eval-8"], repo)
    assert (
        "Running stage 'evaluate@metaworld-efficientnet_lite0-0'" in logs
        and "Running stage 'report'" in logs
    )
    assert "Running stage 'train@" not in logs and "Running stage 'render@" not in logs
    shown = json.loads(run(dvc + ["exp", "show", "--json"], repo))
    names = {e.get("name") for commit in shown for e in (commit.get("experiments") or [])}
    assert {"eval-8", "eval-12"} <= names, names


def check_stage_deps(repo: Path, trace: Path) -> None:
    """Every `pipeline/` module a stage imported and every `data/` path it read is in its deps."""
    runs, stages = stage_runs(trace), locked_stages(repo / "dvc.lock")
    assert not unmatched_stages(runs, stages), "a stage ran without leaving its trace"
    gaps = missing_deps(runs, stages)
    assert not gaps, "dvc.yaml misses what these stages used:\n" + format_gaps(gaps)
    # The check fails when a module a stage really imports is dropped from its deps.
    train = stages["train@metaworld-efficientnet_lite0-0"]
    train["deps"] = [d for d in train["deps"] if d != "pipeline/storage.py"]
    assert (
        "pipeline/storage.py" in missing_deps(runs, stages)["train@metaworld-efficientnet_lite0-0"]
    )
