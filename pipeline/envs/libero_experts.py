"""Scripted experts for LIBERO-90 on privileged sim state, chosen by the task's BDDL goal.

LIBERO ships no experts. These read object, fixture and joint poses from the simulator and drive
the end effector through waypoints with OSC_POSE actions: a proportional step towards each
waypoint, the start orientation held (or turned about the vertical to grasp across the narrow
side). Goal families:
  Close <cabinet>_<level>_region   push the drawer in by its handle
  Open <cabinet>_<level>_region    press down on the handle's top and pull it out by friction
  Close <microwave>                push the swung-open door round its hinge until it shuts
  Open <microwave>                 crack the door open by friction on its handle's side, then
                                   push its inner face round the hinge
  Turnon / Turnoff <stove>         push the knob's lever round its axis
  On A B / In A B_region           grasp A from above (a bowl by its rim), carry, lower, release;
                                   next to a taller neighbour: come in high, lean, slide A out
  several predicates               each one's plan in the BDDL's order (`Sequence`)
Only tasks listed in `EXPERT_TASKS` were measured at >= 90% success on the bundled init states
(`tests/bench/bench_libero_experts.py`); the render stage refuses the others.
Shape legend: 3 = world xyz; A = 7 (dx dy dz, axis-angle, gripper).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from pipeline.errors import InputError

POS_GAIN = 15.0  # action per metre of error (OSC_POSE moves at most 5 cm a step at 1.0)
ROT_GAIN = 2.0  # action per radian of error (at most 0.5 rad a step at 1.0)
OPEN, CLOSED = -1.0, 1.0
CLEARANCE = 0.08  # height above an object's top to travel at

# Measured at >= 90% success over the 50 demo init states (see the module docstring).
EXPERT_TASKS: tuple[str, ...] = (
    "KITCHEN_SCENE1_open_the_bottom_drawer_of_the_cabinet",
    "KITCHEN_SCENE1_open_the_top_drawer_of_the_cabinet",
    "KITCHEN_SCENE1_open_the_top_drawer_of_the_cabinet_and_put_the_bowl_in_it",
    "KITCHEN_SCENE1_put_the_black_bowl_on_the_plate",
    "KITCHEN_SCENE2_open_the_top_drawer_of_the_cabinet",
    "KITCHEN_SCENE3_turn_on_the_stove",
    "KITCHEN_SCENE4_close_the_bottom_drawer_of_the_cabinet",
    "KITCHEN_SCENE4_close_the_bottom_drawer_of_the_cabinet_and_open_the_top_drawer",
    "KITCHEN_SCENE5_close_the_top_drawer_of_the_cabinet",
    "KITCHEN_SCENE6_close_the_microwave",
    "KITCHEN_SCENE7_open_the_microwave",
    "KITCHEN_SCENE7_put_the_white_bowl_on_the_plate",
    "KITCHEN_SCENE8_turn_off_the_stove",
    "KITCHEN_SCENE9_turn_on_the_stove",
    "KITCHEN_SCENE9_turn_on_the_stove_and_put_the_frying_pan_on_it",
    "KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet",
    "KITCHEN_SCENE10_close_the_top_drawer_of_the_cabinet_and_put_the_black_bowl_on_top_of_it",
    "KITCHEN_SCENE10_put_the_butter_at_the_back_in_the_top_drawer_of_the_cabinet_and_close_it",
    "KITCHEN_SCENE10_put_the_butter_at_the_front_in_the_top_drawer_of_the_cabinet_and_close_it",
    "LIVING_ROOM_SCENE1_pick_up_the_alphabet_soup_and_put_it_in_the_basket",
    "LIVING_ROOM_SCENE1_pick_up_the_ketchup_and_put_it_in_the_basket",
    "LIVING_ROOM_SCENE2_pick_up_the_butter_and_put_it_in_the_basket",
    "LIVING_ROOM_SCENE2_pick_up_the_milk_and_put_it_in_the_basket",
    "LIVING_ROOM_SCENE2_pick_up_the_orange_juice_and_put_it_in_the_basket",
    "LIVING_ROOM_SCENE4_stack_the_left_bowl_on_the_right_bowl_and_place_them_in_the_tray",
    "LIVING_ROOM_SCENE4_stack_the_right_bowl_on_the_left_bowl_and_place_them_in_the_tray",
)


@dataclass
class Phase:
    """One leg of a plan: go to `target()` with the gripper at `grip`, until within `tol` metres
    (and at least `hold` steps), or for at most `limit` steps."""

    name: str
    target: Callable[[], np.ndarray]  # (3,) world position of the grip site
    grip: float
    tol: float = 0.01
    hold: int = 0
    limit: int = 80
    finished: Callable[[], bool] | None = None  # ends the phase early when true
    turn: float = 0.0  # radians about the vertical added to the plan's yaw


def _axis_angle(rot: np.ndarray) -> np.ndarray:
    """(3,) axis times angle of a rotation matrix."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


