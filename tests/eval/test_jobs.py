"""Evaluation jobs: scenes of their own per policy seed, and bundled start states without
replacement."""

from __future__ import annotations

import dataclasses

import pytest

from pipeline.config import EvalConfig
from pipeline.envs import SUITES
from pipeline.errors import InputError
from pipeline.eval.evaluate import condition_parts, jobs_for

CFG = EvalConfig(conditions=("id",), episodes_per_task=5)


def test_each_policy_seed_gets_its_own_scenes_and_every_encoder_the_same_ones():
    seeds = [{j.seed for j in jobs_for(("a", "b"), CFG, p)} for p in (0, 1, 2)]
    assert all(len(s) == 10 for s in seeds)
    assert not (seeds[0] & seeds[1]) and not (seeds[1] & seeds[2])
    assert {j.seed for j in jobs_for(("a", "b"), CFG, 1)} == seeds[1]  # a function of its inputs
    assert all(j.start == -1 for j in jobs_for(("a",), CFG, 0))  # no bundled starts: none named


def test_bundled_starts_are_each_used_once_before_any_repeat():
    jobs = jobs_for(("a", "b"), CFG, 0, start_states=lambda task: 5)
    for task in ("a", "b"):
        assert sorted(j.start for j in jobs if j.task == task) == [0, 1, 2, 3, 4]
    with pytest.raises(InputError, match=r"episodes_per_task is 5 but a has 3 evaluation start "
                                         r"states; ask for at most 3.*repeat_starts"):  # fmt: skip
        jobs_for(("a",), CFG, 0, start_states=lambda task: 3)
    again = jobs_for(("a",), dataclasses.replace(CFG, repeat_starts=True), 0, lambda task: 3)
    assert [j.start for j in again] == [0, 1, 2, 0, 1]
    # the next policy seed takes the next starts: 10 distinct in 2 seeds x 5 rollouts of 50
    seeds = [jobs_for(("a",), CFG, p, lambda task: 50) for p in (0, 1)]
    assert len({j.start for jobs in seeds for j in jobs}) == 10


def test_libero_names_its_fifty_evaluation_starts():
    libero = SUITES.get("libero")
    task = libero.tasks()[0]
    assert libero.start_states(task) == 50
    assert SUITES.get("metaworld").start_states is None


def test_finished_conditions_of_another_request_are_removed_with_the_reason(tmp_path, capsys):
    out = tmp_path / "0"
    request = {"evaluate": "e", "demos": "d", "code": "c1"}
    first = condition_parts(out, request)
    (first / "id.parquet").write_text("episodes")
    assert condition_parts(out, request) == first and (first / "id.parquet").exists()
    second = condition_parts(out, {**request, "code": "c2", "demos": "d2"})
    assert not first.exists() and second.exists()
    assert f"evaluate: removing {first}: code, demos changed" in capsys.readouterr().err
