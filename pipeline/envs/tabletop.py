"""Where a suite's visual conditions act: its table top, floor, lights frame and task layout.

Each suite describes its scene once as a `Tabletop`; the conditions (distractors, textures,
lighting) only talk to that, so the same condition values change a MetaWorld scene and a LIBERO
scene alike. Frames: `right` and `forward` are unit vectors in the table plane as the robot sees
them (MetaWorld: +x and +y; LIBERO: -y and +x). Condition values that hold positions (a key
light) are offsets in MetaWorld's frame from its table centre, mapped through `to_world`.
Shape legend: K task bodies, G task geoms, 2 = xy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import mujoco
import numpy as np

Range = tuple[float, float]


@dataclass(frozen=True)
class Layout:
    """The task's layout on the table after a reset, and where extra objects may go."""

    path: np.ndarray  # (P, 2) hand -> object(s) -> goal polyline
    bodies: np.ndarray  # (K, 2) origins of the task's bodies
    boxes: np.ndarray  # (G, 2, 2) per task geom: xy centre, xy half-extent
    area: tuple[Range, Range]  # (x range, y range) of the table top open to extra objects
    top: float  # table-top height
    clearance: float = 0.12  # kept from the hand, the objects and the task's bodies, in xy


class Tabletop(Protocol):
    """A suite's table, floor and frame, as the visual conditions need them."""

    def table_geoms(self, spec: mujoco.MjSpec) -> list[Any]:
        """The table top's visual geoms (retextured by `textures`)."""
        ...

    def floor_geoms(self, spec: mujoco.MjSpec) -> list[Any]:
        """The floor's visual geoms."""
        ...

    def to_world(self, spec: mujoco.MjSpec, offset: np.ndarray) -> np.ndarray:
        """(3,) world position of an offset (right, forward, up) from the table-top centre."""
        ...

    def centre(self, spec: mujoco.MjSpec) -> np.ndarray:
        """(3,) the table-top centre."""
        ...

    def parking(self, index: int, half_height: float) -> list[float]:
        """A resting place on the floor outside every camera for extra object `index`."""
        ...

    def layout(self, env: Any, prefix: str) -> Layout:
        """The layout of the episode just reset in `env` (bodies named `prefix*` left out)."""
        ...

    def model_data(self, env: Any) -> tuple[mujoco.MjModel, mujoco.MjData]:
        """The compiled model and data of `env` (what the reset hook was given)."""
        ...


def top_level_roots(model: mujoco.MjModel) -> np.ndarray:
    """(nbody,) the id of each body's top-level ancestor (itself for a top-level body)."""
    roots = np.arange(model.nbody)
    while np.any(model.body_parentid[roots] != 0):
        roots = np.where(model.body_parentid[roots] != 0, model.body_parentid[roots], roots)
    return roots


def footprints(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray) -> np.ndarray:
    """(G, 2, 2) world-frame xy centre and half-extent of each geom's bounding box."""
    rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
    centre = data.geom_xpos[geoms] + np.einsum("gij,gj->gi", rot, model.geom_aabb[geoms, :3])
    half = np.einsum("gij,gj->gi", np.abs(rot), model.geom_aabb[geoms, 3:])
    return np.stack([centre[:, :2], half[:, :2]], axis=1)


def frame_to_world(
    centre: np.ndarray, right: np.ndarray, forward: np.ndarray, offset: np.ndarray
) -> np.ndarray:
    """(3,) `centre` + offset along (right, forward, up)."""
    return centre + offset[0] * right + offset[1] * forward + np.array([0.0, 0.0, offset[2]])
