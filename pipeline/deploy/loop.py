"""The deploy loop: capture, encode, act, clamp, send, at the control rate, timed part by part.

The encoder is the same frozen encoder object the encode stage ran (built from the same params),
and the policy runs through the same `PolicyRunner` as the evaluate stage (history, chunk queue,
temporal aggregation), so what the arm gets is what a rollout would have done; a policy trained
by `lerobot-train` with our plugin runs through its own processors (`LeRobotRunner`).
Shape legend: V views, N tokens, D dim, P proprio, A action.
"""

from __future__ import annotations

import csv
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.deploy.clamp import JointClamp
from pipeline.deploy.lerobot_runner import LeRobotRunner
from pipeline.deploy.robot_io import RobotIO
from pipeline.encoders.base import FrozenEncoder
from pipeline.errors import InputError, RunFailed
from pipeline.policies.runner import PolicyRunner

PARTS = ("capture", "encode", "policy", "send")


@dataclass
class DeployReport:
    """Per-step timings (seconds) of each part, and what the clamp changed."""

    fps: float
    dry_run: bool
    timings: dict[str, list[float]] = field(default_factory=lambda: {p: [] for p in PARTS})
    clamped: int = 0
    actions: list[np.ndarray] = field(default_factory=list)  # (A,) as sent (or as dry run would)

    @property
    def steps(self) -> int:
        return len(self.actions)

    def summary(self) -> dict[str, Any]:
        """Median and 95th percentile per part and in all, in ms, against the step budget."""
        total = np.sum([self.timings[p] for p in PARTS], axis=0) * 1e3
        out: dict[str, Any] = {"steps": self.steps, "fps": self.fps, "budget_ms": 1e3 / self.fps,
                               "dry_run": self.dry_run, "clamped_steps": self.clamped}  # fmt: skip
        for name, ms in [(p, np.asarray(self.timings[p]) * 1e3) for p in PARTS] + [
            ("total", total)
        ]:
            out[f"{name}_ms"] = {"median": round(float(np.median(ms)), 3),
                                 "p95": round(float(np.percentile(ms, 95)), 3)}  # fmt: skip
        out["over_budget_fraction"] = round(float(np.mean(total > out["budget_ms"])), 4)
        return out


@dataclass
class Deployment:
    """A trained policy, its frozen encoder (None: blind) and the robot it drives."""

    robot: Any  # a LeRobot `Robot`, connected
    runner: PolicyRunner | LeRobotRunner
    encoder: FrozenEncoder | None
    io: RobotIO
    clamp: JointClamp

    def __post_init__(self) -> None:
        if not self.robot.is_connected:
            raise InputError(f"the robot {self.robot} is not connected: nothing was sent")
        if self.encoder is not None and self.encoder.needs_segmentation:
            raise InputError(f"{self.encoder.name} needs ground-truth masks, which a camera does "
                             "not give: deploy a policy on another encoder")  # fmt: skip

    def tokens(self, frames: dict[str, np.ndarray]) -> np.ndarray | None:
        """(1, V, N, D) tokens of one observation, one encoder call per camera; zeros, without
        encoding, at a step where the policy reads none (open-loop ACT between its plans, over an
        encoder that keeps no state across frames)."""
        if self.encoder is None:
            return None
        if (self.runner.reads_tokens_only_when_due and not self.runner.due([0])[0]
                and not getattr(self.encoder, "stateful", False)):  # fmt: skip
            return np.zeros((1, len(self.io.camera_keys), *self.encoder.token_shape), np.float32)
        views = [self.encoder.encode(frames[c][None], None, [v])  # a stream per camera
                 for v, c in enumerate(self.io.camera_keys)]  # fmt: skip
        return np.stack(views, axis=1)

    def run(self, instruction: str, steps: int, fps: float, dry_run: bool,
            log: Path | None = None, pace: bool = True) -> DeployReport:  # fmt: skip
        """`steps` control steps at `fps` (held with sleeps unless not `pace`); with `dry_run`,
        nothing is sent to the robot."""
        known = self.runner.instructions  # None: the policy embeds any instruction
        if known is not None and instruction not in known:
            raise InputError(f"the policy was not trained on {instruction!r}; it knows {known}")
        if fps <= 0 or steps <= 0:
            raise InputError(f"fps and steps must be positive, got fps={fps}, steps={steps}")
        report = DeployReport(fps, dry_run)
        self.runner.reset(1)
        if self.encoder is not None:
            self.encoder.reset(len(self.io.camera_keys))
        rows = []
        for step in range(steps):
            tick = time.perf_counter()
            try:
                frames, proprio = self.io.observation(self.robot.get_observation())
                t1 = time.perf_counter()
                tokens = self.tokens(frames)
                t2 = time.perf_counter()
                action = self.runner.act(tokens, proprio[None], [instruction])[0]
                t3 = time.perf_counter()
                target, hit = self.clamp.apply(action, self.io.current_targets(proprio))
                if not dry_run:
                    self.robot.send_action(self.io.action(target))
            except ConnectionError as error:
                raise RunFailed(f"step {step}: the robot stopped answering ({error}); "
                                f"{report.steps} steps were sent") from error  # fmt: skip
            t4 = time.perf_counter()
            seconds = (t1 - tick, t2 - t1, t3 - t2, t4 - t3)
            for part, spent in zip(PARTS, seconds, strict=True):
                report.timings[part].append(spent)
            report.clamped += hit
            report.actions.append(target)
            rows.append([step, *(round(t * 1e3, 3) for t in seconds), int(hit),
                         *np.round(target, 5).tolist()])  # fmt: skip
            if pace:
                time.sleep(max(0.0, tick + 1.0 / fps - time.perf_counter()))
        if log is not None:
            write_log(log, rows, self.io.action_keys)
        return report


def write_log(path: Path, rows: list[list[Any]], action_keys: tuple[str, ...]) -> None:
    """One CSV row per step: the parts' latencies in ms, whether the clamp acted, the target."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["step", *(f"{p}_ms" for p in PARTS), "clamped", *action_keys])
        writer.writerows(rows)
