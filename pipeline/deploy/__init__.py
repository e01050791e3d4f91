"""Running a trained policy on a LeRobot robot: the same frozen encoder, at the control rate."""

from typing import Any


def __getattr__(name: str) -> Any:
    """`ReplayRobot` on first use: LeRobot finds a robot class in its config's parent package
    (`make_device_from_device_class`), and importing it loads LeRobot."""
    if name == "ReplayRobot":
        from pipeline.deploy.replay import ReplayRobot

        return ReplayRobot
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
