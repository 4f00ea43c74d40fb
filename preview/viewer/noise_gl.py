"""What `shaders/noise.glsl` (the GLSL copy of `bake.scene.noise`) is given from the Python
definition: the splitmix64 and hash constants as `#define`s, the gradient tables as a
uniform block, and seeds already mixed, so no number of the noise is typed twice.

A 64-bit word reaches GLSL as a `uvec2(low, high)` (noise.glsl says why).
"""

from __future__ import annotations

import numpy as np

from bake.scene import noise

TABLES_BINDING = 7  # the NoiseTables uniform block's binding point (none of the others' use it)
MAX_OCTAVES = 4  # noise.glsl's NOISE_MAX_OCTAVES: the most octaves a texture or dent asks for


def uvec2(x: int) -> str:
    """A 64-bit integer as a GLSL uvec2 literal."""
    x = int(x) & ((1 << 64) - 1)
    return f"uvec2({x & 0xFFFFFFFF:#x}u, {x >> 32:#x}u)"


def words(x: int) -> tuple[int, int]:
    """A 64-bit integer as (low, high) 32-bit words (a uvec2 in a buffer)."""
    x = int(x) & ((1 << 64) - 1)
    return x & 0xFFFFFFFF, x >> 32


def defines() -> dict:
    """noise.glsl's constants, from bake.scene.noise."""
    d = {f"NOISE_S{k}": f"{s}u" for k, s in enumerate(noise.SPLITMIX_SHIFTS)}
    d |= {f"NOISE_M{k}": uvec2(m) for k, m in enumerate(noise.SPLITMIX_MULTIPLIERS)}
    d |= {f"NOISE_P{k}": uvec2(p) for k, p in enumerate(noise.HASH_PRIMES)}
    # to_unit's channels (the tiles' four jitters, Worley's cell random): splitmix64(channel)
    d |= {f"NOISE_CHANNEL_{c}": uvec2(mixed(c)) for c in range(1, 4)}
    return d


def mixed(seed: int) -> int:
    """The seed as the noise functions use it: splitmix64 of it (noise's `_mix_py`)."""
    return int(noise.splitmix64(np.array([int(seed) & ((1 << 64) - 1)], np.uint64))[0])


def octave_seeds(seed: int, octaves: int) -> list[int]:
    """The mixed seed of each of fBm's octaves (noise._fbm: sub_seed(seed, o)), padded to
    MAX_OCTAVES."""
    if not 0 < octaves <= MAX_OCTAVES:
        raise ValueError(f"noise.glsl's fBm takes 1..{MAX_OCTAVES} octaves, not {octaves}")
    seeds = [mixed(noise.sub_seed(seed, o)) for o in range(octaves)]
    return seeds + [0] * (MAX_OCTAVES - octaves)


def tables_bytes() -> bytes:
    """The NoiseTables block (std140: two arrays of 256 vec4)."""
    g = np.zeros((2, 256, 4), np.float32)
    g[0, :, :3] = noise.GRADIENTS_3D
    g[1, :, :2] = noise.GRADIENTS_2D
    return g.tobytes()


class NoiseTables:
    """The gradient tables in a uniform buffer, bound to TABLES_BINDING for programs that
    include noise.glsl."""

    def __init__(self, ctx):
        self.buffer = ctx.buffer(tables_bytes())

    def bind(self, prog):
        prog["NoiseTables"].binding = TABLES_BINDING
        self.buffer.bind_to_uniform_block(TABLES_BINDING)

    def release(self):
        self.buffer.release()
