"""Batch norms folded into the convolutions before them, for a frozen network in eval mode.

A frozen network's batch norm is a fixed per-channel affine map, so it can live in the weights of
the convolution that feeds it (torch's `fuse_conv_bn_eval`). The outputs stay the same up to
float rounding, and a forward pass skips one full read and write of every feature map: a
quarter of EfficientNet-Lite0's CPU time at 128 px. A norm that carries an activation (timm's
`BatchNormAct2d`) keeps the activation.
"""

from __future__ import annotations

from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval


def _after_the_norm(norm: nn.BatchNorm2d) -> nn.Module:
    """What is left of `norm` once its affine map moved into the convolution: timm's
    `BatchNormAct2d` applies its dropout and activation after the norm; a plain one, nothing."""
    drop, act = getattr(norm, "drop", None), getattr(norm, "act", None)
    parts = [m for m in (drop, act) if m is not None and not isinstance(m, nn.Identity)]
    return nn.Sequential(*parts) if parts else nn.Identity()


def fold_batch_norms(module: nn.Module) -> int:
    """Fold each `BatchNorm2d` into the `Conv2d` registered just before it in the same parent,
    in place; returns how many were folded. Only for networks whose forward applies each such
    pair in that order with nothing in between (timm's EfficientNets and ResNets do; the
    encoder's tests compare the outputs before and after)."""
    if module.training:
        raise ValueError("fold_batch_norms needs a network in eval mode (frozen running stats)")
    folded = 0
    for parent in list(module.modules()):
        children = list(parent.named_children())
        for (conv_name, conv), (norm_name, norm) in zip(children, children[1:], strict=False):
            if isinstance(conv, nn.Conv2d) and isinstance(norm, nn.BatchNorm2d):
                setattr(parent, conv_name, fuse_conv_bn_eval(conv, norm))
                setattr(parent, norm_name, _after_the_norm(norm))
                folded += 1
    return folded
