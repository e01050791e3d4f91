"""Start-up hook for traced stage runs: which `pipeline/` modules a process imported, which `data/`
paths it read.

Python imports `sitecustomize` at start-up when this folder is on PYTHONPATH. With
`MANIREP_TRACE_DIR` set, each process writes `<pid>.json` there when it exits:
{"argv": [...], "modules": ["pipeline/x.py", ...], "reads": ["data/...", ...]}.
"""

from __future__ import annotations

import atexit
import json
import os
import sys

_OUT = os.environ.get("MANIREP_TRACE_DIR")
_READS: set[str] = set()


def _is_read(mode: object, flags: object) -> bool:
    if isinstance(mode, str):
        return "r" in mode or "+" in mode
    return isinstance(flags, int) and (flags & os.O_ACCMODE) != os.O_WRONLY


def _audit(event: str, args: tuple) -> None:
    if event == "open":
        path, mode, flags = args
        if _is_path(path) and _is_read(mode, flags):
            _READS.add(os.fsdecode(path))
    elif event in ("os.scandir", "os.listdir") and args and _is_path(args[0]):
        _READS.add(os.fsdecode(args[0]))


def _is_path(path: object) -> bool:
    """A file name (not a file descriptor, not None)."""
    return isinstance(path, str | bytes | os.PathLike)


def _relative(path: str, root: str) -> str | None:
    full = os.path.abspath(path)
    return os.path.relpath(full, root) if full.startswith(root + os.sep) else None


def _write() -> None:
    cwd = os.getcwd()
    package = sys.modules.get("pipeline")
    modules: list[str] = []
    if package is not None and getattr(package, "__file__", None):
        root = os.path.dirname(os.path.dirname(os.path.abspath(package.__file__)))
        for module in list(sys.modules.values()):
            path = _relative(getattr(module, "__file__", None) or "", root)
            if path and path.startswith("pipeline" + os.sep):
                modules.append(path)
    reads = {_relative(p, cwd) for p in _READS}
    record = {
        "argv": sys.argv,
        "modules": sorted(modules),
        "reads": sorted(p for p in reads if p and p.split(os.sep)[0] == "data"),
    }
    with open(os.path.join(_OUT, f"{os.getpid()}.json"), "w") as f:
        json.dump(record, f)


if _OUT:
    sys.addaudithook(_audit)
    atexit.register(_write)
