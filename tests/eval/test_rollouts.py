"""Rollouts through the real loop: the expert's known success, a trained tiny policy, refusals."""

from __future__ import annotations

import dataclasses
import json

import pyarrow.parquet as pq
import pytest

from pipeline.config import EvalConfig, Params, TrainConfig
from pipeline.demos.reader import DemoStore
from pipeline.encoders.base import EncoderOptions
from pipeline.envs.scenes import SceneSpec
from pipeline.eval.actors import EXPERT, check_online_features, demo_settings
from pipeline.eval.evaluate import evaluate, jobs_for
from pipeline.eval.rollout import ExpertActor, run_rollouts
from pipeline.eval.workers import start_hosts
from pipeline.features.encode import encode_store
from pipeline.features.reader import FeatureStore
from pipeline.policies.fit import fit_policy
from pipeline.zoo import build_encoder

EVAL = EvalConfig(
    conditions=("id", "lighting"),
    episodes_per_task=2,
    horizon=150,
    workers=0,
    videos_per_condition=1,
    check_frames=3,
)
OPTIONS = EncoderOptions(image_size=64)


@pytest.mark.parametrize("workers,envs", [(0, 1), (0, 3), (2, 3)])
def test_expert_through_the_loop_succeeds(tiny_store, workers, envs):
    demos = DemoStore(tiny_store)
    hosts = start_hosts(
        workers, envs, SceneSpec("metaworld", "distractors-easy", "eval", demo_settings(demos))
    )
    try:
        jobs = jobs_for(demos.tasks, dataclasses.replace(EVAL, episodes_per_task=2), 0)
        episodes, videos, timings = run_rollouts(
            hosts,
            jobs,
            ExpertActor(),
            demos.attrs["instructions"],
            150,
            "distractors-easy",
            videos=1,
            video_camera="corner2",
            progress=False,
        )
    finally:
        for host in hosts:
            host.close()
    assert [e.success for e in episodes] == [True] * 4  # the experts solve both tasks every time
    assert all(e.steps < 150 for e in episodes) and len({e.seed for e in episodes}) == 4
    assert not {e.seed for e in episodes} & set(demos.episodes["seed"].tolist())
    assert len(videos) == 1 and videos[0][1].shape[1:] == (48, 64, 3)
    assert timings["env"] > 0


class SpyExpert(ExpertActor):
    """The expert, recording which env slots it was asked to act for and which restarted."""

    def reset(self, n_envs: int) -> None:
        super().reset(n_envs)
        self.calls: list[list[int]] = []
        self.restarts: list[list[int]] = []

    def restart(self, envs: list[int]) -> None:
        self.restarts.append(list(envs))

    def act(self, observations, instructions, envs):
        assert len(observations) == len(instructions) == len(envs)
        self.calls.append(list(envs))
        return super().act(observations, instructions, envs)


def test_a_finished_env_starts_the_next_job_and_is_never_acted_for(tiny_store):
    """Five jobs on two env slots: each slot takes the next job as soon as its episode ends,
    the actor sees only running slots, and each episode is the one its job gives alone."""
    demos = DemoStore(tiny_store)
    jobs = jobs_for(demos.tasks, dataclasses.replace(EVAL, episodes_per_task=3), 0)[:5]
    args = (demos.attrs["instructions"], 150, "id")
    hosts = start_hosts(0, 2, SceneSpec("metaworld", "id", "train", demo_settings(demos)))
    spy = SpyExpert()
    try:
        episodes, videos, _ = run_rollouts(hosts, jobs, spy, *args, videos=3,
                                           video_camera="corner2", progress=False)  # fmt: skip
        alone = [run_rollouts(hosts[:1], [job], ExpertActor(), *args, progress=False)[0][0]
                 for job in jobs]  # fmt: skip
    finally:
        for host in hosts:
            host.close()
    assert [(e.task, e.index) for e in episodes] == [(j.task, j.index) for j in jobs]
    assert [(e.success, e.steps) for e in episodes] == [(e.success, e.steps) for e in alone]
    assert sum(len(envs) for envs in spy.calls) == sum(e.steps for e in episodes)
    assert len(spy.calls) < sum(e.steps for e in episodes[:2]) + max(e.steps for e in episodes)
    assert sum(map(len, spy.restarts)) == 3  # jobs 3..5 started on freed slots
    assert [(e.task, e.index) for e, _ in videos] == [(j.task, j.index) for j in jobs[:3]]
    assert [len(clip) for _, clip in videos] == [e.steps + 1 for e in episodes[:3]]


