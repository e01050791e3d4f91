"""What drives the envs in a rollout: the scripted expert, or a trained policy behind the frozen
encoder its features came from, checked against the stored features before it is trusted.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.config import Params
from pipeline.demos.reader import DemoStore
from pipeline.encoders.base import FrozenEncoder
from pipeline.encoders.identity import encoder_fingerprint
from pipeline.envs.base import RenderSettings
from pipeline.envs.scenes import SceneSpec
from pipeline.errors import RunFailed
from pipeline.eval.rollout import Actor, ExpertActor, PolicyActor
from pipeline.eval.workers import EnvHost
from pipeline.features.reader import FeatureStore
from pipeline.policies.checkpoint import load_checkpoint
from pipeline.policies.fit import BLIND, policy_dir
from pipeline.policies.runner import PolicyRunner
from pipeline.zoo import build_encoder

EXPERT = "expert"


def demo_settings(demos: DemoStore) -> RenderSettings:
    """The cameras, size and quality the demonstrations were rendered with."""
    r = demos.request
    return RenderSettings(tuple(r["cameras"]), *r["resolution"], r["quality"], r["segmentation"])


def _stored_frames_check(
    encoder: FrozenEncoder, demos: DemoStore, features: FeatureStore, frames: int
) -> float:
    """The largest |online - stored| feature difference over demonstration 0's first `frames`
    stored frames (for recorded stores, whose episodes cannot be replayed from a seed)."""
    start = int(demos.episodes["start"][0])
    stop = start + min(frames, int(demos.episodes["length"][0]))
    worst = 0.0
    for camera in demos.cameras:
        encoder.reset(1)  # one stream per camera, as the encode stage runs them
        images = demos.array(f"frames/{camera}")[start:stop]
        segs = demos.array(f"seg/{camera}")[start:stop] if encoder.needs_segmentation else None
        for t in range(stop - start):
            seg = segs[t][None] if segs is not None else None
            online = encoder.encode(images[t][None], seg).astype(np.float16).astype(np.float32)
            stored = features.tokens(camera)[start + t].astype(np.float32)
            worst = max(worst, float(np.abs(online[0] - stored).max()))
    return worst


def check_online_features(
    encoder: FrozenEncoder, demos: DemoStore, features: FeatureStore, frames: int
) -> float:
    """Replay demonstration 0's seed under its condition; the largest |online - stored| feature
    difference over its first `frames` frames (stored features are float16). A recorded store
    (no seeds) is checked on its stored frames instead."""
    if frames == 0:
        return 0.0
    if int(demos.episodes["seed"][0]) < 0:  # a recorded store: no seed to replay
        return _stored_frames_check(encoder, demos, features, frames)
    r = demos.request
    spec = SceneSpec(demos.suite, r["condition"], r["pool"], demo_settings(demos), episodes="demo")
    host = EnvHost(spec)
    try:
        obs, _ = host.reset(str(demos.episodes["task"][0]), int(demos.episodes["seed"][0]))
        encoder.reset(1)
        worst, start = 0.0, int(demos.episodes["start"][0])
        for t in range(min(frames, int(demos.episodes["length"][0]))):
            for camera in demos.cameras:
                seg = obs.seg[camera][None] if encoder.needs_segmentation else None
                online = encoder.encode(obs.frames[camera][None], seg).astype(np.float16)
                stored = features.tokens(camera)[start + t]
                worst = max(
                    worst,
                    float(np.abs(online[0].astype(np.float32) - stored.astype(np.float32)).max()),
                )
            obs = host.step(None)  # the demonstration was the expert's
        return worst
    finally:
        host.close()


def build_actor(
    params: Params,
    encoder_name: str,
    seed: int,
    demos: DemoStore,
    policy: Path | None,
    check: bool = True,
) -> tuple[Actor, dict]:
    """The actor of `encoder_name` (a trained policy, `blind`, or `expert`) and, with `check`,
    the result of checking its online features against the stored ones."""
    if encoder_name == EXPERT:
        return ExpertActor(), {}
    suite = params.evaluate.suite
    # an unknown encoder name fails here, listing the known ones, before any checkpoint is read
    family, options = params.encoder_options(encoder_name) if encoder_name != BLIND else ("", None)
    folder = policy or policy_dir(suite, encoder_name, seed, params.train.policy) / "policy"
    bundle = load_checkpoint(folder)
    runner = PolicyRunner(bundle, aggregate=params.evaluate.aggregate)
    if encoder_name == BLIND:
        return PolicyActor(runner, None, demos.cameras), {}
    encoder = build_encoder(family, options)
    attrs = {"name": encoder.name, "kind": encoder.kind, "token_shape": list(encoder.token_shape),
             "weights_sha256": encoder.weights_sha256,
             "fingerprint": encoder_fingerprint(encoder)}  # fmt: skip
    bundle.check_features(attrs)
    features = (
        FeatureStore(Path("data/features") / suite / f"{encoder_name}.zarr")
        if policy is None
        else None
    )
    if not check:
        return PolicyActor(runner, encoder, demos.cameras), {}
    check_result = {}
    if features is not None:
        worst = check_online_features(encoder, demos, features, params.evaluate.check_frames)
        if worst > 5e-2:
            raise RunFailed(f"online features differ from the stored ones by {worst:.3g}: the "
                            "rollout encoder does not see what the encode stage saw")  # fmt: skip
        check_result = {"online_vs_stored_max_abs": worst}
    return PolicyActor(runner, encoder, demos.cameras), check_result
