"""Weight resolution, in one place: explicit path, installed package, local caches, download.

Order: an explicit local path; a file shipped in a PyPI package; the local caches (torch hub's
`$TORCH_HOME/hub/checkpoints`, the Hugging Face hub cache, family folders such as `~/.r3m`); a
download when the hub is reachable. Otherwise, within seconds, an error that names the expected
file, where it was looked for, and the command that fetches it.
"""

from __future__ import annotations

import hashlib
import os
import socket
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from pipeline.errors import WeightsNotFound


@dataclass(frozen=True)
class WeightSource:
    """Where the weights of one encoder may be found."""

    label: str  # e.g. "DINOv2 ViT-B/14 (LVD-142M)"
    filename: str  # the file's name in its cache or repository
    fetch: str  # a command that fetches the file
    hf_repo: str | None = None  # Hugging Face repo id holding `filename`
    url: str | None = None  # direct URL (torch hub caches it under its basename)
    local_dirs: tuple[str, ...] = ()  # extra folders, `~` expanded
    package_file: Callable[[], Path] | None = None  # a PyPI package that ships the file


def torch_hub_dir() -> Path:
    """torch hub's checkpoint cache folder."""
    home = os.environ.get("TORCH_HOME") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "torch"
    )
    return Path(home) / "hub" / "checkpoints"


def hub_offline() -> bool:
    """True when the Hugging Face hub must not be contacted, or cannot be reached quickly."""
    if os.environ.get("HF_HUB_OFFLINE", "0").lower() in ("1", "true", "yes"):
        return True
    return not _reachable("huggingface.co", 443)


def _reachable(host: str, port: int, timeout: float = 3.0) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def _cached(source: WeightSource) -> tuple[Path | None, list[str]]:
    looked: list[str] = []
    if source.package_file is not None:
        try:
            path = Path(source.package_file())
            looked.append(str(path))
            if path.is_file():
                return path, looked
        except ImportError:
            looked.append("(the PyPI package that ships it is not installed)")
    candidates = [torch_hub_dir() / source.filename]
    candidates += [Path(d).expanduser() / source.filename for d in source.local_dirs]
    for path in candidates:
        looked.append(str(path))
        if path.is_file():
            return path, looked
    if source.hf_repo is not None:
        from huggingface_hub import try_to_load_from_cache

        hit = try_to_load_from_cache(source.hf_repo, source.filename)
        looked.append(f"Hugging Face cache of {source.hf_repo}/{source.filename}")
        if isinstance(hit, str) and os.path.isfile(hit):
            return Path(hit), looked
    return None, looked


def _download(source: WeightSource) -> Path:
    if source.hf_repo is not None:
        from huggingface_hub import hf_hub_download

        return Path(hf_hub_download(source.hf_repo, source.filename))
    if source.url is not None:
        import torch.hub

        target = torch_hub_dir() / source.filename
        target.parent.mkdir(parents=True, exist_ok=True)
        torch.hub.download_url_to_file(source.url, str(target), progress=True)
        return target
    raise WeightsNotFound(f"{source.label}: no download location is known")


def resolve_weights(source: WeightSource, explicit: str | Path | None = None) -> Path:
    """The local path of `source`'s weights, fetching them only when the hub is reachable."""
    if explicit is not None:
        path = Path(explicit).expanduser()
        if not path.is_file():
            raise WeightsNotFound(f"{source.label}: weights file {path} does not exist")
        return path
    path, looked = _cached(source)
    if path is not None:
        return path
    if not hub_offline() and (source.hf_repo or source.url):
        return _download(source)
    raise WeightsNotFound(
        f"{source.label}: weights file {source.filename!r} not found (offline). Looked in: "
        + "; ".join(looked)
        + f". Fetch it on a machine with network access with: {source.fetch} "
        "(or pass an explicit path in the encoder's `weights` option)"
    )


@cache
def _sha256_cached(path: str, size: int, mtime: float) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256_file(path: str | Path) -> str:
    """sha256 of a file (memoised per path, size and modification time)."""
    stat = os.stat(path)
    return _sha256_cached(str(path), stat.st_size, stat.st_mtime)
