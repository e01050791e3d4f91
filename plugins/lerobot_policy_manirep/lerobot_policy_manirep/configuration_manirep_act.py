"""`manirep_act`: LeRobot's ACT settings, reading `observation.features.<camera>` token columns.

A LeRobot dataset written by `manirep export lerobot STORE --features FEATURES` carries one
(N, D) float column per camera: a frozen encoder's global vector (N = 1), patch grid or slots.
The policy reads those instead of images, with the episode's task string as a sentence embedding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lerobot.configs import FeatureType, PreTrainedConfig
from lerobot.policies.act.configuration_act import ACTConfig

FEATURE_PREFIX = "observation.features."
TOKEN_KINDS = ("auto", "global", "dense", "slots")


@PreTrainedConfig.register_subclass("manirep_act")
@dataclass
class ManirepActConfig(ACTConfig):
    """ACT's settings (chunk_size, n_action_steps, dim_model, use_vae, kl_weight, ...) plus how to
    read the token columns. The defaults are LeRobot's ACT, as the study used it."""

    token_kind: str = "auto"
    """global | dense | slots; auto: N = 1 is global, a square N > 1 dense, any other N slots."""
    text_model: str = "all-MiniLM-L6-v2"
    """Sentence embedding model of the task strings (any Hugging Face text model)."""
    encoder: str = ""
    """The manirep encoder (`manirep encoders`) that made the token columns. Set, the
    preprocessor runs it on `observation.images.<camera>` wherever a camera's tokens are missing,
    so `lerobot-rollout` drives the policy from a robot's frames; "" reads the columns only."""
    encoder_image_size: int = 0
    """That encoder's input size, as at encoding (`encoders.<name>.image_size`); 0: its default."""
    encoder_checkpoint: str = ""
    """A slot model's checkpoint folder (data/models/slots/<name>), when `encoder` is one."""
    encoder_fingerprint: str = ""
    """The token columns' encoder fingerprint (`encoder.fingerprint` in the exported dataset's
    meta/manirep.json): the encoder built from `encoder` must have it; "" takes the built one's."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.token_kind not in TOKEN_KINDS:
            raise ValueError(
                f"token_kind must be one of {list(TOKEN_KINDS)}, got {self.token_kind!r}"
            )

    @property
    def token_features(self) -> dict:
        """The token columns among the inputs, in camera-name order."""
        inputs = self.input_features or {}
        return {k: inputs[k] for k in sorted(inputs) if k.startswith(FEATURE_PREFIX)}

    def kind_of(self, tokens: int) -> str:
        """The token kind of N tokens per view."""
        if self.token_kind != "auto":
            return self.token_kind
        if tokens == 1:
            return "global"
        return "dense" if math.isqrt(tokens) ** 2 == tokens else "slots"

    def validate_features(self) -> None:
        features = self.token_features
        if not features:
            have = sorted(self.input_features or {})
            raise ValueError(
                f"manirep_act reads {FEATURE_PREFIX}<camera> columns (write them with "
                f"`manirep export lerobot --features`); the dataset has {have}"
            )
        shapes = {tuple(f.shape) for f in features.values()}
        if len(shapes) != 1 or len(next(iter(shapes))) != 2:
            raise ValueError(f"token columns must all be (N, D); got {sorted(shapes)}")
        if self.robot_state_feature is None or self.action_feature is None:
            raise ValueError("manirep_act needs observation.state and action features")
        for key, feature in features.items():
            if feature.type is not FeatureType.STATE:
                raise ValueError(f"{key} should be a plain float column, got {feature.type}")
