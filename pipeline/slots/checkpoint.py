"""Build a slot model from its config, and save / load it as a checkpoint folder.

A checkpoint folder holds `model.safetensors` (every parameter and buffer, float32) and
`config.json` (the `PretrainConfig`, the feature shape, and the backbone it was trained on), so
that the slot encoders can rebuild exactly the model and the frozen backbone in front of it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from torch import nn

from pipeline.errors import InputError, MissingInputError
from pipeline.mapping import from_mapping, to_mapping
from pipeline.slots.config import PretrainConfig, SlotArch
from pipeline.slots.dinosaur import Dinosaur
from pipeline.slots.videosaur import Videosaur

WEIGHTS, CONFIG = "model.safetensors", "config.json"
FORMAT = "manirep.slots/1"


def build_model(cfg: SlotArch, feat_dim: int, n_patches: int) -> Dinosaur | Videosaur:
    """The slot model `cfg.model` over (N = n_patches, D = feat_dim) features, untrained."""
    model = Videosaur if cfg.model == "videosaur" else Dinosaur
    return model(cfg, feat_dim, n_patches)


def save_checkpoint(
    model: nn.Module, cfg: PretrainConfig, backbone: dict[str, Any], folder: Path
) -> Path:
    """Write `model.safetensors` and `config.json` into `folder`; returns the weights path."""
    from safetensors.torch import save_file

    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().float().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(folder / WEIGHTS), metadata={"format": FORMAT})
    meta = {
        "format": FORMAT,
        "pretrain": to_mapping(cfg),
        "feat_dim": model.feat_dim,
        "n_patches": model.n_patches,
        "backbone": backbone,
    }
    (folder / CONFIG).write_text(json.dumps(meta, indent=2) + "\n")
    return folder / WEIGHTS


def read_meta(folder: Path) -> dict[str, Any]:
    """The checkpoint's `config.json`; refuses other formats."""
    path = Path(folder) / CONFIG
    if not path.is_file():
        raise MissingInputError(
            f"{folder} is not a slot checkpoint: no {CONFIG}; run `manirep pretrain`"
        )
    meta = json.loads(path.read_text())
    if meta.get("format") != FORMAT:
        raise InputError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    return meta


def load_checkpoint(
    folder: str | Path,
) -> tuple[Dinosaur | Videosaur, PretrainConfig, dict[str, Any]]:
    """Rebuild the model of a checkpoint folder (eval mode) with its config and metadata."""
    from safetensors.torch import load_file

    folder = Path(folder)
    meta = read_meta(folder)
    cfg = from_mapping(PretrainConfig, meta["pretrain"], where=str(folder / CONFIG))
    model = build_model(cfg, meta["feat_dim"], meta["n_patches"])
    model.load_state_dict(load_file(str(folder / WEIGHTS)), strict=True)
    return model.eval(), cfg, meta
