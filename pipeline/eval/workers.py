"""Environments stepping in worker processes (or in this process), under a visual condition.

A worker owns one env at a time (rebuilt when task or scene value changes), answers `reset`,
`step` (apply an action) and `expert` (apply its own scripted expert's action), and returns what
the policy side needs: one frame (and segmentation map) per camera, proprio, state, success.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.envs.base import RenderSettings


@dataclass
class Observation:
    """What an env shows after a reset or a step."""

    frames: dict[str, np.ndarray]  # camera -> (H, W, 3) uint8
    seg: dict[str, np.ndarray] | None  # camera -> (H, W) uint8
    proprio: np.ndarray  # (P,)
    state: np.ndarray  # (S,)
    success: bool = False


class EnvHost:
    """Runs envs of one condition and pool; the same object serves in-process and in a worker."""

    def __init__(self, condition: str, pool: str, settings: RenderSettings) -> None:
        from pipeline.demos.render import EnvCache
        from pipeline.envs.scenes import ConditionScene

        self.scenes = ConditionScene(condition, pool, settings)
        self.cache = EnvCache(self.scenes)
        self.env: Any = None
        self.state: np.ndarray | None = None

    def observe(self, success: bool = False) -> Observation:
        seg = self.env.segment() if self.scenes.settings.segmentation else None
        return Observation(self.env.render(), seg, self.env.proprio(), self.state, success)

    def reset(self, task: str, seed: int) -> tuple[Observation, str]:
        value = self.scenes.draw(task, seed)
        self.env = self.cache.get(task, value)
        self.state = self.env.reset(seed)
        return self.observe(), value

    def step(self, action: np.ndarray | None) -> Observation:
        """Apply `action`, or the scripted expert's action when it is None."""
        if action is None:
            action = self.env.expert_action(self.state)
        step = self.env.step(action)
        self.state = step.state
        return self.observe(step.success)

    def close(self) -> None:
        self.cache.close()


def _serve(conn: Any, condition: str, pool: str, settings: RenderSettings) -> None:
    host = EnvHost(condition, pool, settings)
    try:
        while True:
            command, args = conn.recv()
            if command == "close":
                break
            conn.send(getattr(host, command)(*args))
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        host.close()
        conn.close()


class ProcessHost:
    """An `EnvHost` in a worker process; calls are split into send and receive to run in parallel."""

    def __init__(self, condition: str, pool: str, settings: RenderSettings) -> None:
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_serve, args=(child, condition, pool, settings), daemon=True
        )
        self.process.start()
        child.close()

    def send(self, command: str, *args: Any) -> None:
        self.conn.send((command, args))

    def receive(self) -> Any:
        if not self.conn.poll(600):
            raise TimeoutError("an env worker did not answer within 600 s")
        return self.conn.recv()

    def close(self) -> None:
        try:
            self.conn.send(("close", ()))
        except (BrokenPipeError, OSError):
            pass
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()


class LocalHost:
    """An `EnvHost` in this process with the same send / receive interface."""

    def __init__(self, condition: str, pool: str, settings: RenderSettings) -> None:
        self.host = EnvHost(condition, pool, settings)
        self._answer: Any = None

    def send(self, command: str, *args: Any) -> None:
        self._answer = getattr(self.host, command)(*args)

    def receive(self) -> Any:
        return self._answer

    def close(self) -> None:
        self.host.close()


def start_hosts(n_workers: int, condition: str, pool: str, settings: RenderSettings) -> list[Any]:
    """`n_workers` worker processes, or one in-process host when `n_workers` is 0."""
    if n_workers < 0:
        raise ValueError(f"workers must be >= 0, got {n_workers}")
    if n_workers == 0:
        return [LocalHost(condition, pool, settings)]
    return [ProcessHost(condition, pool, settings) for _ in range(n_workers)]