def _turn_to(finger: np.ndarray, direction: np.ndarray) -> float:
    """The yaw (radians, within +-pi/2) that turns the finger axis onto `direction` (either way)."""
    angle = np.arctan2(direction[1], direction[0]) - np.arctan2(finger[1], finger[0])
    return float((angle + np.pi / 2) % np.pi - np.pi / 2)


def _about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by `angle` radians about the unit `axis`."""
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), angle)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    return rot.reshape(3, 3)


def _driven(
    name: str, target: Callable[[], np.ndarray], finished: Callable[[], bool], limit: int = 250
) -> Phase:
    """A phase that chases a moving target, hand closed, until `finished` or `limit` steps."""
    return Phase(name, target, CLOSED, tol=0.0, limit=limit, finished=finished)


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class Scene:
    """Privileged reads of one LIBERO env's simulator."""

    def __init__(self, env: Any) -> None:
        self.env = env
        self.raw = env.raw
        self.model, self.data = env.model, env.data
        self.eef_site = self.raw.robots[0].eef_site_id

    def eef(self) -> np.ndarray:
        return self.data.site_xpos[self.eef_site].copy()

    def eef_rot(self) -> np.ndarray:
        return self.data.site_xmat[self.eef_site].reshape(3, 3).copy()

    def finger_axis(self) -> np.ndarray:
        """(3,) unit vector from the right finger to the left one, in the table plane."""
        left = self.data.body("gripper0_leftfinger").xpos
        right = self.data.body("gripper0_rightfinger").xpos
        axis = np.asarray(left - right, dtype=np.float64)
        axis[2] = 0.0
        return axis / max(float(np.linalg.norm(axis)), 1e-9)

    def bodies_of(self, name: str) -> np.ndarray:
        """Ids of the bodies under the object's or fixture's root body `<name>_main`."""
        root = self.model.body(f"{name}_main").id
        ids = [root]
        for body in range(root + 1, self.model.nbody):
            if self.model.body_parentid[body] in ids:
                ids.append(body)
        return np.array(ids)

    def collision_geoms(self, bodies: np.ndarray) -> np.ndarray:
        m = self.model
        solid = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        return np.flatnonzero(np.isin(m.geom_bodyid, bodies) & solid)

    def box(self, geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-frame (lo, hi) corners of the geoms' bounding boxes."""
        m, d = self.model, self.data
        rot = d.geom_xmat[geoms].reshape(-1, 3, 3)
        centre = d.geom_xpos[geoms] + np.einsum("gij,gj->gi", rot, m.geom_aabb[geoms, :3])
        half = np.einsum("gij,gj->gi", np.abs(rot), m.geom_aabb[geoms, 3:])
        return (centre - half).min(axis=0), (centre + half).max(axis=0)

    def object_box(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return self.box(self.collision_geoms(self.bodies_of(name)))

    def position(self, name: str) -> np.ndarray:
        return self.data.body(f"{name}_main").xpos.copy()

    def site(self, name: str) -> np.ndarray:
        return self.data.site(name).xpos.copy()

    def joint_qpos(self, name: str) -> float:
        return float(self.data.qpos[self.model.joint(name).qposadr[0]])


class WaypointExpert:
    """Follows a plan of `Phase`s, made at the first action of each episode. A `Sequence`
    planner's stages are planned one after another, each when the one before has ended."""

    SETTLE = 40  # steps at most in a stage's last phase before the next stage starts

    def __init__(self, env: Any, planner: Callable[[Scene], list[Phase]]) -> None:
        self.env = env
        self.stages = list(getattr(planner, "stages", [planner]))
        self.reset()

    def reset(self) -> None:
        self.plan: list[Phase] | None = None
        self.stage = self.index = self.steps = 0
        self.yaw = 0.0

    def _plan(self, scene: Scene) -> None:
        planner = self.stages[self.stage]
        self.plan, self.index, self.steps = planner(scene), 0, 0
        self.yaw = getattr(planner, "yaw", lambda s: 0.0)(scene)
        self.tilt = getattr(planner, "tilt", lambda s: np.eye(3))(scene)

    def act(self, env: Any) -> np.ndarray:
        """The next 7-D action."""
        scene = Scene(env)
        if self.plan is None:
            self.start_rot = scene.eef_rot()
            self._plan(scene)
        phase = self.plan[self.index]
        error = phase.target() - scene.eef()
        self.steps += 1
        done = np.linalg.norm(error) < phase.tol and self.steps > phase.hold
        done = done or (phase.finished is not None and phase.finished())
        last = self.index == len(self.plan) - 1
        if (done or self.steps >= phase.limit) and not last:
            self.index, self.steps = self.index + 1, 0
        elif last and (done or self.steps >= self.SETTLE) and self.stage < len(self.stages) - 1:
            self.stage += 1
            self._plan(scene)
        target_rot = self.tilt @ _yaw(self.yaw + phase.turn) @ self.start_rot
        rot_error = _axis_angle(target_rot @ scene.eef_rot().T)
        action = np.concatenate(
            [np.clip(POS_GAIN * error, -1, 1), np.clip(ROT_GAIN * rot_error, -1, 1), [phase.grip]]
        )
        return action.astype(np.float32)


class Upright:
    """Between two stages: rise 5 cm, open the hand and turn it back to its start orientation."""

    def __call__(self, scene: Scene) -> list[Phase]:
        above = scene.eef() + np.array([0.0, 0.0, 0.05])
        return [Phase("upright", lambda: above, OPEN, tol=1.0, hold=25)]


class Sequence:
    """A goal of several predicates: each one's planner in the BDDL's order, the hand turned
    upright between them."""

    def __init__(self, planners: list[Callable[[Scene], list[Phase]]]) -> None:
        self.stages: list[Callable[[Scene], list[Phase]]] = []
        for planner in planners:
            self.stages += [Upright(), planner] if self.stages else [planner]

    def __call__(self, scene: Scene) -> list[Phase]:
        return self.stages[0](scene)


# --- goal families -------------------------------------------------------------------------


class PushDrawerClosed:
    """Close <cabinet>_<level>_region: push the drawer's handle along the closing direction."""

    TILT = 0.5  # radians the fingers lean towards the cabinet

    def __init__(self, region: str) -> None:
        fixture, level = region.removesuffix("_region").rsplit("_", 1)
        self.fixture, self.joint = fixture, f"{fixture}_{level}_level"

    def yaw(self, scene: Scene) -> float:
        """Turn the hand's long side (the finger axis) parallel to the drawer front."""
        axis = scene.data.xaxis[scene.model.joint(self.joint).id]
        return _turn_to(scene.finger_axis(), np.array([-axis[1], axis[0], 0.0]))

    def tilt(self, scene: Scene) -> np.ndarray:
        """Lean the fingertips towards the cabinet, so that the hand above them stays clear of
        the handles over the drawer."""
        closing = scene.data.xaxis[scene.model.joint(self.joint).id].copy()
        closing[2] = 0.0
        closing /= max(float(np.linalg.norm(closing)), 1e-9)
        return _about(np.cross(closing, [0.0, 0.0, 1.0]), self.TILT)

    def __call__(self, scene: Scene) -> list[Phase]:
        m = scene.model
        joint = m.joint(self.joint).id
        axis = scene.data.xaxis[joint].copy()  # qpos grows along this axis (towards closed)
        drawer = np.array([m.jnt_bodyid[joint]])
        lo, hi = scene.box(scene.collision_geoms(drawer))
        opening = -axis
        front_offset = max(np.dot(hi - lo, np.abs(opening)) / 2, 0.0)
        centre = (lo + hi) / 2
        front = centre + opening * front_offset
        handle_z = centre[2]
        travel = abs(scene.joint_qpos(self.joint)) + 0.02

        def above() -> np.ndarray:
            return np.array([*(front + 0.07 * opening)[:2], max(hi[2] + 0.06, handle_z + 0.1)])

        def before() -> np.ndarray:
            return np.array([*(front + 0.07 * opening)[:2], handle_z])

        def pushed() -> np.ndarray:
            return np.array([*(front - travel * opening)[:2], handle_z])

        return [
            Phase("above", above, CLOSED, tol=0.02),
            Phase("before", before, CLOSED, tol=0.012),
            Phase("push", pushed, CLOSED, tol=0.01, limit=120),
            Phase("back", above, CLOSED, tol=0.02, limit=200),
        ]


class PullDrawerOpen:
    """Open <cabinet>_<level>_region: press the closed fingertips down on the top of the drawer's
    handle and pull it out by friction until LIBERO's predicate holds.

    A grasp does not fit: the slot behind the handle (1.5 cm) is about one Panda finger wide, and
    the panel or the next drawer's handle sits 3 to 7 cm above. So the hand comes down in front
    of the handle, leant towards the cabinet so that it stays clear of the handle above, and
    slides back over the handle's top before it presses.
    """

    TILT = 0.5  # radians the fingertips lean towards the cabinet
    STANDOFF = 0.05  # metres in front of the handle where the hand comes down
    PRESS = 0.015  # metres below the handle's top that the hand aims at: the push down
    LEAD = 0.04  # metres ahead of the handle, along the opening, that the hand aims at
    HOVER = 0.02  # metres above the handle's top the grip site slides over at (the finger
    # meshes reach 1.3 cm below the site)

    def __init__(self, region: str) -> None:
        fixture, level = region.removesuffix("_region").rsplit("_", 1)
        self.region, self.joint = region, f"{fixture}_{level}_level"

    def _opening(self, scene: Scene) -> np.ndarray:
        """(3,) unit vector the drawer slides out along (qpos falls along it)."""
        opening = -scene.data.xaxis[scene.model.joint(self.joint).id].copy()
        opening[2] = 0.0
        return opening / max(float(np.linalg.norm(opening)), 1e-9)

    def yaw(self, scene: Scene) -> float:
        """Turn the finger axis parallel to the drawer front, along the handle."""
        opening = self._opening(scene)
        return _turn_to(scene.finger_axis(), np.array([-opening[1], opening[0], 0.0]))

    def tilt(self, scene: Scene) -> np.ndarray:
        return _about(np.cross(-self._opening(scene), [0.0, 0.0, 1.0]), self.TILT)

    def __call__(self, scene: Scene) -> list[Phase]:
        m = scene.model
        opening = self._opening(scene)
        drawer = np.array([m.jnt_bodyid[m.joint(self.joint).id]])
        geoms = scene.collision_geoms(drawer)
        # the handle: the drawer's collision geom reaching furthest out along the opening
        handle = np.array([max(geoms, key=lambda g: float(scene.data.geom_xpos[g] @ opening))])
        state = scene.raw.object_states_dict[self.region]

        def top() -> np.ndarray:  # the middle of the handle's top face, as the drawer moves
            lo, hi = scene.box(handle)
            return np.array([*((lo + hi) / 2)[:2], hi[2]])

        def lifted(height: float, out: float = 0.0) -> Callable[[], np.ndarray]:
            return lambda: top() + out * opening + np.array([0.0, 0.0, height])

        return [
            Phase("out", lifted(0.10, self.STANDOFF), CLOSED, tol=0.02),
            Phase("front", lifted(self.HOVER, self.STANDOFF), CLOSED, tol=0.01),
            Phase("over", lifted(self.HOVER), CLOSED, tol=0.008),
            Phase("press", lifted(-self.PRESS), CLOSED, tol=1.0, hold=8),
            _driven("pull", lifted(-self.PRESS, self.LEAD), state.is_open),
            Phase("up", lifted(0.08), CLOSED, tol=0.02, limit=200),
        ]


class Door:
    """A hinged door (the microwave's), read when a stage is planned: its hinge, its span, the
    geom furthest from the hinge (the handle), and points on it at its current angle."""

    def __init__(self, scene: Scene, fixture: str, reach: float) -> None:
        m, d = scene.model, scene.data
        joint = next(j for j in range(m.njnt) if m.joint(j).name.startswith(fixture)
                     and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE)  # fmt: skip
        self.scene, self.joint, self.reach = scene, m.joint(joint).name, reach
        self.hinge, self.sign = d.xanchor[joint][:2].copy(), float(np.sign(d.xaxis[joint][2]))
        geoms = scene.collision_geoms(np.array([m.jnt_bodyid[joint]]))
        self.lo, self.hi = scene.box(geoms)
        self.far = max(geoms, key=lambda g: np.linalg.norm(d.geom_xpos[g][:2] - self.hinge))
        far_lo, far_hi = scene.box(np.array([self.far]))
        corners = np.array([[x, y] for x in (far_lo[0], far_hi[0])
                            for y in (far_lo[1], far_hi[1])])  # fmt: skip
        self.span = float(np.linalg.norm(corners - self.hinge, axis=1).max())
        outward = d.geom_xpos[self.far][:2] - self.hinge
        self.outward = outward / max(float(np.linalg.norm(outward)), 1e-9)
        self.q0 = scene.joint_qpos(self.joint)

    def angle(self) -> float:
        return self.scene.joint_qpos(self.joint)

    def point(self, ahead: float = 0.0, off: float = 0.0, motion: float = 1.0) -> np.ndarray:
        """(2,) the point `reach` of the way out at the door's angle + `ahead` radians along
        `motion` (+1 closing, -1 opening), `off` metres behind the face the door moves towards."""
        turn = self.sign * (self.angle() - self.q0 + motion * ahead)
        direction = _yaw(turn)[:2, :2] @ self.outward
        closing = self.sign * np.array([-direction[1], direction[0]])  # where closing moves it
        return self.hinge + self.reach * self.span * direction - off * motion * closing

    def height(self, fraction: float) -> float:
        return float(self.lo[2] + fraction * (self.hi[2] - self.lo[2]))


class SwingDoorClosed:
    """Close <fixture> with a hinged door (the microwave): push the door's outer face, three
    quarters of the way out from the hinge, along the arc the door closes on."""

    REACH = 0.75  # where on the door to push, as a fraction of its span from the hinge
    AHEAD = 0.35  # radians ahead of the door's current angle that the hand aims at
    HEIGHT = 0.45  # push height, as a fraction of the door's height from its bottom
    STANDOFF = 0.07  # metres off the door's face the hand comes down at

    def __init__(self, fixture: str) -> None:
        self.fixture = fixture

    def __call__(self, scene: Scene) -> list[Phase]:
        door = Door(scene, self.fixture, self.REACH)
        push_z = door.height(self.HEIGHT)

        def at(z: float, **where: float) -> Callable[[], np.ndarray]:
            return lambda: np.array([*door.point(**where), z])

        return [
            Phase("start", at(door.hi[2] + 0.05, off=self.STANDOFF), CLOSED, tol=0.02),
            Phase("low", at(push_z, off=self.STANDOFF), CLOSED, tol=0.015),
            _driven("push", at(push_z, ahead=self.AHEAD), lambda: door.angle() > -0.004),
            Phase("away", at(push_z, off=0.12), CLOSED, tol=0.0, limit=200),
        ]


class CrackDoorOpen:
    """Open <fixture>, first stage: swing the door about 0.45 rad out by friction on its handle.

    The handle is a bar held off the door by a standoff above and one below, so no finger fits
    behind it from above. The hand, its finger axis along the swing and leant towards the hinge,
    presses the handle's free-end side towards the hinge and moves along the swing.
    """

    TILT = 0.3  # radians the fingertips lean towards the hinge
    HEIGHT = 0.35  # contact height, as a fraction of the handle's height from its bottom
    OUT = 0.05  # metres beyond the handle (away from the hinge) where the hand comes down
    PRESS = 0.015  # metres the hand aims inside the handle's side: the push towards the hinge
    LEAD = 0.04  # metres ahead along the swing that the hand aims at
    CRACK = 0.45  # radians open at which the next stage takes over

    def __init__(self, fixture: str) -> None:
        self.fixture = fixture

    def _frame(self, door: Door) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The handle's (3,) centre now, and the (3,) unit vectors from the hinge out to it and
        along the opening swing."""
        centre = door.scene.data.geom_xpos[door.far].copy()
        radial = np.array([*(centre[:2] - door.hinge), 0.0])
        radial /= max(float(np.linalg.norm(radial)), 1e-9)
        opening = -door.sign * np.array([-radial[1], radial[0], 0.0])
        return centre, radial, opening

    def yaw(self, scene: Scene) -> float:
        _, _, opening = self._frame(Door(scene, self.fixture, 1.0))
        return _turn_to(scene.finger_axis(), opening)

    def tilt(self, scene: Scene) -> np.ndarray:
        _, radial, _ = self._frame(Door(scene, self.fixture, 1.0))
        return _about(np.cross(-radial, [0.0, 0.0, 1.0]), self.TILT)

    def __call__(self, scene: Scene) -> list[Phase]:
        door = Door(scene, self.fixture, 1.0)
        lo, hi = scene.box(np.array([door.far]))
        contact_z = float(lo[2] + self.HEIGHT * (hi[2] - lo[2]))
        side = 0.022  # metres from the handle's axis to where the hand touches its side

        def cracked() -> bool:
            return door.angle() < door.q0 - self.CRACK

        def at(out: float, lead: float = 0.0, z: float = contact_z) -> Callable[[], np.ndarray]:
            def target() -> np.ndarray:
                centre, radial, opening = self._frame(door)
                return np.array([*(centre + out * radial + lead * opening)[:2], z])

            return target

        return [
            Phase("high", at(self.OUT + 0.03, z=hi[2] + 0.08), CLOSED, tol=0.02),
            Phase("beside", at(self.OUT), CLOSED, tol=0.01, limit=30),
            Phase("touch", at(side), CLOSED, tol=0.006, limit=30),
            _driven("crack", at(side - self.PRESS, self.LEAD), cracked, limit=300),
        ]


class PushDoorOpen:
    """Open <fixture>, second stage: from behind the cracked door, push its inner face near the
    free end round its arc until LIBERO's predicate holds."""

    REACH = 0.95  # where on the door to push, as a fraction of its span from the hinge
    AHEAD = 0.35  # radians ahead of the door's current angle that the hand aims at
    HEIGHT = 0.45  # push height, as a fraction of the door's height from its bottom
    STANDOFF = 0.04  # metres behind the door's inner face the hand comes down at

    def __init__(self, fixture: str) -> None:
        self.fixture = fixture

    def yaw(self, scene: Scene) -> float:
        """The finger axis along the swing, as in the first stage."""
        return CrackDoorOpen(self.fixture).yaw(scene)

    def __call__(self, scene: Scene) -> list[Phase]:
        door = Door(scene, self.fixture, self.REACH)
        push_z = door.height(self.HEIGHT)
        state = scene.raw.object_states_dict[self.fixture]

        def at(z: float, **where: float) -> Callable[[], np.ndarray]:
            return lambda: np.array([*door.point(motion=-1.0, **where), z])

        return [
            Phase("over", at(door.hi[2] + 0.08, off=self.STANDOFF), CLOSED, tol=0.02, limit=40),
            Phase("low", at(push_z, off=self.STANDOFF), CLOSED, tol=0.015, limit=40),
            _driven("push", at(push_z, ahead=self.AHEAD), state.is_open),
            Phase("away", at(push_z, off=0.12), CLOSED, tol=0.0, limit=100),
        ]


class TurnKnob:
    """Turnon / Turnoff <stove>: grasp the knob's lever over its axis and turn the hand."""

    TURN = 0.8  # radians turned (on needs 0.5 from 0; off runs into the joint's limit)

    def __init__(self, fixture: str, on: bool) -> None:
        self.fixture, self.on = fixture, on
        self.across = np.array([0.0, 1.0, 0.0])

    def yaw(self, scene: Scene) -> float:
        """Turn the finger axis across the lever, so the fingers close on its sides."""
        return _turn_to(scene.finger_axis(), self.across)

    def __call__(self, scene: Scene) -> list[Phase]:
        m, d = scene.model, scene.data
        joint = next(j for j in range(m.njnt) if m.joint(j).name.startswith(self.fixture)
                     and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE)  # fmt: skip
        name = m.joint(joint).name
        pivot = d.xanchor[joint].copy()
        geoms = scene.collision_geoms(np.array([m.jnt_bodyid[joint]]))
        hi = scene.box(geoms)[1]
        # the lever: the knob geom reaching furthest from the axis, above the dial plate
        tall = [g for g in geoms if d.geom_xpos[g][2] > pivot[2] + 0.015]
        tip = max(tall, key=lambda g: np.linalg.norm((d.geom_xpos[g] - pivot)[:2]))
        arm = (d.geom_xpos[tip] - pivot)[:2]
        self.across = np.array([-arm[1], arm[0], 0.0]) / max(float(np.linalg.norm(arm)), 1e-9)
        q0 = scene.joint_qpos(name)
        turn = self.TURN if self.on else -(q0 + 0.3)
        grasp = np.array([pivot[0], pivot[1], hi[2] - 0.018])
        over = np.array([pivot[0], pivot[1], hi[2] + 0.08])

        def turned() -> bool:
            q = scene.joint_qpos(name)
            return q > q0 + 0.65 if self.on else q < -0.002

        return [
            Phase("above", lambda: over, OPEN, tol=0.012),
            Phase("down", lambda: grasp, OPEN, tol=0.006),
            Phase("close", lambda: grasp, CLOSED, tol=1.0, hold=10),
            Phase("turn", lambda: grasp, CLOSED, tol=0.0, limit=40, finished=turned, turn=turn),
            Phase("open", lambda: grasp, OPEN, tol=1.0, hold=6, turn=turn),
            Phase("up", lambda: over, OPEN, tol=0.0, limit=200, turn=turn),
        ]


class PickAndPlace:
    """On A B / In A B_region: grasp A from above, carry it over B, lower it and let go.

    A crowded A (a taller neighbour, such as an opened drawer, within `CROWDED` of its box) is
    approached at carry height, with the hand turned there and leant so that the wrist stays
    clear of the neighbour, and is slid out away from it before it is lifted (a drawer pulled
    out over a bowl's rim would tip it off the fingers)."""

    CROWDED = 0.02  # metres between A's box and a taller neighbour's that crowd the hand
    TALLER = 0.03  # metres a neighbour's top must rise above A's to crowd it
    LEAN = 0.4  # radians the fingertips lean towards a crowding neighbour
    SLIDE = 0.04  # metres A is slid away from a crowding neighbour before the lift

    def __init__(self, obj: str, target: str) -> None:
        self.obj, self.target = obj, target

    def _crowding(self, scene: Scene) -> np.ndarray | None:
        """(3,) unit xy direction from A towards its nearest crowding neighbour, or None."""
        lo, hi = scene.object_box(self.obj)
        centre = (lo[:2] + hi[:2]) / 2
        nearest, towards = np.inf, None
        for name in (*scene.raw.fixtures_dict, *scene.raw.objects_dict):
            if name == self.obj:
                continue
            other_lo, other_hi = scene.object_box(name)
            if other_hi[2] <= hi[2] + self.TALLER:
                continue
            gaps = np.maximum(np.maximum(other_lo[:2] - hi[:2], lo[:2] - other_hi[:2]), 0.0)
            gap = float(np.linalg.norm(gaps))
            offset = np.clip(centre, other_lo[:2], other_hi[:2]) - centre
            reach = float(np.linalg.norm(offset))
            if gap < nearest and reach > 1e-6:
                nearest, towards = gap, offset / reach
        return None if towards is None or nearest > self.CROWDED else np.array([*towards, 0.0])

    def tilt(self, scene: Scene) -> np.ndarray:
        """Lean the fingertips towards a crowding neighbour, the wrist above them away."""
        towards = self._crowding(scene)
        if towards is None:
            return np.eye(3)
        return _about(np.cross(towards, [0.0, 0.0, 1.0]), self.LEAN)

    def _destination(self, scene: Scene) -> tuple[np.ndarray, float]:
        """(xy centre, top height) of where A goes."""
        if self.target in scene.raw.object_sites_dict:
            site = scene.site(self.target)
            parent = scene.raw.object_sites_dict[self.target].parent_name
            lo, hi = scene.object_box(parent)
            return site[:2], float(hi[2])
        lo, hi = scene.object_box(self.target)
        return scene.position(self.target)[:2], float(hi[2])

    def _grasp_point(self, scene: Scene) -> np.ndarray:
        lo, hi = scene.object_box(self.obj)
        centre = scene.position(self.obj)
        width = hi[:2] - lo[:2]
        if min(width) > 0.075:  # too wide to span: grasp the rim where the fingers close
            offset = (min(width) / 2 - 0.012) * self._finger(scene)
            return np.array([*(centre[:2] + offset[:2]), hi[2] - 0.02])
        return np.array([centre[0], centre[1], max(hi[2] - 0.035, lo[2] + 0.5 * (hi[2] - lo[2]))])

    def _finger(self, scene: Scene) -> np.ndarray:
        return _yaw(self.yaw(scene)) @ scene.finger_axis()

    def yaw(self, scene: Scene) -> float:
        """Turn about the vertical so that the fingers close across A's narrow side."""
        root = scene.model.body(f"{self.obj}_main").id
        rot = scene.data.xmat[root].reshape(3, 3)
        geoms = scene.collision_geoms(scene.bodies_of(self.obj))
        local = []
        for axis in (0, 1):
            direction = rot[:, axis]
            spans = [np.dot(scene.data.geom_xpos[g], direction) for g in geoms]
            halves = [np.abs(scene.data.geom_xmat[g].reshape(3, 3).T @ direction)
                      @ scene.model.geom_aabb[g, 3:] for g in geoms]  # fmt: skip
            local.append(max(s + h for s, h in zip(spans, halves, strict=True))
                         - min(s - h for s, h in zip(spans, halves, strict=True)))  # fmt: skip
        return _turn_to(scene.finger_axis(), rot[:, int(np.argmin(local))])

    def __call__(self, scene: Scene) -> list[Phase]:
        grasp = self._grasp_point(scene)
        lo, hi = scene.object_box(self.obj)
        below_grip = grasp[2] - lo[2]  # from the grip point down to A's bottom
        dest_xy, dest_top = self._destination(scene)
        carry_z = max(hi[2], dest_top + below_grip) + CLEARANCE
        grip_offset = grasp[:2] - scene.position(self.obj)[:2]
        release = np.array([*(dest_xy + grip_offset), dest_top + below_grip + 0.02])

        def over_object() -> np.ndarray:
            return np.array([grasp[0], grasp[1], hi[2] + CLEARANCE])

        def at_grasp() -> np.ndarray:
            return grasp

        towards = self._crowding(scene)
        slid = grasp if towards is None else grasp - self.SLIDE * towards + [0.0, 0.0, 0.01]
        start = scene.eef()

        def risen() -> np.ndarray:
            return np.array([start[0], start[1], carry_z])

        def across() -> np.ndarray:
            return np.array([grasp[0], grasp[1], carry_z])

        def slid_out() -> np.ndarray:
            return slid

        def lifted() -> np.ndarray:
            return np.array([slid[0], slid[1], carry_z])

        def over_destination() -> np.ndarray:
            return np.array([release[0], release[1], carry_z])

        def at_release() -> np.ndarray:
            return release

        approach = [Phase("over", over_object, OPEN, tol=0.015)]
        if towards is not None:
            approach = [Phase("rise", risen, OPEN, tol=0.02),
                        Phase("across", across, OPEN, tol=0.02), *approach]  # fmt: skip
        slide = [] if towards is None else [Phase("slide", slid_out, CLOSED, tol=0.01, limit=40)]
        return [
            *approach,
            Phase("down", at_grasp, OPEN, tol=0.008),
            Phase("close", at_grasp, CLOSED, tol=1.0, hold=12),
            *slide,
            Phase("lift", lifted, CLOSED, tol=0.02),
            Phase("carry", over_destination, CLOSED, tol=0.015, limit=120),
            Phase("lower", at_release, CLOSED, tol=0.01),
            Phase("open", at_release, OPEN, tol=1.0, hold=10),
            Phase("away", over_destination, OPEN, tol=0.02, limit=200),
        ]


def planner_for(goal: list[list[str]], task: str) -> Callable[[Scene], list[Phase]]:
    """The plan maker for a BDDL goal: one predicate's, or a `Sequence` of each one's."""
    if len(goal) > 1:
        return Sequence([planner_for([predicate], task) for predicate in goal])
    predicate, *args = goal[0]
    predicate = predicate.lower()
    if predicate == "close" and args[0].endswith("_region"):
        return PushDrawerClosed(args[0])
    if predicate == "open" and args[0].endswith("_region"):
        return PullDrawerOpen(args[0])
    if predicate == "close":
        return SwingDoorClosed(args[0])
    if predicate == "open":
        return Sequence([CrackDoorOpen(args[0]), PushDoorOpen(args[0])])
    if predicate in ("turnon", "turnoff"):
        return TurnKnob(args[0], on=predicate == "turnon")
    if predicate in ("on", "in"):
        return PickAndPlace(args[0], args[1])
    raise InputError(f"{task}: no scripted expert for the goal {goal[0]}")


def make_expert(env: Any) -> WaypointExpert:
    """The scripted expert of `env`'s task (a `LiberoEnv`)."""
    goal = env.raw.parsed_problem["goal_state"]
    return WaypointExpert(env, planner_for(goal, env.task))
