"""Resume checkpoints of slot pretraining: what the training loop needs to go on exactly.

Every `checkpoint_every` steps (and at the end of each phase) the loop writes
`<out>/../.<name>.resume/state.pt`, through a temporary name and `os.replace`: the model, its
weight average if the run keeps one, optimiser and schedule state, the phase and step, every RNG
the loop draws from (torch, numpy, Python `random`, each clip sampler's generator, which also
picks the crop views; the crop boxes are a pure function of their seed), the curve rows so far,
and a fingerprint of the config and the feature cache. A run that finds a checkpoint with its own
fingerprint goes on from it and ends with the same weights and curves as a run that was never
stopped; one with another fingerprint starts over and says so. `torch.load(path,
weights_only=True)` reads it (tensors, numbers, strings, lists, dicts).
"""

from __future__ import annotations

import os
import random
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from pipeline.mapping import to_mapping
from pipeline.slots.config import PretrainConfig
from pipeline.slots.data import ClipSampler
from pipeline.storage import digest_json

STATE = "state.pt"
FORMAT = "manirep.slots-resume/1"

Rows = list[dict[str, float]]


def resume_folder(out: Path) -> Path:
    """The hidden folder beside the output folder `out` that holds its resume checkpoint."""
    return out.parent / f".{out.name}.resume"


def run_fingerprint(cfg: PretrainConfig, cache_key: str) -> str:
    """What the training depends on: the config (less `checkpoint_every` and the launcher, which
    change how, not what, it computes) and the cache key."""
    settings = to_mapping(cfg)
    for how in ("checkpoint_every", "launcher", "nproc"):
        settings.pop(how)
    return digest_json({"format": FORMAT, "config": settings, "cache": cache_key})


def plain(value: Any) -> Any:
    """`value` with numpy scalars as Python numbers and numpy arrays as tensors, so that it loads
    with `weights_only=True` (a numpy learning rate puts numpy scalars in the optimiser state)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(plain(v) for v in value)
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value)
    return value


def rng_state(samplers: list[ClipSampler]) -> dict[str, Any]:
    """The torch, numpy, Python and sampler RNG states, as plain lists, dicts and tensors."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, internal, python_gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": [kind, keys.tolist(), int(pos), int(has_gauss), float(gauss)],
        "python": [version, list(internal), python_gauss],
        "samplers": [s.rng.bit_generator.state for s in samplers],
    }


def set_rng_state(state: dict[str, Any], samplers: list[ClipSampler]) -> None:
    """Restore what `rng_state` saved."""
    torch.set_rng_state(state["torch"])
    kind, keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((kind, np.array(keys, dtype=np.uint32), pos, has_gauss, gauss))
    version, internal, python_gauss = state["python"]
    random.setstate((version, tuple(internal), python_gauss))
    for sampler, saved in zip(samplers, state["samplers"], strict=True):
        sampler.rng.bit_generator.state = saved


class ResumeCheckpoint:
    """The resume checkpoint of one pretraining run, in `folder`, for runs of `fingerprint`.

    Training runs in phases (VIDEOSAUR's image phase, then its clips; one phase otherwise), each
    with its own optimiser; the checkpoint holds the current phase's state and every phase's
    curve rows so far."""

    def __init__(self, folder: Path, fingerprint: str, samplers: list[ClipSampler]) -> None:
        self.folder, self.path = folder, folder / STATE
        self.fingerprint, self.samplers = fingerprint, samplers
        self.saved = self._read()
        self.curves: list[Rows] = list(self.saved["curves"]) if self.saved else []

    def _read(self) -> dict[str, Any] | None:
        if not self.path.is_file():
            return None
        try:
            state = torch.load(self.path, weights_only=True)
        except Exception as error:  # a file no run of this version wrote: start over
            _say(f"cannot read the resume checkpoint {self.path} ({error}); starting over")
            return None
        if state.get("format") != FORMAT or state.get("fingerprint") != self.fingerprint:
            _say(
                f"the resume checkpoint {self.path} was made by another config or feature cache; "
                "starting over"
            )
            return None
        _say(f"resuming from {self.path}: phase {state['phase']}, step {state['step']}")
        return state

    def restore(
        self,
        phase: int,
        steps: int,
        model: nn.Module,
        optimizer: torch.optim.Optimizer,
        schedule: torch.optim.lr_scheduler.LRScheduler,
        average: nn.Module | None = None,
    ) -> tuple[int, Rows, Rows]:
        """(step, curve rows, log window) to go on from in `phase` of `steps` steps. A checkpoint
        of this phase is loaded into the model, optimiser, schedule and every RNG; one of a later
        phase marks this phase done (its final state comes with the later one)."""
        saved = self.saved
        if saved is None or saved["phase"] < phase:
            return 0, [], []
        if saved["phase"] > phase:
            return steps, list(self.curves[phase]), []
        model.load_state_dict(saved["model"])
        optimizer.load_state_dict(saved["optimizer"])
        schedule.load_state_dict(saved["scheduler"])
        if average is not None:
            average.load_state_dict(saved["average"])
        set_rng_state(saved["rng"], self.samplers)
        return int(saved["step"]), list(self.curves[phase]), list(saved["window"])

    def save(
        self,
        phase: int,
        step: int,
        model: nn.Module,
        optimizer: torch.optim.Optimizer,
        schedule: torch.optim.lr_scheduler.LRScheduler,
        curve: Rows,
        window: Rows,
        average: nn.Module | None = None,
    ) -> None:
        """Write the state after `step` steps of `phase` (temporary name, then `os.replace`)."""
        self.curves = [*self.curves[:phase], list(curve)]
        state = {
            "format": FORMAT,
            "fingerprint": self.fingerprint,
            "phase": phase,
            "step": step,
            "curves": self.curves,
            "window": list(window),
            "model": model.state_dict(),
            "optimizer": optimizer.state_dict(),
            "scheduler": schedule.state_dict(),
            "rng": rng_state(self.samplers),
        }
        if average is not None:
            state["average"] = average.state_dict()
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = self.folder / f"{STATE}.{os.getpid()}.tmp"
        torch.save(plain(state), tmp)
        os.replace(tmp, self.path)

    def remove(self) -> None:
        """Delete the checkpoint folder (the run is complete)."""
        shutil.rmtree(self.folder, ignore_errors=True)


def _say(message: str) -> None:
    print(f"pretrain: {message}", file=sys.stderr, flush=True)