class FrameSpy(ExpertActor):
    """The expert, counting the observations it was handed with and without frames."""

    def __init__(self, sees_frames: bool) -> None:
        self.sees_frames = sees_frames
        self.with_frames = self.without = 0

    def act(self, observations, instructions, envs):
        seen = sum(bool(o.frames) for o in observations)
        self.with_frames, self.without = self.with_frames + seen, self.without + len(envs) - seen
        return super().act(observations, instructions, envs)


def test_envs_render_only_for_an_actor_that_reads_frames_or_a_filmed_episode(tiny_store):
    """An actor that reads no frames gets none (but the filmed episode still gets its video),
    and the episodes are the same as with a render every step: rendering moves no state."""
    demos = DemoStore(tiny_store)
    jobs = jobs_for(demos.tasks, dataclasses.replace(EVAL, episodes_per_task=2), 0)
    args = (demos.attrs["instructions"], 150, "id")
    hosts = start_hosts(0, 2, SceneSpec("metaworld", "id", "train", demo_settings(demos)))
    seeing, blind = FrameSpy(True), FrameSpy(False)
    try:
        film = {"videos": 1, "video_camera": "corner2", "progress": False}
        rendered, clips, _ = run_rollouts(hosts, jobs, seeing, *args, **film)
        unrendered, blind_clips, _ = run_rollouts(hosts, jobs, blind, *args, **film)
    finally:
        for host in hosts:
            host.close()
    assert [(e.success, e.steps) for e in unrendered] == [(e.success, e.steps) for e in rendered]
    assert seeing.without == 0 and seeing.with_frames == sum(e.steps for e in rendered)
    assert blind.with_frames == rendered[0].steps  # only the filmed first job rendered
    assert blind.without == sum(e.steps for e in rendered[1:])
    assert (blind_clips[0][1] == clips[0][1]).all()


def test_expert_evaluation_writes_tables(tiny_store, tmp_path):
    params = Params(evaluate=EVAL)
    summary = evaluate(params, EXPERT, 0, tmp_path / "e", tiny_store, progress=False)
    assert summary["conditions"]["id"]["success"] == 1.0
    assert summary["conditions"]["lighting"]["success"] == 1.0
    table = pq.read_table(tmp_path / "e" / "episodes.parquet").to_pylist()
    assert len(table) == 8 and {r["condition"] for r in table} == {"id", "lighting"}
    assert {"task", "condition", "seed", "success", "steps", "seconds"} <= set(table[0])
    assert len(list((tmp_path / "e" / "videos").glob("*.mp4"))) == 2
    assert json.loads((tmp_path / "e" / "summary.json").read_text())["encoder"] == "expert"
    with pytest.raises(FileExistsError, match="--overwrite"):
        evaluate(params, EXPERT, 0, tmp_path / "e", tiny_store, progress=False)


def assert_summary_matches_rows(summary: dict, rows: list[dict]) -> None:
    """summary.json's success per task and condition is the mean of its episode rows; each
    condition's success the mean over its tasks, inside its interval."""
    for condition, entry in summary["conditions"].items():
        for task, value in entry["per_task"].items():
            mine = [r["success"] for r in rows if (r["task"], r["condition"]) == (task, condition)]
            assert value == pytest.approx(sum(mine) / len(mine))
        assert entry["success"] == pytest.approx(sum(entry["per_task"].values()) / 2)
        assert entry["ci95"][0] <= entry["success"] <= entry["ci95"][1]


@pytest.fixture(scope="module")
def trained(tiny_store, tmp_path_factory):
    root = tmp_path_factory.mktemp("trained")
    encoder = build_encoder("efficientnet_lite0", OPTIONS)
    encode_store(DemoStore(tiny_store), encoder, OPTIONS, root / "f.zarr", progress=False)
    train = TrainConfig(
        steps=20,
        batch_size=16,
        width=32,
        layers=1,
        heads=2,
        head_hidden=32,
        eval_every=10,
        checkpoint_every=10,
        history=2,
        chunk=4,
    )
    params = Params(encoders={"efficientnet_lite0": OPTIONS}, train=train, evaluate=EVAL)
    fit_policy(
        params, "efficientnet_lite0", 0, tiny_store, root / "f.zarr", root / "p", progress=False
    )
    return params, root


