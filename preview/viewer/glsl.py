"""Shader sources from ``shaders/*.glsl`` with a minimal ``#include "name.glsl"``."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

SHADER_DIR = Path(__file__).with_name("shaders")
VERSION = "#version 430 core\n"
_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$', re.M)


@cache
def source(name: str) -> str:
    """The text of a shader file with its includes expanded (once each, recursively)."""
    text = (SHADER_DIR / name).read_text()
    return _INCLUDE.sub(lambda m: source(m.group(1)), text)


def stage(name: str, defines: dict | None = None) -> str:
    """A compilable stage: version line, defines, then the file."""
    lines = [f"#define {k} {v}\n" for k, v in (defines or {}).items()]
    return VERSION + "".join(lines) + source(name)


def program(ctx, vertex=None, fragment=None, geometry=None, compute=None, defines=None):
    if compute is not None:
        return ctx.compute_shader(stage(compute, defines))
    return ctx.program(vertex_shader=stage(vertex, defines),
                       fragment_shader=stage(fragment, defines) if fragment else None,
                       geometry_shader=stage(geometry, defines) if geometry else None)


ENCODE = {"ENCODE": 1}  # compile a fragment stage to write encoded display values (encode.glsl)


def set_encoding(prog, encoding):
    """encoding: (exposure, channel index) for a program compiled with ENCODE, else None."""
    if encoding is None:
        return
    for name, value in zip(("exposure", "channel"), encoding, strict=True):
        if name in prog:
            prog[name].value = value
