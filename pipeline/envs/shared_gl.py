"""One GL context per process and thread, shared by every renderer built through `make_renderer`.

`mujoco.Renderer` makes a fresh GL context per instance. In software GL (llvmpipe) the first
`MjrContext` in a fresh context costs about 0.25 s more than later ones in the same context, and
evaluation rebuilds its envs for every condition's scene draws. Renderers made here borrow the
thread's context instead; each keeps its own `MjrContext` (offscreen buffer, textures, meshes),
so the pixels are those of separate contexts. MuJoCo binds a renderer's offscreen buffer only
when it is built, so in a shared context each render binds its own again.
"""

from __future__ import annotations

import os
import threading

import mujoco
import numpy as np
from mujoco import gl_context

_OFFSCREEN = int(mujoco.mjtFramebuffer.mjFB_OFFSCREEN)
_FACTORY = gl_context.GLContext  # the backend's class (egl, osmesa, glfw); None with GL off
_contexts: dict[tuple[int, int], object] = {}  # (pid, thread id) -> that thread's GL context
_building = threading.Lock()  # `GLContext` is swapped while a renderer is built


class _BorrowedContext:
    """The handle a renderer holds: makes the shared context current, never frees it."""

    def __init__(self, context: object) -> None:
        self._context = context

    def make_current(self) -> None:
        self._context.make_current()

    def free(self) -> None:
        """The shared context outlives every renderer that borrowed it."""


def thread_context(width: int, height: int) -> object | None:
    """This process and thread's shared GL context, made on first use; None where GL is off
    (`MUJOCO_GL=disable`). Keyed by process id too, though EGL fails in a forked child either
    way (the evaluate stage spawns its workers). The size matters only for window-backed
    contexts (glfw, osmesa); renders go to MuJoCo's offscreen buffer, sized by the model."""
    if _FACTORY is None:
        return None
    key = (os.getpid(), threading.get_ident())
    if key not in _contexts:
        _contexts[key] = _FACTORY(width, height)
    return _contexts[key]


def make_current() -> None:
    """Make the thread's shared context current, if it has one (before freeing a renderer's
    `MjrContext`)."""
    context = _contexts.get((os.getpid(), threading.get_ident()))
    if context is not None:
        context.make_current()


class SharedContextRenderer(mujoco.Renderer):
    """A `mujoco.Renderer` that draws into its own offscreen buffer in a shared GL context."""

    def render(self, *, out: np.ndarray | None = None) -> np.ndarray:
        """As `mujoco.Renderer.render`, after binding this renderer's offscreen buffer (another
        renderer in the same context may have bound its own since)."""
        if self._mjr_context is not None:
            self._gl_context.make_current()
            mujoco.mjr_setBuffer(_OFFSCREEN, self._mjr_context)
        return super().render(out=out)


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A renderer drawing in the thread's shared GL context (a plain `mujoco.Renderer` where GL
    is off)."""
    shared = thread_context(width, height)
    if shared is None:
        return mujoco.Renderer(model, height, width)
    with _building:
        gl_context.GLContext = lambda _w, _h: _BorrowedContext(shared)
        try:
            return SharedContextRenderer(model, height, width)
        finally:
            gl_context.GLContext = _FACTORY
