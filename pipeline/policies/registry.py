"""The policy networks by name (`train.policy`): each with the config its checkpoint stores.

A network takes `(tokens, proprio, task)` -> (B, H, C, A) normalised chunks, has `loss(batch)`,
`fit_token_stats(tokens, frames)` and a `cfg` with `kind`, `history`, `chunk`, `action_dim`,
`ensemble_coeff` and `replan_every`; the train, evaluate and deploy stages use nothing else.
"""

from __future__ import annotations

from typing import Any

from torch import nn

from pipeline.policies.act import ActPolicy
from pipeline.policies.baku import BakuPolicy
from pipeline.policies.config import ActConfig, BakuConfig
from pipeline.registry import Registry

POLICIES: Registry[tuple[type, type[nn.Module]]] = Registry("policy")
POLICIES.add("baku", (BakuConfig, BakuPolicy))
POLICIES.add("act", (ActConfig, ActPolicy))


def build_policy(policy_type: str, config: dict[str, Any]) -> nn.Module:
    """The network `policy_type` from a checkpoint's `policy` config."""
    config_class, model_class = POLICIES.get(policy_type)
    return model_class(config_class(**config))


def policy_for(arch: BakuConfig | ActConfig) -> nn.Module:
    """A fresh network for the config `arch`."""
    for name in POLICIES:
        config_class, model_class = POLICIES.get(name)
        if type(arch) is config_class:
            return model_class(arch)
    raise TypeError(f"no policy is registered for {type(arch).__name__}")
