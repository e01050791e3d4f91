"""Joining a Ray cluster: the address from params, else `RAY_ADDRESS`, else a local one.

Ray is an optional extra (`pip install -e ".[ray]"`), imported only here and only when a stage's
`backend: ray` asks for it. A local cluster is started with as many CPUs as the stage has
machine's cores; a stage's actors must all start within `START_TIMEOUT_S`, else it stops with
what the cluster has and what was asked.
"""

from __future__ import annotations

import os
import socket
from typing import Any

from pipeline.errors import BackendError, InputError

BACKENDS = ("local", "ray")


def import_ray() -> Any:
    """The `ray` module, or a clear error saying how to install it."""
    try:
        import ray
    except ImportError:
        raise BackendError(
            "backend 'ray' needs Ray: pip install -e \".[ray]\" (or set backend: local)"
        ) from None
    return ray


START_TIMEOUT_S = 300.0
PROBE_TIMEOUT_S = 5.0


def check_reachable(address: str) -> None:
    """A `host:port` (or `ray://host:port`) that does not accept a connection is an error at
    once, rather than Ray's minutes of retries; `auto` and other forms are left to Ray."""
    target = address.removeprefix("ray://")
    host, _, port = target.rpartition(":")
    if not host or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=PROBE_TIMEOUT_S).close()
    except OSError as error:
        raise BackendError(
            f"no Ray cluster answers at {address!r} ({error}); start one with `ray start --head` "
            "on that machine, fix encode.ray_address / evaluate.ray_address or RAY_ADDRESS, or "
            "leave them empty for a local cluster"
        ) from None


def connect(address: str) -> Any:
    """Initialise Ray once per process; returns the module. `address` '' means `RAY_ADDRESS`
    or, when that is unset too, a new local cluster over this machine's cores."""
    os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")  # CPU actors keep the env
    ray = import_ray()
    if ray.is_initialized():
        return ray
    address = address or os.environ.get("RAY_ADDRESS", "")
    if address:
        check_reachable(address)
    runtime_env = {"env_vars": {k: os.environ[k] for k in _FORWARDED if k in os.environ}}
    try:
        if address:
            ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
        else:
            ray.init(num_cpus=os.cpu_count(), include_dashboard=False,
                     runtime_env=runtime_env, log_to_driver=False)  # fmt: skip
    except (ConnectionError, TimeoutError, RuntimeError, ValueError) as error:
        where = address or "a new local cluster"
        raise BackendError(
            f"could not join Ray at {where!r}: {error}. Start one with `ray start --head` and "
            "pass its address (evaluate.ray_address / encode.ray_address or RAY_ADDRESS), or "
            "leave the address empty for a local cluster"
        ) from None
    return ray


_FORWARDED = ("HF_HUB_OFFLINE", "MUJOCO_GL", "PYOPENGL_PLATFORM", "HF_HOME", "TORCH_HOME")
"""Environment the workers need to load weights and render as the driver does."""


def check_backend(backend: str) -> None:
    """An unknown backend name is an error listing the known ones."""
    if backend not in BACKENDS:
        raise InputError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")


def worker_failed(stage: str, error: Exception) -> BackendError:
    """The error a stage raises when a Ray worker failed past its retry."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    cause = lines[-1] if lines else type(error).__name__  # the worker's own exception comes last
    return BackendError(
        f"{stage}: a Ray worker failed after its retry ({type(error).__name__}: {cause}); what "
        "was finished is kept and a rerun goes on from it"
    )


def start_actors(ray: Any, actor_class: type, count: int, *args: Any) -> list[Any]:
    """`count` Ray actors of `actor_class(*args)`, one CPU (or one GPU where the cluster has
    them) each, restarted once if their process dies; waits until all are up."""
    resources = ray.cluster_resources()
    gpus = 1 if resources.get("GPU", 0) >= 1 else 0
    have = resources.get("GPU" if gpus else "CPU", 0)
    if count > have:
        unit = "GPUs" if gpus else "CPUs"
        raise BackendError(f"{count} Ray workers asked for, but the cluster has {have:g} {unit}; "
                           f"lower `workers` to at most {int(have)} or add nodes")  # fmt: skip
    remote = ray.remote(num_cpus=1, num_gpus=gpus, max_restarts=1, max_task_retries=1)(actor_class)
    actors = [remote.remote(*args) for _ in range(count)]
    ready, _ = ray.wait([a.__ray_ready__.remote() for a in actors], num_returns=count,
                        timeout=START_TIMEOUT_S)  # fmt: skip
    if len(ready) < count:
        for actor in actors:
            ray.kill(actor)
        raise BackendError(f"only {len(ready)} of {count} Ray workers started within "
                           f"{START_TIMEOUT_S:g} s; the cluster has {resources}")  # fmt: skip
    try:
        ray.get(ready)
    except ray.exceptions.RayError as error:
        raise worker_failed("starting workers", error) from None
    return actors
