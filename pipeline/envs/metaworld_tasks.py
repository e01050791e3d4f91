"""MetaWorld v3 task names, the paper's ten tasks, and an instruction sentence per task.

MetaWorld ships no language; these instructions follow the task descriptions of Yu et al. (2019).
"""

from __future__ import annotations

PAPER_TASKS: tuple[str, ...] = (
    "assembly", "bin-picking", "button-press", "disassemble", "drawer-open",
    "hammer", "pick-place-wall", "shelf-place", "stick-pull", "stick-push",
)  # fmt: skip

INSTRUCTIONS: dict[str, str] = {
    "assembly": "pick up the nut and place it onto the peg",
    "basketball": "dunk the basketball into the basket",
    "bin-picking": "grasp the puck from one bin and place it into the other bin",
    "box-close": "grasp the lid and close the box with it",
    "button-press-topdown": "press the button from the top",
    "button-press-topdown-wall": "bypass the wall and press the button from the top",
    "button-press": "press the button",
    "button-press-wall": "bypass the wall and press the button",
    "coffee-button": "push the button on the coffee machine",
    "coffee-pull": "pull the mug from the coffee machine",
    "coffee-push": "push the mug under the coffee machine",
    "dial-turn": "rotate the dial 180 degrees",
    "disassemble": "pick the nut off the peg",
    "door-close": "close the door with a revolving joint",
    "door-lock": "lock the door by rotating the lock clockwise",
    "door-open": "open the door with a revolving joint",
    "door-unlock": "unlock the door by rotating the lock counter-clockwise",
    "hand-insert": "insert the gripper into the hole",
    "drawer-close": "push and close the drawer",
    "drawer-open": "open the drawer",
    "faucet-open": "rotate the faucet counter-clockwise",
    "faucet-close": "rotate the faucet clockwise",
    "hammer": "hammer the screw into the wall",
    "handle-press-side": "press the handle down sideways",
    "handle-press": "press the handle down",
    "handle-pull-side": "pull the handle up sideways",
    "handle-pull": "pull the handle up",
    "lever-pull": "pull the lever down 90 degrees",
    "pick-place-wall": "pick the puck, bypass the wall and place the puck at the goal",
    "pick-out-of-hole": "pick the puck out of the hole",
    "pick-place": "pick the puck and place it at the goal",
    "plate-slide": "slide the plate into the cabinet",
    "plate-slide-side": "slide the plate sideways into the cabinet",
    "plate-slide-back": "slide the plate out of the cabinet",
    "plate-slide-back-side": "slide the plate sideways out of the cabinet",
    "peg-insert-side": "insert the peg sideways into the hole",
    "peg-unplug-side": "unplug the peg sideways",
    "soccer": "kick the soccer ball into the goal",
    "stick-push": "grasp the stick and push the box with it",
    "stick-pull": "grasp the stick and pull the box with it",
    "push": "push the puck to the goal",
    "push-wall": "bypass the wall and push the puck to the goal",
    "push-back": "push the puck back to the goal",
    "reach": "reach the goal position",
    "reach-wall": "bypass the wall and reach the goal position",
    "shelf-place": "pick the puck and place it onto the shelf",
    "sweep-into": "sweep the puck into the hole",
    "sweep": "sweep the puck off the table",
    "window-open": "push the window open",
    "window-close": "push the window closed",
}

# Top-level bodies that belong to the table (the tray rim counts as table).
TABLE_BODIES = frozenset({"tablelink", "RetainingWall"})
ROBOT_ROOT = "base"
# Cameras whose raw image is rotated 180 degrees; [::-1, ::-1] makes them upright, not mirrored.
ROTATED_CAMERAS = frozenset({"corner", "corner2", "corner3", "corner4"})
CAMERAS: tuple[str, ...] = (
    "corner", "corner2", "corner3", "corner4", "topview", "behindGripper", "gripperPOV",
)  # fmt: skip


def canonical_task(name: str) -> str:
    """'button-press-v3' -> 'button-press'; names are kept without the version suffix."""
    return name.removesuffix("-v3")
