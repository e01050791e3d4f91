"""The `Env` protocol every suite implements, and the render settings shared by all of them.

Shape legend: H, W image height and width; P proprio dim; S state dim; A action dim.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from pipeline.errors import InputError
from pipeline.registry import Registry


def require_known(
    what: str, names: Sequence[str], known: Sequence[str], shown: Sequence[str] | None = None
) -> None:
    """An error naming the `names` not in `known` (reported as the matching `shown` entries,
    e.g. as the user spelled them) and listing the valid ones."""
    shown = names if shown is None else shown
    unknown = [s for n, s in zip(names, shown, strict=True) if n not in known]
    if unknown:
        raise InputError(f"unknown {what}(s) {unknown}; valid: {', '.join(known)}")


Quality = Literal["light", "fast", "balanced", "default"]
QUALITIES: tuple[str, ...] = ("light", "fast", "balanced", "default")


@dataclass(frozen=True)
class RenderSettings:
    """What the cameras see: which cameras, at what size and render quality.

    Quality `fast` turns off shadows, anti-aliasing and reflections (about 10 ms a frame on a CPU),
    `balanced` keeps reflections (about 16 ms), `default` is the suite's own look (about 140 ms).
    `light` is `fast` drawn with decimated visual meshes and smaller textures (`mesh_lod`; same
    physics, about half of `fast`'s time in MetaWorld); LIBERO's `fast` is already `light`.
    """

    cameras: tuple[str, ...]
    height: int
    width: int
    quality: Quality = "fast"
    segmentation: bool = False

    def __post_init__(self) -> None:
        if not self.cameras:
            raise InputError("at least one camera is needed")
        if len(set(self.cameras)) != len(self.cameras):
            raise InputError(f"cameras repeat: {list(self.cameras)}")
        if self.height <= 0 or self.width <= 0:
            raise InputError(f"image size must be positive, got {self.height}x{self.width}")
        if self.quality not in QUALITIES:
            raise InputError(f"unknown render quality {self.quality!r}; allowed: {list(QUALITIES)}")


@dataclass(frozen=True)
class Step:
    """What one `Env.step` returns."""

    state: np.ndarray  # (S,) float64, the observation after the action
    reward: float
    success: bool


class Env(Protocol):
    """One task of a suite, rendered from fixed cameras; seeded per episode."""

    task: str
    instruction: str
    settings: RenderSettings
    entities: tuple[str, ...]  # names of segmentation ids 0..E-1 (0 is background)

    def reset(self, seed: int) -> np.ndarray:
        """Start the episode determined by `seed`; returns the state (S,). A suite with bundled
        start states (`Suite.start_states`) also takes `start=i`, the one to begin from."""
        ...

    def step(self, action: np.ndarray) -> Step:
        """Apply `action` (A,)."""
        ...

    def render(self) -> dict[str, np.ndarray]:
        """One upright uint8 frame (H, W, 3) per camera."""
        ...

    def segment(self) -> dict[str, np.ndarray]:
        """One uint8 entity-id map (H, W) per camera, aligned with `render`."""
        ...

    def proprio(self) -> np.ndarray:
        """The robot's own state (P,) float32."""
        ...

    def expert_action(self, state: np.ndarray) -> np.ndarray:
        """The official scripted expert's action (A,) for `state`."""
        ...

    def close(self) -> None:
        """Free the simulator and renderer."""
        ...


@dataclass(frozen=True)
class Suite:
    """A registered simulator suite: its tasks, cameras and env factory."""

    name: str
    tasks: Callable[[], tuple[str, ...]]
    cameras: tuple[str, ...]
    make: Callable[..., Env]
    horizon: int
    action_dim: int
    state_dim: int
    proprio_dim: int
    canonical_task: Callable[[str], str] = str
    """Maps accepted spellings of a task name to the one stored (e.g. drops a version suffix)."""
    experts: Callable[[], tuple[str, ...]] | None = None
    """The tasks with a scripted expert that renders demonstrations (None: every task)."""
    aliases: Callable[[str], str] | None = None
    """A short name shown beside each task by `manirep tasks` (None: none)."""
    packages: tuple[str, ...] = ()
    """The installed distributions the suite's scenes come from (recorded in each store)."""
    tabletop: Any = None
    """The suite's `Tabletop` (pipeline/envs/tabletop.py): where the visual conditions act."""
    fps: int = 0
    """Control steps per second: the rate demonstrations are recorded at (each demo store's
    `fps`, and an exported dataset's)."""
    start_states: Callable[[str], int] | None = None
    """The number of a task's bundled evaluation start states, each rolled out once per policy
    seed before any repeats, its index passed to `reset(seed, start=i)` (None: the seed alone
    sets the scene)."""

    def has_expert(self, task: str) -> bool:
        """Whether the render stage can make demonstrations of `task`."""
        return self.experts is None or task in self.experts()

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        """Pickled by name: another process looks the suite up in its own registry."""
        return _registered_suite, (self.name,)


def _registered_suite(name: str) -> Suite:
    """The suite registered as `name` (importing this module ran pipeline/envs/__init__.py, which
    registers every suite)."""
    return SUITES.get(name)


SUITES: Registry[Suite] = Registry("suite")