def test_trained_policy_rolls_out_on_two_tasks_and_two_conditions(tiny_store, trained, tmp_path):
    params, root = trained
    params = dataclasses.replace(params, evaluate=dataclasses.replace(EVAL, horizon=40, workers=2))
    summary = evaluate(
        params,
        "efficientnet_lite0",
        0,
        tmp_path / "e",
        tiny_store,
        root / "p" / "policy",
        progress=False,
    )
    assert set(summary["conditions"]) == {"id", "lighting"}
    for entry in summary["conditions"].values():
        assert entry["episodes"] == 4
        assert set(entry["per_task"]) == {"button-press", "drawer-open"}
    assert_summary_matches_rows(
        summary, pq.read_table(tmp_path / "e" / "episodes.parquet").to_pylist()
    )
    for condition in ("id", "lighting"):
        times = summary["timings"][condition]
        assert 0 < times["encode"] < times["total"] and 0 < times["policy"] < times["total"]


def test_online_features_equal_stored(tiny_store, trained):
    _, root = trained
    encoder = build_encoder("efficientnet_lite0", OPTIONS)
    worst = check_online_features(encoder, DemoStore(tiny_store), FeatureStore(root / "f.zarr"), 3)
    assert worst < 2e-2


def test_missing_checkpoint_and_encoder_mismatch(tiny_store, trained, tmp_path):
    params, root = trained
    with pytest.raises(FileNotFoundError, match="not a policy checkpoint"):
        evaluate(
            params,
            "efficientnet_lite0",
            0,
            tmp_path / "x",
            tiny_store,
            tmp_path / "none",
            progress=False,
        )
    other = dataclasses.replace(
        params, encoders={"efficientnet_lite0": EncoderOptions(image_size=64, random_init=True)}
    )
    with pytest.raises(ValueError, match="weights_sha256="):
        evaluate(
            other,
            "efficientnet_lite0",
            0,
            tmp_path / "y",
            tiny_store,
            root / "p" / "policy",
            progress=False,
        )


def test_an_act_policy_goes_through_the_same_evaluate_stage(tiny_store, trained, tmp_path):
    """ACT, open loop over chunks of 4 run 3 at a time, in worker processes: same tables."""
    from pipeline.policies.config import ActArch

    params, root = trained
    act = ActArch(chunk_size=4, n_action_steps=3, dim_model=32, n_heads=2, dim_feedforward=64,
                  n_encoder_layers=1, n_vae_encoder_layers=1, latent_dim=8)  # fmt: skip
    params = dataclasses.replace(
        params, train=dataclasses.replace(params.train, policy="act", act=act),
        evaluate=dataclasses.replace(EVAL, conditions=("id",), horizon=30, workers=2),
    )  # fmt: skip
    fit_policy(
        params, "efficientnet_lite0", 0, tiny_store, root / "f.zarr", tmp_path / "p", progress=False
    )
    summary = evaluate(params, "efficientnet_lite0", 0, tmp_path / "e", tiny_store,
                       tmp_path / "p" / "policy", progress=False)  # fmt: skip
    rows = pq.read_table(tmp_path / "e" / "episodes.parquet").to_pylist()
    assert (
        summary["encoder"] == "efficientnet_lite0+act"
        and summary["conditions"]["id"]["episodes"] == 4
    )
    assert {r["encoder"] for r in rows} == {"efficientnet_lite0+act"}
    assert sorted((r["task"], r["index"]) for r in rows) == [
        ("button-press", 0), ("button-press", 1), ("drawer-open", 0), ("drawer-open", 1)
    ]  # fmt: skip
    assert len({r["seed"] for r in rows}) == 4 and {r["policy_seed"] for r in rows} == {0}
    assert all(0 < r["steps"] <= 30 and (r["success"] or r["steps"] == 30) for r in rows)
    assert_summary_matches_rows(summary, rows)
