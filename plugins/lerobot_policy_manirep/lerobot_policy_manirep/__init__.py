"""manirep's ACT over frozen feature tokens, as a LeRobot policy plugin (`manirep_act`).

LeRobot imports this package at the start of `lerobot-train`, `lerobot-eval` and the others;
importing the configuration registers `--policy.type=manirep_act`.
"""

from lerobot_policy_manirep.configuration_manirep_act import ManirepActConfig

__all__ = ["ManirepActConfig"]
