"""Every encoder the pipeline can build: the frame encoder families and the slot encoders.

`pipeline.encoders` holds the registry and the frame families; the slot encoders live with the slot
models (`pipeline.slots.encoders`) and register into the same registry. This module sits above both
packages and imports them, so every name is registered while neither package imports upwards.
"""

from __future__ import annotations

import pipeline.encoders.families  # noqa: F401  (registers the frame encoders)
import pipeline.slots.encoders  # noqa: F401  (registers the slot encoders)
from pipeline.encoders.base import ENCODERS, EncoderOptions, FrozenEncoder


def build_encoder(name: str, options: EncoderOptions | None = None) -> FrozenEncoder:
    """The registered encoder `name`, frozen and ready."""
    return ENCODERS.get(name)(options or EncoderOptions())


def encoder_names() -> tuple[str, ...]:
    """Every registered encoder, frame encoders first."""
    return ENCODERS.names()
