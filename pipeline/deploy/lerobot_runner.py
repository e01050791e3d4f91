"""A policy trained by `lerobot-train --policy.type=manirep_act` (the LeRobot plugin), run on the
deploy loop in place of our `PolicyRunner`: LeRobot's own saved pre- and post-processors
(normalisation with the dataset's statistics) around its `select_action`.

Its inputs are the frozen encoder's tokens as `observation.features.<camera>` columns, the robot
state as `observation.state` and the instruction as the task string, as in the exported dataset.
Shape legend: V views, N tokens, D dim, P state, A action.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.errors import InputError

PLUGIN_TYPE = "manirep_act"
FEATURE_PREFIX = "observation.features."


def is_lerobot_policy(folder: Path) -> bool:
    """Whether `folder` is a LeRobot `pretrained_model` folder (a `config.json` with a `type`)."""
    config = folder / "config.json"
    return config.is_file() and "type" in json.loads(config.read_text())


class LeRobotRunner:
    """The plugin's policy with its saved processors; `act` takes what `PolicyRunner.act` takes."""

    reads_tokens_only_when_due = False  # LeRobot's select_action keeps its own chunk queue
    instructions = None  # any task string: the policy embeds it

    def __init__(self, folder: Path) -> None:
        kind = json.loads((folder / "config.json").read_text())["type"]
        if kind != PLUGIN_TYPE:
            raise InputError(f"{folder} holds a LeRobot {kind!r} policy; deploy runs "
                             f"{PLUGIN_TYPE!r} ones (over frozen features) or ours")  # fmt: skip
        try:
            from lerobot_policy_manirep.modeling_manirep_act import ManirepActPolicy
        except ImportError:
            raise InputError("this policy needs the LeRobot plugin: "
                             "pip install -e plugins/lerobot_policy_manirep") from None  # fmt: skip
        from lerobot.policies.factory import make_pre_post_processors

        self.policy = ManirepActPolicy.from_pretrained(folder).eval()
        self.pre, self.post = make_pre_post_processors(
            self.policy.config, pretrained_path=str(folder)
        )
        config = self.policy.config
        self.feature_keys = list(config.token_features)
        self.cameras = tuple(k.removeprefix(FEATURE_PREFIX) for k in self.feature_keys)
        self.token_shape = tuple(config.token_features[self.feature_keys[0]].shape)  # (N, D)
        self.proprio_dim = int(config.robot_state_feature.shape[0])
        encode = [s for s in self.pre.steps if hasattr(s, "fingerprint")]
        self.encoder_fingerprint = encode[0].fingerprint if encode else ""
        """The fingerprint of the encoder the policy's tokens came from ('' when not saved)."""
        self.action_dim = int(config.action_feature.shape[0])

    def action_stats(self) -> tuple[np.ndarray, np.ndarray]:
        """(A,) mean and std of the training actions, from the saved post-processor."""
        for step in self.post.steps:
            stats = getattr(step, "stats", None) or {}
            if "action" in stats and {"mean", "std"} <= set(stats["action"]):
                return tuple(np.asarray(stats["action"][s], np.float32) for s in ("mean", "std"))
        raise InputError("the policy's post-processor holds no action mean and std: "
                         "give the joint limits with --limits-from STORE")  # fmt: skip

    def check_tokens(self, name: str, token_shape: tuple[int, ...]) -> None:
        """Refuse an encoder whose tokens are not the shape the policy was trained on."""
        if tuple(token_shape) != self.token_shape:
            raise InputError(f"the policy was trained on tokens of shape {list(self.token_shape)}; "
                             f"{name} gives {list(token_shape)}")  # fmt: skip

    def reset(self, n_envs: int) -> None:
        if n_envs != 1:
            raise InputError(f"a LeRobot policy drives one robot, got {n_envs}")
        self.policy.reset()

    def due(self, envs: list[int] | None = None) -> np.ndarray:
        return np.ones(1, bool)

    @torch.no_grad()
    def act(self, tokens: np.ndarray, proprio: np.ndarray, instructions: list[str]) -> np.ndarray:
        """(1, V, N, D) tokens, (1, P) proprio -> (1, A) action in the robot's units."""
        batch: dict[str, Any] = {
            key: torch.from_numpy(np.ascontiguousarray(tokens[:, v])).float()
            for v, key in enumerate(self.feature_keys)
        }
        batch["observation.state"] = torch.from_numpy(np.asarray(proprio, np.float32))
        batch["task"] = list(instructions)
        action = self.post(self.policy.select_action(self.pre(batch)))
        return action.detach().cpu().numpy().reshape(1, self.action_dim)
