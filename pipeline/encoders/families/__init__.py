"""Encoder families; importing this package registers every one of them."""

from pipeline.encoders.families import (  # noqa: F401
    dinov2,
    efficientnet_lite0,
    r3m,
    resnet,
    slots,
    theia,
    vc1,
)
