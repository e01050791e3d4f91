"""The stage-dependency check itself, on hand-made traces and locks."""

from __future__ import annotations

from tests.stage_deps import missing_deps, own_output, unmatched_stages

STAGES = {
    "encode@a": {"cmd": ["stages/encode.py", "--encoder", "a"],
                 "deps": ["stages/encode.py", "pipeline/encoders", "data/demos/m"],
                 "outs": ["data/features/m/a.zarr"]},
    "evaluate@a-0": {"cmd": ["stages/evaluate.py", "--encoder", "a"],
                     "deps": ["pipeline/eval", "data/features/m/a.zarr"],
                     "outs": ["data/eval/m/a/0"]},
}  # fmt: skip


def run(argv, modules=(), reads=()):
    return {"argv": argv, "modules": list(modules), "reads": list(reads)}


def test_listed_modules_and_folders_cover_what_ran():
    runs = [
        run(STAGES["encode@a"]["cmd"], ["pipeline/encoders/base.py"], ["data/demos/m/zarr.json"])
    ]
    assert missing_deps(runs, STAGES) == {}


def test_an_unlisted_module_or_data_path_is_reported():
    runs = [run(STAGES["encode@a"]["cmd"], ["pipeline/storage.py"], ["data/models/x/w.pt"])]
    assert missing_deps(runs, STAGES) == {"encode@a": ["data/models/x/w.pt", "pipeline/storage.py"]}


def test_own_partial_outputs_and_upstream_inputs_are_covered():
    assert own_output("data/features/m/.a.zarr.partial-12/zarr.json", ["data/features/m/a.zarr"])
    assert own_output("data/eval/m/a/.0.partial-1/id.parquet", ["data/eval/m/a/0"])
    assert not own_output("data/features/m/.b.zarr.partial-1", ["data/features/m/a.zarr"])
    # evaluate reads the demo store that made its feature store: a change there reruns it anyway
    runs = [run(STAGES["evaluate@a-0"]["cmd"], ["pipeline/eval/rollout.py"], ["data/demos/m/x"])]
    assert missing_deps(runs, STAGES) == {}


def test_a_stage_without_a_trace_is_named():
    assert unmatched_stages([run(STAGES["encode@a"]["cmd"])], STAGES) == ["evaluate@a-0"]
