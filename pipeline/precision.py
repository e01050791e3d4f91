"""Whether bfloat16 autocast pays on the device a job runs on.

bfloat16 matrix products are fast only where the hardware has them: on a CPU, AVX-512 BF16 or
AMX; on a GPU, CUDA's bf16 support. Without them PyTorch computes each bf16 product in a
float32-accumulating loop, which ran the default slot-model step about 10x slower than plain
float32 on an AVX2-only CPU (docs/benchmarks.md). A `bf16` setting is therefore `true`,
`false`, or `auto`: bf16 where it is native, float32 elsewhere. Which precision ran, and why,
goes into the stage's metrics, since the two give different numbers.
"""

from __future__ import annotations

import sys
from typing import Literal

import torch

from pipeline.errors import InputError

Bf16Setting = bool | Literal["auto"]


def native_bf16(device: str = "cpu") -> bool:
    """True when `device` ("cpu" or "cuda[:i]") multiplies bfloat16 matrices in hardware."""
    kind = torch.device(device).type
    if kind == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if kind != "cpu":
        return False
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def use_bf16(
    setting: Bf16Setting, device: str = "cpu", what: str = "training", warn: bool = True
) -> bool:
    """Resolve a `bf16` setting on `device`: `auto` is bf16 where it is native; an explicit
    `true` without native support is kept, with a warning (unless `warn` is off) that it will
    be slow."""
    if setting == "auto":
        return native_bf16(device)
    if not isinstance(setting, bool):
        raise InputError(f"bf16 must be true, false or 'auto', got {setting!r}")
    if setting and warn and not native_bf16(device):
        print(
            f"warning: bf16 autocast for {what} on {cpu_capability(device)} without native "
            "bfloat16 (AVX-512 BF16, AMX or a bf16 GPU) runs several times slower than float32; "
            "`bf16: auto` picks float32 here",
            file=sys.stderr,
            flush=True,
        )
    return setting


def cpu_capability(device: str = "cpu") -> str:
    """What the metrics record about the hardware: the CPU's vector level, or the GPU's name."""
    if torch.device(device).type == "cuda" and torch.cuda.is_available():
        return torch.cuda.get_device_name(torch.device(device))
    flags = [
        name
        for name, present in (
            ("AVX-512 BF16", torch.cpu._is_avx512_bf16_supported()),
            ("AMX", torch.cpu._is_amx_tile_supported()),
        )
        if present
    ]
    return " + ".join([torch.backends.cpu.get_cpu_capability(), *flags])


def precision_record(setting: Bf16Setting, enabled: bool, device: str = "cpu") -> dict[str, str]:
    """The metrics' account of the precision: what was asked, what ran, on what."""
    return {
        "bf16_setting": str(setting).lower(),
        "precision": "bfloat16" if enabled else "float32",
        "hardware": cpu_capability(device),
    }
