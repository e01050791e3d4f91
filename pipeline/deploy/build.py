"""Putting a deployment together: the checkpoint, its frozen encoder, the robot, the clamp."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.config import Params
from pipeline.deploy.clamp import JointClamp
from pipeline.deploy.lerobot_runner import LeRobotRunner, is_lerobot_policy
from pipeline.deploy.loop import Deployment
from pipeline.deploy.robot_io import RobotIO
from pipeline.encoders.base import warm_up
from pipeline.encoders.identity import check_fingerprint, encoder_fingerprint
from pipeline.errors import InputError
from pipeline.policies.checkpoint import PolicyBundle, load_checkpoint
from pipeline.policies.fit import BLIND
from pipeline.policies.runner import PolicyRunner
from pipeline.zoo import build_encoder


def policy_cameras(bundle: PolicyBundle, cameras: tuple[str, ...]) -> tuple[str, ...]:
    """The cameras the policy reads, in token order: as trained, or `cameras` when given."""
    trained = tuple(bundle.meta.get("cameras") or ())
    views = bundle.model.cfg.views if bundle.model.cfg.kind != BLIND else 0
    chosen = cameras or trained
    if views and len(chosen) != views:
        trained_on = f"trained on {list(trained)}" if trained else "its checkpoint names none"
        raise InputError(f"the policy reads {views} camera(s) ({trained_on}); got "
                         f"{list(chosen)}: name them with --camera-key")  # fmt: skip
    return chosen if views else ()


def joint_clamp(bundle: PolicyBundle, limits_from: Path | None, margin: float,
                max_step: float) -> JointClamp:  # fmt: skip
    """From a demo store's actions (widened by `margin`), else from the checkpoint's normaliser."""
    if limits_from is None:
        norm = bundle.action_norm
        return JointClamp.from_normalizer(norm.mean, norm.std, max_step)
    return store_clamp(limits_from, len(bundle.action_norm.mean), margin, max_step)


def store_clamp(limits_from: Path, action_dim: int, margin: float, max_step: float) -> JointClamp:
    """Limits of a demo store's actions, widened by `margin`."""
    from pipeline.demos.reader import DemoStore

    actions = DemoStore(limits_from).array("action")[:]
    if actions.shape[1] != action_dim:
        raise InputError(f"{limits_from} holds {actions.shape[1]}-D actions; the policy outputs "
                         f"{action_dim}")  # fmt: skip
    return JointClamp.from_actions(actions, margin, max_step)


def build_deployment(
    params: Params,
    encoder_name: str,
    policy: Path,
    robot: Any,
    cameras: tuple[str, ...] = (),
    limits_from: Path | None = None,
    margin: float = 0.1,
    max_step: float = 0.0,
) -> Deployment:
    """A `Deployment` of the checkpoint `policy` on `robot` (connected). The encoder is built from
    `params` by name as in the encode stage, and must be the one the policy was trained on. A
    LeRobot `pretrained_model` folder of the plugin's policy runs through `LeRobotRunner`."""
    if is_lerobot_policy(policy):
        return lerobot_deployment(params, encoder_name, policy, robot, cameras, limits_from,
                                  margin, max_step)  # fmt: skip
    bundle = load_checkpoint(policy)
    encoder = None
    if encoder_name != BLIND:
        family, options = params.encoder_options(encoder_name)
        encoder = build_encoder(family, options)
        bundle.check_features({"name": encoder.name, "kind": encoder.kind,
                               "token_shape": list(encoder.token_shape),
                               "weights_sha256": encoder.weights_sha256,
                               "fingerprint": encoder_fingerprint(encoder)})  # fmt: skip
        warm_up(encoder)
    elif bundle.model.cfg.kind != BLIND:
        raise InputError(
            f"{policy} was trained on {bundle.encoder.get('name')} features, not blind"
        )
    cfg = bundle.model.cfg
    io = RobotIO.for_policy(robot, policy_cameras(bundle, cameras), cfg.proprio_dim, cfg.action_dim)
    clamp = joint_clamp(bundle, limits_from, margin, max_step)
    return Deployment(robot, PolicyRunner(bundle, aggregate=True), encoder, io, clamp)


def lerobot_deployment(
    params: Params,
    encoder_name: str,
    policy: Path,
    robot: Any,
    cameras: tuple[str, ...],
    limits_from: Path | None,
    margin: float,
    max_step: float,
) -> Deployment:
    """A `Deployment` of a policy trained by `lerobot-train --policy.type=manirep_act`: its token
    columns name the cameras, and the encoder must give tokens of their shape."""
    if encoder_name == BLIND:
        raise InputError(f"{policy} reads feature tokens: name the encoder they came from")
    runner = LeRobotRunner(policy)
    family, options = params.encoder_options(encoder_name)
    encoder = build_encoder(family, options)
    runner.check_tokens(encoder.name, encoder.token_shape)
    check_fingerprint(runner.encoder_fingerprint, encoder, str(policy))
    warm_up(encoder)
    chosen = cameras or runner.cameras
    if len(chosen) != len(runner.cameras):
        raise InputError(f"the policy reads {len(runner.cameras)} camera(s) "
                         f"({list(runner.cameras)}); got {list(chosen)}")  # fmt: skip
    io = RobotIO.for_policy(robot, chosen, runner.proprio_dim, runner.action_dim)
    if limits_from is None:
        clamp = JointClamp.from_normalizer(*runner.action_stats(), max_step)
    else:
        clamp = store_clamp(limits_from, runner.action_dim, margin, max_step)
    return Deployment(robot, runner, encoder, io, clamp)


def make_robot(kind: str, port: str, cameras: dict[str, str], size: tuple[int, int], fps: int,
               robot_id: str) -> Any:  # fmt: skip
    """A LeRobot robot of type `kind` (e.g. so100_follower) with OpenCV cameras name -> index or
    path, not yet connected."""
    from lerobot.cameras.opencv import OpenCVCameraConfig
    from lerobot.robots.config import RobotConfig
    from lerobot.robots.utils import make_robot_from_config

    known = robot_types()
    if kind not in known:
        raise InputError(f"unknown robot type {kind!r}; LeRobot knows {known}")
    configs = {
        name: OpenCVCameraConfig(
            index_or_path=int(src) if src.isdigit() else Path(src),
            width=size[1],
            height=size[0],
            fps=fps,
        )  # fmt: skip
        for name, src in cameras.items()
    }
    config = RobotConfig.get_choice_class(kind)(port=port, cameras=configs, id=robot_id)
    return make_robot_from_config(config)


def robot_types() -> list[str]:
    """Every robot type LeRobot registers (its robot packages imported; those whose optional
    dependencies are missing are left out)."""
    import importlib
    import pkgutil

    import lerobot.robots
    from lerobot.robots.config import RobotConfig

    for module in pkgutil.iter_modules(lerobot.robots.__path__):
        if module.ispkg:
            try:
                importlib.import_module(f"lerobot.robots.{module.name}")
            except ImportError:
                continue
    return sorted(t for t in RobotConfig.get_known_choices() if t != "manirep_replay")
