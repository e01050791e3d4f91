"""Simulated suites: the `Env` protocol, the renderer, and the registered suites."""

from pipeline.envs import libero as _libero  # noqa: F401  (registers the suite)
from pipeline.envs import metaworld as _metaworld  # noqa: F401  (registers the suite)
from pipeline.envs import so100 as _so100  # noqa: F401  (registers the suite)
from pipeline.envs.base import SUITES, Env, RenderSettings, Suite

__all__ = ["SUITES", "Env", "RenderSettings", "Suite"]
