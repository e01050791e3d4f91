"""The evaluate stage: a trained policy (or the scripted expert) in live rollouts per condition.

Writes `<out>/episodes.parquet` (task, condition, seed, success, steps, wall time),
`<out>/summary.json` (per condition: success per task, mean, bootstrap CI) and
`<out>/videos/<condition>-<task>-<index>.mp4`. Before rolling out it replays a demonstration's
seed and checks that the encoder sees the features the policy was trained on. Each finished
condition's episodes (and videos) are kept in a hidden folder beside `out`, named after a digest
of what was asked for; a rerun of the same request skips those conditions, and the folder is
removed once the outputs are written.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch

from pipeline.config import EvalConfig, Params
from pipeline.demos.reader import DemoStore
from pipeline.envs.base import SUITES, RenderSettings
from pipeline.envs.conditions import build_condition
from pipeline.envs.scenes import SceneSpec
from pipeline.errors import InputError, OutputExistsError
from pipeline.eval.actors import EXPERT, build_actor, demo_settings
from pipeline.eval.metrics import write_evaluation
from pipeline.eval.rollout import Actor, Episode, Job, run_rollouts
from pipeline.eval.video import write_video
from pipeline.eval.workers import start_hosts
from pipeline.mapping import to_mapping
from pipeline.policies.fit import BLIND, policy_dir, row_label
from pipeline.seeding import seed_for
from pipeline.storage import changed_parts, code_digest, digest_json


def jobs_for(
    tasks: tuple[str, ...],
    cfg: EvalConfig,
    policy_seed: int,
    start_states: Callable[[str], int] | None = None,
) -> list[Job]:
    """Every task x episode index, with evaluation seeds. Each policy seed rolls out in scenes of
    its own (a scene is never shared by two training runs of one encoder: more distinct scenes
    per condition), and every encoder's policy seed i in the same ones (episodes pair up); a
    task's scenes are the same under every condition. With `start_states` (a suite's bundled
    starts per task), policy seed p's episode i begins from start (p E + i) mod n, E the episodes
    per task: each start once per policy seed before any repeats, and other starts for other
    seeds while there are enough; more episodes than starts only with `repeat_starts`."""
    jobs = []
    for t in tasks:
        starts = start_states(t) if start_states is not None else 0
        if starts and cfg.episodes_per_task > starts and not cfg.repeat_starts:
            raise InputError(
                f"evaluate.episodes_per_task is {cfg.episodes_per_task} but {t} has {starts} "
                f"evaluation start states; ask for at most {starts}, or set "
                "evaluate.repeat_starts: true to run some twice"
            )
        for i in range(cfg.episodes_per_task):
            seed = seed_for("eval", cfg.seed, t, i, policy_seed=policy_seed)
            start = (policy_seed * cfg.episodes_per_task + i) % starts if starts else -1
            jobs.append(Job(t, i, seed, start))
    return jobs


def evaluation_request(
    params: Params, encoder_name: str, seed: int, demos: DemoStore, policy: Path | None
) -> dict[str, str]:
    """A digest per part of what the rollouts depend on: settings, demos, encoder, policy files
    and the code; the digest of them all names the resumable folder."""
    request: dict[str, Any] = {"evaluate": to_mapping(params.evaluate), "encoder": encoder_name,
                               "seed": seed, "demos": demos.fingerprint,
                               "code": code_digest()}  # fmt: skip
    if encoder_name not in (EXPERT, BLIND):
        request["options"] = to_mapping(params.encoder_options(encoder_name)[1])
    if encoder_name != EXPERT:
        folder = policy or policy_dir(params.evaluate.suite, encoder_name, seed,
                                      params.train.policy) / "policy"  # fmt: skip
        request["policy"] = [
            hashlib.sha256((folder / name).read_bytes()).hexdigest()
            for name in ("config.json", "model.safetensors")
            if (folder / name).is_file()
        ]
    return {k: digest_json(v) for k, v in request.items()}


def condition_parts(out: Path, request: dict[str, str]) -> Path:
    """The folder of finished conditions for `request` (its parts in `request.json`); those of
    other requests are removed, with one line naming what changed."""
    folder = out.parent / f".{out.name}.partial-{digest_json(request)[:12]}"
    for stale in out.parent.glob(f".{out.name}.partial-*"):
        if stale != folder:
            saved = stale / "request.json"
            old = json.loads(saved.read_text()) if saved.is_file() else {}
            why = ", ".join(changed_parts(old, request)) or "the request"
            print(f"evaluate: removing {stale}: {why} changed since its episodes were rolled out",
                  file=sys.stderr)  # fmt: skip
            shutil.rmtree(stale, ignore_errors=True)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "request.json").write_text(json.dumps(request, indent=1))
    return folder


def save_condition(parts: Path, condition: str, rows: list[dict], timings: dict) -> None:
    """One finished condition's episode rows, timings in the metadata (temporary name, rename)."""
    table = pa.Table.from_pylist(rows).replace_schema_metadata({"timings": json.dumps(timings)})
    parts.mkdir(parents=True, exist_ok=True)
    tmp = parts / f".{condition}.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, parts / f"{condition}.parquet")


