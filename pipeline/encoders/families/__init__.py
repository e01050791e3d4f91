"""Frame encoder families; importing this package registers every one of them.

The slot encoders register from `pipeline.slots.encoders`; `pipeline.zoo` imports both.
"""

from pipeline.encoders.families import (  # noqa: F401
    dino,
    dinov2,
    efficientnet_lite0,
    r3m,
    resnet,
    theia,
    vc1,
)
