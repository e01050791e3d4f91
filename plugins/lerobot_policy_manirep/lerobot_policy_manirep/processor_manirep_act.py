"""Pre- and post-processing as LeRobot's ACT: mean/std normalisation of the state, the token
columns and the action from the dataset's statistics, device placement, unnormalised outputs."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import make_default_pre_post_processors

from lerobot_policy_manirep.configuration_manirep_act import ManirepActConfig


def make_manirep_act_pre_post_processors(
    config: ManirepActConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None
) -> tuple[Any, Any]:
    """The pipelines LeRobot's ACT uses, over this policy's features."""
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
