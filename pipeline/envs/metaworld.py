"""MetaWorld v3 tasks as `Env`s: seeded episodes, scripted experts, multi-camera rendering.

The model can be edited before it is compiled (`scene_edit`, a `mujoco.MjSpec` callback) and the
scene adjusted after each reset (`on_reset`), which is how the visual conditions plug in.
Shape legend: S = 39 state dims, A = 4 action dims, P = 4 proprio dims (hand xyz, gripper).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from functools import cache
from typing import Any

import mujoco
import numpy as np

from pipeline.envs.base import SUITES, RenderSettings, Step, Suite, require_known
from pipeline.envs.mesh_lod import lighten
from pipeline.envs.metaworld_tabletop import METAWORLD_TABLETOP
from pipeline.envs.metaworld_tasks import (
    CAMERAS,
    INSTRUCTIONS,
    ROBOT_ROOT,
    ROTATED_CAMERAS,
    TABLE_BODIES,
    canonical_task,
)
from pipeline.envs.render import DECIMATED, CameraRig, apply_quality
from pipeline.errors import InputError

SceneEdit = Callable[[mujoco.MjSpec], None]
ResetHook = Callable[[Any, int], None]  # (the raw MetaWorld env, episode seed)


@cache
def metaworld_tasks() -> tuple[str, ...]:
    """All MetaWorld v3 task names, without the '-v3' suffix."""
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    return tuple(canonical_task(name) for name in ALL_V3_ENVIRONMENTS)


def check_tasks(tasks: tuple[str, ...]) -> tuple[str, ...]:
    """Canonical names of `tasks`; an unknown one is an error listing the valid ones."""
    out = tuple(canonical_task(t) for t in tasks)
    require_known("MetaWorld task", out, metaworld_tasks())
    return out


def check_cameras(cameras: tuple[str, ...]) -> None:
    """An unknown camera is an error listing the valid ones."""
    require_known("MetaWorld camera", cameras, CAMERAS)


def _with_light_meshes(scene_edit: SceneEdit | None, settings: RenderSettings) -> SceneEdit | None:
    """The condition's scene edit, followed by decimated visual meshes for the `light` quality."""
    if settings.quality not in DECIMATED:
        return scene_edit

    def edit(spec: mujoco.MjSpec) -> None:
        if scene_edit is not None:
            scene_edit(spec)
        lighten(spec)

    return edit


def _env_class(task: str, scene_edit: SceneEdit | None) -> type:
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    base = ALL_V3_ENVIRONMENTS[f"{task}-v3"]
    if scene_edit is None:
        return base

    def _initialize_simulation(self: Any) -> tuple[mujoco.MjModel, mujoco.MjData]:
        spec = mujoco.MjSpec.from_file(self.fullpath)
        scene_edit(spec)
        model = spec.compile()
        return model, mujoco.MjData(model)

    return type(
        f"Edited{base.__name__}", (base,), {"_initialize_simulation": _initialize_simulation}
    )


def entity_table(model: mujoco.MjModel) -> tuple[tuple[str, ...], np.ndarray]:
    """Entity names (0 background, 1 table, 2 robot, then one per other top-level body) and the
    (G,) entity id of every geom."""
    names = ["background", "table", "robot"]
    top_entity = np.zeros(model.nbody, dtype=np.int64)  # world-level geoms (floor) stay background
    for body in range(1, model.nbody):
        root = body
        while model.body_parentid[root] != 0:
            root = model.body_parentid[root]
        if root != body:
            top_entity[body] = top_entity[root]
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or f"body{body}"
        if name in TABLE_BODIES:
            top_entity[body] = 1
        elif name == ROBOT_ROOT:
            top_entity[body] = 2
        elif name == "mocap" or model.body_geomnum[body] == 0 and not _has_children(model, body):
            top_entity[body] = 0
        else:
            names.append(name)
            top_entity[body] = len(names) - 1
    if len(names) > 255:
        raise InputError(f"{len(names)} entities do not fit a uint8 segmentation map")
    return tuple(names), top_entity[model.geom_bodyid].astype(np.uint8)


