"""Environments stepping in worker processes (or in this process), under a visual condition.

Each env slot (an `EnvHost`) owns one env at a time (rebuilt when task or scene value changes);
a worker process serves several slots, across conditions (`use` moves a slot to another scene
spec, so an evaluation starts its processes once). A slot answers `reset`,
`step` (apply an action) and `expert` (apply its own scripted expert's action), and returns what
the policy side needs: one frame (and segmentation map) per camera, proprio, state, success. A
call may ask for no frames (`render=False`: a blind policy or the expert, on an env that is not
filmed), which leaves out the renders, the largest cost of a step.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.errors import InputError

if TYPE_CHECKING:
    from pipeline.envs.scenes import SceneSpec


@dataclass
class Observation:
    """What an env shows after a reset or a step."""

    frames: dict[str, np.ndarray]  # camera -> (H, W, 3) uint8; {} when not rendered
    seg: dict[str, np.ndarray] | None  # camera -> (H, W) uint8
    proprio: np.ndarray  # (P,)
    state: np.ndarray  # (S,)
    success: bool = False


class EnvHost:
    """Runs envs of one condition and pool; the same object serves in-process and in a worker."""

    def __init__(self, spec: SceneSpec) -> None:
        from pipeline.envs.scenes import ConditionScene, EnvCache

        self.spec = spec
        self.scenes = ConditionScene.of(spec)
        self.cache = EnvCache(self.scenes)
        self.env: Any = None
        self.state: np.ndarray | None = None

    def use(self, spec: SceneSpec) -> None:
        """Serve `spec` (another condition or pool) from now on; the next call is a `reset`."""
        from pipeline.envs.scenes import ConditionScene, EnvCache

        if spec == self.spec:
            return
        self.cache.close()
        self.spec, self.scenes = spec, ConditionScene.of(spec)
        self.cache, self.env, self.state = EnvCache(self.scenes), None, None

    def observe(self, success: bool = False, render: bool = True) -> Observation:
        """What the env shows now; without `render`, no frames and no segmentation."""
        if not render:
            return Observation({}, None, self.env.proprio(), self.state, success)
        seg = self.env.segment() if self.scenes.settings.segmentation else None
        return Observation(self.env.render(), seg, self.env.proprio(), self.state, success)

    def reset(
        self, task: str, seed: int, render: bool = True, start: int = -1
    ) -> tuple[Observation, str]:
        """Start `task`'s episode of `seed` (from bundled start state `start`, where >= 0)."""
        value = self.scenes.draw(task, seed)
        self.env = self.cache.get(task, value)
        self.state = self.env.reset(seed) if start < 0 else self.env.reset(seed, start=start)
        return self.observe(render=render), value

    def step(self, action: np.ndarray | None, render: bool = True) -> Observation:
        """Apply `action`, or the scripted expert's action when it is None."""
        if action is None:
            action = self.env.expert_action(self.state)
        step = self.env.step(action)
        self.state = step.state
        return self.observe(step.success, render)

    def close(self) -> None:
        self.cache.close()


def _serve(conn: Any, spec: SceneSpec, n_envs: int) -> None:
    hosts: list[EnvHost] = []
    try:
        hosts = [EnvHost(spec) for _ in range(n_envs)]
        while True:
            env, command, args = conn.recv()
            if command == "close":
                break
            conn.send(getattr(hosts[env], command)(*args))
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        for host in hosts:
            host.close()
        conn.close()


class Worker:
    """A process that owns `n_envs` `EnvHost`s and answers calls in the order they were sent."""

    def __init__(self, spec: SceneSpec, n_envs: int) -> None:
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_serve, args=(child, spec, n_envs), daemon=True)
        self.process.start()
        child.close()

    def close(self) -> None:
        try:
            self.conn.send((0, "close", ()))
        except (BrokenPipeError, OSError):
            pass
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()


class ProcessHost:
    """One env of a `Worker`; calls are split into send and receive so that workers run in
    parallel. Receives must follow the order of sends on the same worker (the rollout loop
    sends to every live env, then receives from each in the same order)."""

    def __init__(self, worker: Worker, env: int) -> None:
        self.worker, self.env = worker, env

    def send(self, command: str, *args: Any) -> None:
        self.worker.conn.send((self.env, command, args))

    def receive(self) -> Any:
        if not self.worker.conn.poll(600):
            raise TimeoutError("an env worker did not answer within 600 s")
        return self.worker.conn.recv()

    def close(self) -> None:
        if self.env == 0:
            self.worker.close()


class LocalHost:
    """An `EnvHost` in this process with the same send / receive interface."""

    def __init__(self, spec: SceneSpec) -> None:
        self.host = EnvHost(spec)
        self._answer: Any = None

    def send(self, command: str, *args: Any) -> None:
        self._answer = getattr(self.host, command)(*args)

    def receive(self) -> Any:
        return self._answer

    def close(self) -> None:
        self.host.close()


def start_hosts(n_workers: int, n_envs: int, spec: SceneSpec) -> list[Any]:
    """`n_envs` envs stepped in lockstep, spread over `n_workers` processes (0: this process)."""
    if n_workers < 0 or n_envs < 1:
        raise InputError(f"need workers >= 0 and envs >= 1, got workers={n_workers}, envs={n_envs}")
    if n_workers == 0:
        return [LocalHost(spec) for _ in range(n_envs)]
    n_workers = min(n_workers, n_envs)
    shares = [len(range(w, n_envs, n_workers)) for w in range(n_workers)]
    workers = [Worker(spec, share) for share in shares]
    # env i lives on worker i % n_workers, as its (i // n_workers)-th env
    return [ProcessHost(workers[i % n_workers], i // n_workers) for i in range(n_envs)]
