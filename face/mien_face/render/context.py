"""The one place that creates OpenGL contexts: headless EGL (llvmpipe without a GPU)."""

from __future__ import annotations

import moderngl

from mien_face.errors import RenderError


def create_context() -> moderngl.Context:
    """A standalone OpenGL 3.3 context on EGL; RenderError naming the cause if none."""
    try:
        return moderngl.create_standalone_context(backend="egl", require=330)  # type: ignore[arg-type]
    except Exception as e:  # moderngl raises plain Exception subclasses per backend
        raise RenderError(
            f"no headless OpenGL context (EGL): {e}. Install Mesa's EGL drivers "
            "(Debian: libegl1 libegl-mesa0 libgl1-mesa-dri)",
            code="no_gl",
        ) from e
