"""Offscreen OpenGL backend choice: EGL by default, OSMesa where asked, and one-line errors.

MuJoCo reads ``MUJOCO_GL`` when it is first imported, so this module must be imported
before ``mujoco`` (``airsim/__init__.py`` does it first).
"""

from __future__ import annotations

import logging
import os
import sys

from airsim.infra.errors import WorkbenchError

log = logging.getLogger(__name__)

BACKENDS = ("egl", "osmesa")
DEFAULT_BACKEND = "egl"

# What fixes a missing backend on Debian/Ubuntu (apt) or from PyPI.
_FIXES = {
    "egl": "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri (Mesa EGL, CPU or GPU)",
    "osmesa": "apt-get install libosmesa6 (Mesa OSMesa, CPU only)",
}


class GLBackendError(WorkbenchError, RuntimeError):
    """No usable offscreen OpenGL backend; the message names the package that fixes it."""


def select_backend(backend: str | None = None) -> str:
    """Set ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``) to ``backend`` or the environment's choice."""
    chosen = (backend or os.environ.get("MUJOCO_GL") or DEFAULT_BACKEND).lower()
    if chosen not in BACKENDS:
        raise GLBackendError(f"`MUJOCO_GL` must be one of {', '.join(BACKENDS)}; got {chosen!r}.")
    os.environ["MUJOCO_GL"] = chosen
    os.environ["PYOPENGL_PLATFORM"] = chosen
    return chosen


def backend() -> str:
    """The backend in force for this process (what mujoco chose when it was first imported)."""
    ctx = sys.modules.get("mujoco.rendering.classic.gl_context")
    chosen = getattr(ctx, "_MUJOCO_GL", None)
    return chosen or os.environ.get("MUJOCO_GL", DEFAULT_BACKEND)


def fix_for(name: str) -> str:
    """The package that provides backend ``name``."""
    return _FIXES.get(name, _FIXES[DEFAULT_BACKEND])


def renderer_string() -> str:
    """``GL_RENDERER`` of the current context (e.g. 'llvmpipe (LLVM 15.0.6, 256 bits)')."""
    try:
        from OpenGL import GL

        raw = GL.glGetString(GL.GL_RENDERER)
    except Exception:  # PyOpenGL absent or no current context: not worth failing a render for
        return "unknown"
    return raw.decode() if isinstance(raw, bytes) else str(raw)


def import_error_message(err: BaseException) -> str:
    """One line for a failed ``import mujoco`` / context creation, naming the fix."""
    name = backend()
    if name not in BACKENDS:
        return (
            f"mujoco was imported before airsim with MUJOCO_GL={name or 'unset'!r} ({err}); "
            f"fix: set MUJOCO_GL=egl (or osmesa) in the environment, or import airsim first."
        )
    return f"offscreen OpenGL backend {name!r} is not usable ({err}); fix: {fix_for(name)}, or set MUJOCO_GL to another of {', '.join(BACKENDS)}."