def load_condition(parts: Path, condition: str) -> tuple[list[dict], dict] | None:
    """(episode rows, timings) of a condition finished by an earlier run, or None."""
    path = parts / f"{condition}.parquet"
    if not path.is_file():
        return None
    table = pq.read_table(path)
    return table.to_pylist(), json.loads(table.schema.metadata[b"timings"])


class EnvSlots:
    """An evaluation's local env slots: worker processes started at the first condition and
    moved to each later condition's scene spec, instead of started anew per condition."""

    def __init__(self, workers: int, envs: int) -> None:
        self.workers, self.envs = workers, envs
        self.hosts: list[Any] | None = None

    def at(self, spec: SceneSpec) -> list[Any]:
        """The slots, serving `spec`."""
        if self.hosts is None:
            self.hosts = start_hosts(self.workers, self.envs, spec)
            return self.hosts
        for host in self.hosts:
            host.send("use", spec)
        for host in self.hosts:
            host.receive()
        return self.hosts

    def close(self) -> None:
        for host in self.hosts or []:
            host.close()
        self.hosts = None


def roll_condition(
    cfg: EvalConfig,
    condition: str,
    settings: RenderSettings,
    demos: DemoStore,
    actor: Actor,
    instructions: dict[str, str],
    slots: EnvSlots,
    policy_seed: int,
    remote: Any = None,
    progress: bool = True,
) -> tuple[list[Episode], list[tuple[Episode, np.ndarray]], dict[str, float]]:
    """Every rollout of one condition: envs on the local `slots` driven from here, or chunks of
    rollouts on the `RayRollouts` actors `remote`; the same episodes either way."""
    pool = "train" if condition == "id" else "eval"
    spec = SceneSpec(demos.suite, condition, pool, settings, episodes="rollout")
    starts = SUITES.get(demos.suite).start_states
    jobs, camera = jobs_for(demos.tasks, cfg, policy_seed, starts), demos.cameras[0]
    if remote is not None:
        return remote.run(spec, jobs, instructions, cfg.horizon, cfg.envs,
                          cfg.videos_per_condition, camera, progress)  # fmt: skip
    return run_rollouts(slots.at(spec), jobs, actor, instructions, cfg.horizon, condition,
                        cfg.videos_per_condition, camera, progress)  # fmt: skip


def evaluate(
    params: Params,
    encoder_name: str,
    seed: int,
    out: Path,
    demos_path: Path | None = None,
    policy: Path | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Roll out the policy of (`encoder_name`, `seed`) under every configured condition."""
    cfg = params.evaluate
    if (out / "summary.json").exists() and not overwrite:
        raise OutputExistsError(
            f"{out} already holds an evaluation; pass --overwrite to replace it"
        )
    for condition in cfg.conditions:
        build_condition(condition)  # an unknown name fails here, before any rollout runs
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    demos = DemoStore(demos_path or Path("data/demos") / cfg.suite)
    actor, check = build_actor(params, encoder_name, seed, demos, policy)
    settings = demo_settings(demos)
    if not getattr(getattr(actor, "encoder", None), "needs_segmentation", False):
        settings = replace(
            settings, segmentation=False
        )  # the policy never sees it: skip its render
    instructions = {t: demos.attrs["instructions"][t] for t in demos.tasks}
    parts = condition_parts(out, evaluation_request(params, encoder_name, seed, demos, policy))
    rows, timings = [], {}
    remote, slots = None, EnvSlots(cfg.workers, cfg.envs)
    try:
        for condition in cfg.conditions:
            finished = load_condition(parts, condition)
            if finished is not None:
                rows += finished[0]
                timings[condition] = finished[1]
                continue
            if cfg.backend == "ray" and remote is None:
                from pipeline.scale.ray_rollouts import RayRollouts

                remote = RayRollouts(params, encoder_name, seed, demos.path, policy)
            started = time.perf_counter()
            episodes, videos, times = roll_condition(
                cfg, condition, settings, demos, actor, instructions, slots, seed, remote, progress
            )
            timings[condition] = {**times, "total": time.perf_counter() - started,
                                  "steps": int(sum(e.steps for e in episodes))}  # fmt: skip
            rows += [asdict(e) for e in episodes]
            for episode, clip in videos:
                name = f"{condition}-{episode.task}-{episode.index}.mp4"
                write_video(parts / "videos" / name, clip)
            save_condition(parts, condition, [asdict(e) for e in episodes], timings[condition])
    finally:
        slots.close()
        if remote is not None:
            remote.close()
    out.mkdir(parents=True, exist_ok=True)
    for clip in sorted((parts / "videos").glob("*.mp4")):
        (out / "videos").mkdir(exist_ok=True)
        os.replace(clip, out / "videos" / clip.name)
    runner = getattr(actor, "runner", None)
    network = runner.bundle.model.policy_type if runner is not None else "baku"
    summary = write_evaluation(out, rows, row_label(encoder_name, network), seed, timings, check)
    shutil.rmtree(parts, ignore_errors=True)
    return summary
