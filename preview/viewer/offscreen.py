"""Offscreen OpenGL through EGL (no display needed), with a clear error when it can't be had."""

from __future__ import annotations

from bake.errors import BakeError

REQUIRED_GL = 430  # compute shaders and the integer textures of the brickmap index

HINT = ("install the Debian packages libegl1 and libegl-mesa0 (and libgl1-mesa-dri for the "
        "llvmpipe software renderer): apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri")


class ViewerError(BakeError):
    """No usable OpenGL context (a missing system package, not a bug of this package)."""


def create_context():
    """A standalone moderngl context on EGL, OpenGL >= 4.3 core."""
    try:
        import moderngl

        ctx = moderngl.create_context(standalone=True, backend="egl", require=REQUIRED_GL)
    except Exception as e:  # moderngl/glcontext raise plain Exceptions naming the library
        raise ViewerError(f"cannot create an offscreen OpenGL {REQUIRED_GL // 100}."
                          f"{REQUIRED_GL // 10 % 10} context through EGL ({e}); {HINT}") from None
    return ctx


def describe(ctx):
    info = ctx.info
    return f"{info.get('GL_RENDERER', '?')} (GL {info.get('GL_VERSION', '?')})"
