"""Checkpoint files read with `torch.load(weights_only=True)`: tensors and plain containers only.

A file that pickles any class beyond those (and beyond the short allow-list its caller names) is
refused with an `InputError` that names the file and the class, instead of running that class's
code. The allow-lists below are the only extra classes the project accepts, each for one kind of
released file; the project's own files need none (see `plain_state`).
"""

from __future__ import annotations

import argparse
import pickle
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.errors import InputError

# MAE-style training checkpoints (VC-1's `vc1_vitb.pth`): MAE's `save_model` stores the script's
# argparse arguments next to the weights, as `ckpt["args"]`.
MAE_ALLOW: tuple[type, ...] = (argparse.Namespace,)

_GLOBAL = re.compile(r"GLOBAL ([\w.]+)")


def load_checkpoint_file(path: str | Path, allow: Sequence[type] = ()) -> Any:
    """The object in a `torch.save` file, read on the CPU with `weights_only=True`.

    `allow` adds classes to what torch's restricted unpickler rebuilds; a file that needs any
    other class raises `InputError` naming it.
    """
    try:
        with torch.serialization.safe_globals(list(allow)):
            return torch.load(str(path), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        found = _GLOBAL.search(str(error))
        allowed = ", ".join(["tensors", "plain containers"] + [_name(c) for c in allow])
        if found is None:
            raise InputError(
                f"{path} is not a plain checkpoint (torch's weights-only reader refused it); "
                "the file is not trusted, so it was not loaded"
            ) from error
        raise InputError(
            f"{path} wants the class {found[1]}, which is outside the allow-list ({allowed}); "
            "the file is not trusted, so it was not loaded"
        ) from error


def plain_state(value: Any) -> Any:
    """`value` with numpy scalars turned into Python numbers and numpy arrays into tensors, so
    that `torch.load(weights_only=True)` reads it back with no allow-list."""
    if isinstance(value, dict):
        return {k: plain_state(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        items = [plain_state(v) for v in value]
        return items if isinstance(value, list) else tuple(items)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.array(value))
    return value


def _name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"
