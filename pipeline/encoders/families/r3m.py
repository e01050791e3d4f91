"""R3M (Nair et al. 2022) ResNet-50: a global 2048-d vector trained on Ego4D video and language.

Weights: the released `model.pt` under `~/.r3m/r3m_50/`; the convnet's keys are
`module.convnet.*` inside `ckpt['r3m']`. R3M resizes to 256, crops 224, and normalises with
ImageNet statistics inside its forward; that is reproduced here.
"""

from __future__ import annotations

import torch

from pipeline.encoders.base import ENCODERS, EncoderOptions
from pipeline.encoders.families.resnet import PREPROCESS, Pool, ResNetTrunk, resnet50_trunk
from pipeline.encoders.safe_load import load_checkpoint_file
from pipeline.encoders.torch_encoder import TorchEncoder
from pipeline.encoders.weights import WeightSource, resolve_weights, sha256_file
from pipeline.errors import InputError

SOURCE = WeightSource(
    label="R3M ResNet-50",
    filename="model.pt",
    local_dirs=("~/.r3m/r3m_50",),
    fetch="pip install git+https://github.com/facebookresearch/r3m && "
    "python -c \"import r3m; r3m.load_r3m('resnet50')\"",
)
PREFIX = "module.convnet."


def r3m_state_dict(path: str) -> dict[str, torch.Tensor]:
    """The convnet's state dict (torchvision key names) out of an R3M checkpoint."""
    ckpt = load_checkpoint_file(path)  # {"r3m": state dict[, "global_step": int]}
    if "r3m" not in ckpt:
        raise InputError(f"{path} is not an R3M checkpoint (no 'r3m' key; has {sorted(ckpt)[:5]})")
    convnet = {k[len(PREFIX) :]: v for k, v in ckpt["r3m"].items() if k.startswith(PREFIX)}
    if not convnet:
        raise InputError(f"{path}: no '{PREFIX}*' keys in ckpt['r3m']")
    fc = {k for k in convnet if k.startswith("fc.")}
    return {k: v for k, v in convnet.items() if k not in fc}


def r3m_trunk(state: dict[str, torch.Tensor]) -> ResNetTrunk:
    """torchvision's ResNet-50 without its classifier, with R3M's convnet loaded strictly."""
    import torchvision

    model = torchvision.models.resnet50(weights=None)
    model.fc = torch.nn.Identity()
    model.load_state_dict(state, strict=True)
    return ResNetTrunk(model)


@ENCODERS.register("r3m_resnet50")
def r3m_resnet50(options: EncoderOptions) -> TorchEncoder:
    """Global: R3M's 2048-d embedding."""
    if options.random_init:
        trunk, sha = resnet50_trunk(None), "random-init"
    else:
        path = resolve_weights(SOURCE, options.weights)
        trunk, sha = r3m_trunk(r3m_state_dict(str(path))), sha256_file(path)
    return TorchEncoder(
        "r3m_resnet50", "global", (1, 2048), Pool(trunk), PREPROCESS, sha, options.dtype
    )
