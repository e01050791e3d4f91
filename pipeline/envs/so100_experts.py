"""Scripted experts for the simulated SO-100 bench, on the privileged state.

Each expert walks through phases: a proportional step of the grip point towards the phase's
target (clipped to one action unit, `STEP_METRES` in the env), the jaw held open or shut, until
within `tol` metres and at least `hold` steps, or for at most `limit` steps. Targets are read
from the current state, so a cube that slips is followed.
  lift-cube      above the cube, down, shut, up
  cube-in-bowl   the same, then over the bowl, down into it, open, up
  cube-on-square the same, lowered onto the green square
Shape legend: S = 20 (see pipeline/envs/so100.py); 3 = world xyz; A = 4 (dx dy dz, jaw).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pipeline.envs.so100_tasks import CUBE_HALF, task_spec

GAIN = 60.0  # action per metre of error (one unit is 1 cm a step)
OPEN, SHUT = -1.0, 1.0
ABOVE = 0.07  # travel height of the grip point over the cube
GRASP_DEPTH = 0.004  # grip point height above the cube's centre when shutting
BOWL_DROP = 0.045  # grip point height when letting go in the bowl (cube bottom below its rim)

Target = Callable[[np.ndarray], np.ndarray]  # state (S,) -> grip target (3,)


@dataclass(frozen=True)
class Phase:
    """One leg of a plan."""

    name: str
    target: Target
    jaw: float
    tol: float = 0.008
    hold: int = 0
    limit: int = 80


def grip(state: np.ndarray) -> np.ndarray:
    return state[0:3]


def cube(state: np.ndarray) -> np.ndarray:
    return state[4:7]


def goal(state: np.ndarray) -> np.ndarray:
    return state[11:14]


def _over(point: Callable[[np.ndarray], np.ndarray], height: float) -> Target:
    return lambda s: np.array([*point(s)[:2], height])


def _at_cube(s: np.ndarray) -> np.ndarray:
    return np.array([*cube(s)[:2], cube(s)[2] + GRASP_DEPTH])


def _pick() -> list[Phase]:
    return [
        Phase("over cube", _over(cube, CUBE_HALF + ABOVE), OPEN, limit=60),
        Phase("down", _at_cube, OPEN, tol=0.005, limit=40),
        Phase("shut", _at_cube, SHUT, tol=1.0, hold=10, limit=10),
        Phase("lift", _over(cube, CUBE_HALF + ABOVE + 0.02), SHUT, limit=50),
    ]


def _place(height: float) -> list[Phase]:
    """Pick the cube, carry it over the goal, lower it to `height` (grip point), let go."""
    return [
        *_pick(),
        Phase("over goal", _over(goal, CUBE_HALF + ABOVE + 0.02), SHUT, limit=60),
        Phase("lower", _over(goal, height), SHUT, tol=0.006, limit=30),
        Phase("open", _over(goal, height), OPEN, tol=1.0, hold=8, limit=8),
        Phase("up", _over(goal, 0.12), OPEN, limit=40),
    ]


PLANS: dict[str, Callable[[], list[Phase]]] = {
    "lift-cube": _pick,
    "cube-in-bowl": lambda: _place(BOWL_DROP),
    "cube-on-square": lambda: _place(CUBE_HALF + GRASP_DEPTH + 0.003),
}


class PhaseExpert:
    """Runs a plan of phases; `reset` starts it over (the env calls it at each episode)."""

    def __init__(self, plan: Callable[[], list[Phase]]) -> None:
        self._plan = plan
        self.reset()

    def reset(self) -> None:
        self.phases = self._plan()
        self.index, self.steps = 0, 0

    def act(self, state: np.ndarray) -> np.ndarray:
        """(A,) the action for `state`; after the last phase the grip holds still."""
        while self.index < len(self.phases):
            phase = self.phases[self.index]
            error = phase.target(state) - grip(state)
            arrived = float(np.linalg.norm(error)) < phase.tol and self.steps >= phase.hold
            if not arrived and self.steps < phase.limit:
                self.steps += 1
                return np.array([*np.clip(GAIN * error, -1.0, 1.0), phase.jaw])
            self.index, self.steps = self.index + 1, 0
        return np.array([0.0, 0.0, 0.0, self.phases[-1].jaw])


def make_expert(task: str) -> PhaseExpert:
    """The scripted expert of `task`."""
    return PhaseExpert(PLANS[task_spec(task).name])
