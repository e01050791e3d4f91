"""A stand-in for a training step that is interrupted, for the resume tests."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def interrupt_after(real: Callable[..., Any], calls: int) -> Callable[..., Any]:
    """`real`, except that call number `calls` + 1 raises KeyboardInterrupt (a Ctrl-C)."""
    made = {"n": 0}

    def wrapped(*args: Any) -> Any:
        made["n"] += 1
        if made["n"] > calls:
            raise KeyboardInterrupt
        return real(*args)

    return wrapped
