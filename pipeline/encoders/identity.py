"""Which encoder made a set of tokens: a fingerprint of its registered name, its preprocessing
(input size and the options that change tokens), its token shape and its weights' digest. Two
encoders whose tokens share a shape (Lite0 at 96 and at 128 px, say) have different fingerprints,
so a checkpoint, an exported dataset or a deployment can refuse the wrong one by it.
"""

from __future__ import annotations

from typing import Any

from pipeline.errors import InputError
from pipeline.storage import digest_json


def encoder_fingerprint(encoder: Any) -> str:
    """A sha256 over what makes `encoder`'s tokens what they are."""
    return digest_json(
        {
            "name": encoder.name,
            "kind": encoder.kind,
            "token_shape": list(encoder.token_shape),
            "preprocessing": encoder.preprocessing,
            "weights_sha256": encoder.weights_sha256,
        }
    )


def check_fingerprint(trained_on: str, encoder: Any, where: str) -> None:
    """Refuse `encoder` unless its fingerprint is `trained_on` (`where` names the policy)."""
    found = encoder_fingerprint(encoder)
    if trained_on and found != trained_on:
        raise InputError(
            f"{where} was trained on tokens of encoder fingerprint {trained_on[:12]}; "
            f"{encoder.name} (preprocessing {encoder.preprocessing}) has {found[:12]}: "
            "another encoder, input size or weights"
        )
