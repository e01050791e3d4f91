"""manirep's ACT over frozen feature tokens, as a LeRobot policy plugin (`manirep_act`).

LeRobot imports this package at the start of `lerobot-train`, `lerobot-rollout` and the others.
Importing it registers `--policy.type=manirep_act`, the processor step that runs the frozen
encoder on a robot's frames (`manirep_encode_images`, saved with a policy trained with
`--policy.encoder`), and `--robot.type=manirep_replay`, a robot that replays one recorded episode
of a demo store (a dry run with no arm).
"""

import pipeline.deploy.replay  # noqa: F401  (registers the manirep_replay robot)
from lerobot_policy_manirep import processor_manirep_act  # noqa: F401  (its processor step)
from lerobot_policy_manirep.configuration_manirep_act import ManirepActConfig

__all__ = ["ManirepActConfig"]
