"""Offscreen multi-camera rendering of a MuJoCo model, with quality presets and segmentation.

Set `MUJOCO_GL` (egl or osmesa on a headless machine) before importing mujoco.
Shape legend: H, W image height and width; G number of geoms.
"""

from __future__ import annotations

import mujoco
import numpy as np

from pipeline.envs.base import RenderSettings
from pipeline.envs.shared_gl import make_current, make_renderer
from pipeline.errors import InputError

_GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)  # a plain int: comparing arrays to the enum is very slow
SHADOWLESS = ("light", "fast", "balanced")  # qualities that render without shadows
FLAT = ("light", "fast")  # qualities that render without reflections
DECIMATED = ("light",)  # qualities drawn with decimated visual meshes (`mesh_lod.lighten`)


def apply_quality(model: mujoco.MjModel, settings: RenderSettings) -> None:
    """Set the model's offscreen buffer, anti-aliasing and shadow map for `settings`, before any
    renderer exists. Without shadows no shadow map is made (a 4096 x 4096 one took half of the
    renderer's construction in software GL); the pixels are the same."""
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, settings.width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, settings.height)
    if settings.quality != "default":
        model.vis.quality.offsamples = 0
    if settings.quality in SHADOWLESS:
        model.vis.quality.shadowsize = 0


def _scene_flags(renderer: mujoco.Renderer, settings: RenderSettings) -> None:
    flags = renderer.scene.flags
    if settings.quality in SHADOWLESS:
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    if settings.quality in FLAT:
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0


class CameraRig:
    """Renders every camera of `settings` from one model; flips cameras that come out rotated.

    Args:
        model: the compiled model; `apply_quality` must have been called on it.
        settings: cameras, size, quality and whether to render segmentation.
        rotated: cameras whose raw image is rotated 180 degrees (made upright with [::-1, ::-1]).
        geom_entity: (G,) uint8 entity id of each geom, for segmentation maps (0 = background).
        hidden_groups: geom groups not drawn (a suite's collision geoms, e.g. LIBERO's group 0).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        settings: RenderSettings,
        rotated: frozenset[str],
        geom_entity: np.ndarray | None = None,
        hidden_groups: tuple[int, ...] = (),
    ) -> None:
        self.settings = settings
        self.rotated = rotated
        self._option = mujoco.MjvOption()
        for group in hidden_groups:
            self._option.geomgroup[group] = 0
        self._color = make_renderer(model, settings.height, settings.width)
        _scene_flags(self._color, settings)
        self._seg = None
        if settings.segmentation:
            if geom_entity is None:
                raise InputError("segmentation needs the geom -> entity table")
            self._seg = make_renderer(model, settings.height, settings.width)
            self._seg.enable_segmentation_rendering()
            # id -1 (nothing drawn) maps to background through the extra last slot
            self._geom_entity = np.append(geom_entity.astype(np.uint8), np.uint8(0))

    def _upright(self, camera: str, image: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(image[::-1, ::-1]) if camera in self.rotated else image

    def render(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """One uint8 (H, W, 3) frame per camera."""
        frames = {}
        for camera in self.settings.cameras:
            self._color.update_scene(data, camera=camera, scene_option=self._option)
            frames[camera] = self._upright(camera, self._color.render())
        return frames

    def segment(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """One uint8 (H, W) entity-id map per camera, pixel-aligned with `render`."""
        if self._seg is None:
            raise RuntimeError("this rig was built without segmentation=True")
        maps = {}
        for camera in self.settings.cameras:
            self._seg.update_scene(data, camera=camera, scene_option=self._option)
            raw = self._seg.render()  # (H, W, 2): object id, object type
            geom = np.where(raw[..., 1] == _GEOM, raw[..., 0], -1)
            maps[camera] = self._upright(camera, self._geom_entity[geom])
        return maps

    def close(self) -> None:
        """Free the renderers' GL resources, in the shared context they were made in (the
        context itself stays for the next rig)."""
        make_current()
        self._color.close()
        if self._seg is not None:
            self._seg.close()
