"""Between a LeRobot robot's dictionaries and the policy's arrays.

A LeRobot robot reports `observation_features`: a float per joint value and an (H, W, 3) shape
per camera; its `action_features` name a float per commanded joint. The policy's proprio is the
robot's float observations in that order (what a LeRobot recording stores as
`observation.state`), and its action the commanded floats in theirs (the recording's `action`).
Shape legend: P proprio, A action, H x W x 3 frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.errors import InputError


@dataclass(frozen=True)
class RobotIO:
    """Which observation keys feed the policy and which action keys its output goes to."""

    state_keys: tuple[str, ...]
    camera_keys: tuple[str, ...]
    action_keys: tuple[str, ...]

    @classmethod
    def for_policy(
        cls, robot: Any, cameras: tuple[str, ...], proprio_dim: int, action_dim: int
    ) -> RobotIO:
        """Check the robot against what the policy was trained on; errors name both sides."""
        features = robot.observation_features
        state = tuple(k for k, v in features.items() if v is float)
        images = tuple(k for k, v in features.items() if isinstance(v, tuple))
        missing = [c for c in cameras if c not in images]
        if missing:
            raise InputError(f"the policy reads cameras {list(cameras)}; the robot has no "
                             f"{missing} (its cameras: {list(images)})")  # fmt: skip
        actions = tuple(robot.action_features)
        if len(state) != proprio_dim:
            raise InputError(f"the policy was trained on {proprio_dim} proprio values; the robot "
                             f"reports {len(state)}: {list(state)}")  # fmt: skip
        if len(actions) != action_dim:
            raise InputError(f"the policy outputs {action_dim} actions; the robot takes "
                             f"{len(actions)}: {list(actions)}")  # fmt: skip
        return cls(state, tuple(cameras), actions)

    def observation(self, obs: dict[str, Any]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Frames per camera (H, W, 3) uint8 and the (P,) proprio of one observation."""
        frames = {
            c: np.ascontiguousarray(np.asarray(obs[c], dtype=np.uint8)) for c in self.camera_keys
        }
        return frames, np.array([obs[k] for k in self.state_keys], dtype=np.float32)

    def action(self, values: np.ndarray) -> dict[str, float]:
        """The (A,) action as the robot's `send_action` takes it."""
        return {k: float(v) for k, v in zip(self.action_keys, values, strict=True)}

    def current_targets(self, proprio: np.ndarray) -> np.ndarray | None:
        """The joints' present positions in action order, where every action key is also a state
        key (position control, as the SO-100 follower); None otherwise."""
        index = {k: i for i, k in enumerate(self.state_keys)}
        if not all(k in index for k in self.action_keys):
            return None
        return proprio[[index[k] for k in self.action_keys]]
