"""Pre- and post-processing as LeRobot's ACT: mean/std normalisation of the state, the token
columns and the action from the dataset's statistics, device placement, unnormalised outputs;
with `encoder` set, the frozen encoder first, turning a robot's frames into the token columns.
Shape legend: B batch, C channels, H x W frames, N tokens, D dim.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from lerobot.configs import PipelineFeatureType, PolicyFeature
from lerobot.processor import ObservationProcessorStep, ProcessorStepRegistry
from lerobot.processor.factory import (
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)

from lerobot_policy_manirep.configuration_manirep_act import FEATURE_PREFIX, ManirepActConfig

IMAGE_PREFIX = "observation.images."


@ProcessorStepRegistry.register(name="manirep_encode_images")
@dataclass
class EncodeImagesStep(ObservationProcessorStep):
    """The frozen encoder the policy was trained on, run on `observation.images.<camera>` where
    `observation.features.<camera>` is missing (a robot's frames at rollout). Where the tokens are
    there (training batches read the dataset's columns) it changes nothing."""

    encoder: str = ""
    image_size: int = 0
    checkpoint: str = ""
    cameras: list[str] = field(default_factory=list)
    token_shape: list[int] = field(default_factory=list)  # (N, D) the policy was trained on
    fingerprint: str = ""  # the encoder's (pipeline.encoders.identity); '' is taken at training

    def __post_init__(self) -> None:
        from pipeline.encoders.base import EncoderOptions, warm_up
        from pipeline.encoders.identity import encoder_fingerprint
        from pipeline.zoo import build_encoder

        extra = {"checkpoint": self.checkpoint} if self.checkpoint else {}
        options = EncoderOptions(image_size=self.image_size or None, extra=extra)
        self._frozen = build_encoder(self.encoder, options)
        if list(self._frozen.token_shape) != list(self.token_shape):
            raise ValueError(f"the policy was trained on tokens of shape {list(self.token_shape)}; "
                             f"{self.encoder} gives {list(self._frozen.token_shape)}")  # fmt: skip
        found = encoder_fingerprint(self._frozen)
        if self.fingerprint and found != self.fingerprint:
            raise ValueError(f"the policy was trained on tokens of encoder fingerprint "
                             f"{self.fingerprint[:12]}; {self.encoder} built here has "
                             f"{found[:12]} (other options, weights or checkpoint)")  # fmt: skip
        self.fingerprint = found  # saved with the policy: checked wherever it is loaded
        warm_up(self._frozen)  # the robot's first frame is not kept waiting
        self._frozen.reset(len(self.cameras))

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        for stream, camera in enumerate(self.cameras):
            tokens, image = FEATURE_PREFIX + camera, IMAGE_PREFIX + camera
            if tokens in observation:
                continue
            if image not in observation:
                raise ValueError(f"the policy reads camera {camera!r}: neither {tokens} nor "
                                 f"{image} came in (keys: {sorted(observation)})")  # fmt: skip
            frames = as_uint8_frames(observation[image])  # (B, H, W, 3)
            streams = [stream] if len(frames) == 1 else None
            encoded = self._frozen.encode(frames, None, streams)  # (B, N, D)
            device = getattr(observation[image], "device", "cpu")
            observation[tokens] = torch.from_numpy(encoded).to(device)
        return observation

    def reset(self) -> None:
        self._frozen.reset(len(self.cameras))

    def get_config(self) -> dict[str, Any]:
        return {"encoder": self.encoder, "image_size": self.image_size,
                "checkpoint": self.checkpoint, "cameras": list(self.cameras),
                "token_shape": list(self.token_shape), "fingerprint": self.fingerprint}  # fmt: skip

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def as_uint8_frames(image: torch.Tensor | np.ndarray) -> np.ndarray:
    """A camera's frames as the encoders take them: (B, C, H, W) floats in [0, 1] (LeRobot's
    layout) or (B, H, W, 3) uint8 -> (B, H, W, 3) uint8."""
    array = image.detach().cpu().numpy() if isinstance(image, torch.Tensor) else np.asarray(image)
    if array.ndim == 3:
        array = array[None]
    if array.dtype == np.uint8:
        return array if array.shape[-1] == 3 else array.transpose(0, 2, 3, 1)
    return np.clip(np.rint(array.transpose(0, 2, 3, 1) * 255.0), 0, 255).astype(np.uint8)


def make_manirep_act_pre_post_processors(
    config: ManirepActConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None
) -> tuple[Any, Any]:
    """The pipelines LeRobot's ACT uses, over this policy's features; with `config.encoder`, the
    encoder step after batching, before the token columns are normalised."""
    steps = make_default_policy_processor_steps(config, dataset_stats,
                                                normalizer_device=config.device)  # fmt: skip
    encode = []
    if config.encoder:
        features = config.token_features
        cameras = [key.removeprefix(FEATURE_PREFIX) for key in features]
        shape = list(next(iter(features.values())).shape)
        encode = [EncodeImagesStep(config.encoder, config.encoder_image_size,
                                   config.encoder_checkpoint, cameras, shape,
                                   config.encoder_fingerprint)]  # fmt: skip
    inputs = [steps.rename_observations, steps.add_batch_dim, *encode, steps.to_device]
    return make_policy_processor_pipelines(
        input_steps=[*inputs, steps.normalize], output_steps=[steps.unnormalize, steps.to_cpu]
    )