def _has_children(model: mujoco.MjModel, body: int) -> bool:
    return bool(np.any(model.body_parentid[1:] == body))


class MetaWorldEnv:
    """One MetaWorld v3 task, seeded per episode, with the official scripted expert.

    Object and goal positions are drawn from the episode seed at each `reset` (as MT1 does), and
    the goal is part of the state (fully observable, as in MT1). `episodes` ('demo' or
    'rollout') changes nothing here: demonstration and rollout seeds come from disjoint
    namespaces (`seed_for`), so their episodes are apart already.
    """

    def __init__(
        self,
        task: str,
        settings: RenderSettings,
        scene_edit: SceneEdit | None = None,
        on_reset: ResetHook | None = None,
        episodes: str = "demo",
    ) -> None:
        import metaworld.policies  # plain `import metaworld` does not expose the policies

        (self.task,) = check_tasks((task,))
        check_cameras(settings.cameras)
        self.settings = settings
        self.instruction = INSTRUCTIONS.get(self.task, self.task.replace("-", " "))
        self._env = _env_class(self.task, _with_light_meshes(scene_edit, settings))()
        self._env._partially_observable = False
        # the observation space was cached while the goal was hidden; drop it, or every step
        # clips the goal entries of the state to zero
        self._env.__dict__.pop("sawyer_observation_space", None)
        self._env._freeze_rand_vec = False
        self._env.seeded_rand_vec = True
        self._env._set_task_called = True
        self._on_reset = on_reset
        self._expert = metaworld.policies.ENV_POLICY_MAP[f"{self.task}-v3"]()
        self.max_steps = int(self._env.max_path_length)
        model = self._env.model
        apply_quality(model, settings)
        self.entities, geom_entity = entity_table(model)
        self._rig = CameraRig(model, settings, ROTATED_CAMERAS, geom_entity)
        self._state = np.zeros(39)

    @property
    def raw(self) -> Any:
        """The wrapped MetaWorld env (for scene hooks and tests)."""
        return self._env

    def reset(self, seed: int) -> np.ndarray:
        """Start the episode of `seed`; returns the 39-D state."""
        self._env.seed(seed)
        state, _ = self._env.reset()
        if self._on_reset is not None:
            self._on_reset(self._env, seed)
        self._state = state
        return state

    def step(self, action: np.ndarray) -> Step:
        """Apply a 4-D action (xyz delta, gripper effort) in [-1, 1]."""
        state, reward, _, _, info = self._env.step(np.asarray(action, dtype=np.float32))
        self._state = state
        return Step(state=state, reward=float(reward), success=bool(info["success"]))

    def render(self) -> dict[str, np.ndarray]:
        """One upright (H, W, 3) uint8 frame per camera."""
        return self._rig.render(self._env.data)

    def segment(self) -> dict[str, np.ndarray]:
        """One (H, W) uint8 entity-id map per camera (ids index `entities`)."""
        return self._rig.segment(self._env.data)

    def proprio(self) -> np.ndarray:
        """Hand position (3) and gripper opening (1), float32."""
        return np.asarray(self._state[:4], dtype=np.float32)

    def expert_action(self, state: np.ndarray) -> np.ndarray:
        """The official scripted expert's action for `state`."""
        with warnings.catch_warnings():  # the experts warn that their gains exceed [-1, 1]
            warnings.simplefilter("ignore", UserWarning)
            return np.asarray(self._expert.get_action(state), dtype=np.float32)

    def close(self) -> None:
        """Free the simulator and the GL contexts."""
        self._rig.close()
        self._env.close()


SUITES.add(
    "metaworld",
    Suite(
        name="metaworld",
        fps=80,  # frame_skip 5 of MuJoCo's 2.5 ms step
        tasks=metaworld_tasks,
        cameras=CAMERAS,
        make=MetaWorldEnv,
        horizon=500,
        action_dim=4,
        state_dim=39,
        proprio_dim=4,
        canonical_task=canonical_task,
        tabletop=METAWORLD_TABLETOP,
        packages=("metaworld", "mujoco"),
    ),
)
