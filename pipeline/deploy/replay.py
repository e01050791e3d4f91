"""A LeRobot robot and cameras that replay one recorded episode of a demo store.

`ReplayRobot` implements LeRobot's `Robot` interface and `ReplayCamera` its `Camera` interface:
each `get_observation` serves the episode's next recorded step (the proprio as joint values, a
frame per camera), and every `send_action` is kept in `sent`, not executed.
`manirep deploy --replay STORE` runs a policy against it: the whole deploy loop (capture, encode,
policy, clamp, send) with no arm attached; the tests and the deploy benchmark use it so. LeRobot's
own tools take it as `--robot.type=manirep_replay --robot.store=STORE` (the plugin registers it).
Shape legend: T steps, P proprio, A action, H x W x 3 frames.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.cameras.camera import Camera
from lerobot.cameras.configs import CameraConfig
from lerobot.robots.config import RobotConfig
from lerobot.robots.robot import Robot
from lerobot.utils.errors import DeviceNotConnectedError

from pipeline.demos.reader import DemoStore
from pipeline.errors import InputError


@CameraConfig.register_subclass("manirep_replay")
@dataclass
class ReplayCameraConfig(CameraConfig):
    """One camera's recorded frames: (T, H, W, 3) uint8."""

    frames: Any = None


class ReplayCamera(Camera):
    """Serves its recorded frames in order; `advance()` moves to the next step."""

    def __init__(self, config: ReplayCameraConfig) -> None:
        super().__init__(config)
        self.frames, self.step, self._connected = config.frames, 0, False

    @property
    def is_connected(self) -> bool:
        return self._connected

    @staticmethod
    def find_cameras() -> list[dict[str, Any]]:
        return []

    def connect(self, warmup: bool = True) -> None:
        self._connected = True

    def read(self) -> np.ndarray:
        if not self._connected:
            raise DeviceNotConnectedError("the replay camera is not connected")
        return self.frames[min(self.step, len(self.frames) - 1)]

    def async_read(self, timeout_ms: float = 0) -> np.ndarray:
        return self.read()

    def read_latest(self, max_age_ms: int = 500) -> np.ndarray:
        return self.read()

    def advance(self) -> None:
        self.step += 1

    def disconnect(self) -> None:
        self._connected = False


@RobotConfig.register_subclass("manirep_replay")
@dataclass(kw_only=True)
class ReplayRobotConfig(RobotConfig):
    """Which demo store and episode to replay."""

    store: str = ""
    episode: int = 0
    sent_log: str = ""
    """A JSON-lines file that gets one line per action sent (with the index of the recorded step
    last observed), for runs in another process such as `lerobot-rollout`; "" writes none."""
    calibration_dir: Path | None = field(
        default_factory=lambda: Path(tempfile.gettempdir()) / "manirep-replay-calibration"
    )


class ReplayRobot(Robot):
    """Episode `episode` of `store` as a LeRobot robot; `sent` holds every action it was sent."""

    config_class = ReplayRobotConfig
    name = "manirep_replay"

    def __init__(self, config: ReplayRobotConfig) -> None:
        super().__init__(config)
        self.config = config
        store = DemoStore(config.store)
        if not 0 <= config.episode < store.n_episodes:
            raise InputError(f"episode {config.episode} outside 0..{store.n_episodes - 1} of "
                             f"{config.store}")  # fmt: skip
        start = int(store.episodes["start"][config.episode])
        stop = start + int(store.episodes["length"][config.episode])
        self.proprio = store.array("proprio")[start:stop]  # (T, P)
        self.actions = store.array("action")[start:stop]  # (T, A)
        self.instruction = str(store.episodes["instruction"][config.episode])
        self.cameras = {
            c: ReplayCamera(
                ReplayCameraConfig(
                    frames=store.array(f"frames/{c}")[start:stop], fps=30, width=0, height=0
                )
            )  # fmt: skip
            for c in store.cameras
        }
        same = self.proprio.shape[1] == self.actions.shape[1]
        self.state_keys = [f"joint_{i}.pos" if same else f"state_{i}"
                           for i in range(self.proprio.shape[1])]  # fmt: skip
        self.action_keys = [f"joint_{i}.pos" if same else f"action_{i}"
                            for i in range(self.actions.shape[1])]  # fmt: skip
        self.step, self.sent, self._connected = 0, [], False

    @property
    def observation_features(self) -> dict[str, Any]:
        images = {c: tuple(cam.frames.shape[1:]) for c, cam in self.cameras.items()}
        return {**dict.fromkeys(self.state_keys, float), **images}

    @property
    def action_features(self) -> dict[str, Any]:
        return dict.fromkeys(self.action_keys, float)

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self, calibrate: bool = True) -> None:
        for cam in self.cameras.values():
            cam.connect()
        self._connected = True

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        return None

    def configure(self) -> None:
        return None

    def get_observation(self) -> dict[str, Any]:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        row = self.proprio[min(self.step, len(self.proprio) - 1)]
        obs: dict[str, Any] = {k: float(v) for k, v in zip(self.state_keys, row, strict=True)}
        obs.update({c: cam.read_latest() for c, cam in self.cameras.items()})
        self.step += 1  # the next observation is the next recorded step, sent or not
        for cam in self.cameras.values():
            cam.advance()
        return obs

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        self.sent.append(np.array([action[k] for k in self.action_keys], np.float32))
        if self.config.sent_log:
            line = {"observed": self.step - 1, "action": self.sent[-1].tolist()}
            with open(self.config.sent_log, "a") as log:
                log.write(json.dumps(line) + "\n")
        return action

    def disconnect(self) -> None:
        for cam in self.cameras.values():
            cam.disconnect()
        self._connected = False
