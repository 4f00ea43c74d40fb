"""The brick grid's encodings, defined once: packed brick keys and levels from filter radii.

Keys. Level ``l`` has ``2**l`` bricks per axis; brick ``(bx, by, bz)`` is stored under the
key ``bx | by << 21 | bz << 42`` (21 bits an axis, so at most 22 levels, and keys sort in
z-major order: z, then y, then x). The cache file stores these keys as they are, the numba
kernels compile `pack_keys` itself, and the viewer's GLSL keeps its own copy
(`preview/viewer/shaders/brickmap.glsl`, tested against the CPU read).

Levels. Level ``l``'s voxel edge is ``size / (8 * 2**l)`` (``size``: the root cube's edge).
A read with filter radius ``r`` selects the continuous level whose voxel is ``r``:
``L = log2(size / (8 r))``, clamped to ``[0, depth]``; ``r <= 0`` or NaN reads the finest
level and ``r = inf`` the root.

The functions the kernels need are `register_jitable`: plain Python on numbers or numpy arrays
when called from Python, and compiled into the numba kernels (`bake.cache.kernels`) as they are,
so both use one definition.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

KEY_BITS = 21  # per axis in a packed brick key
KEY_MASK = (1 << KEY_BITS) - 1
MAX_DEPTH = 21  # level l has 2**l bricks per axis, which must fit KEY_BITS


@register_jitable
def pack_keys(bx, by, bz):
    """Packed key(s) of brick coordinates (ints or int64 arrays)."""
    return bx | (by << KEY_BITS) | (bz << (2 * KEY_BITS))


def unpack_keys(keys) -> np.ndarray:
    """(n, 3) int64 brick coordinates (bx, by, bz) of packed keys."""
    k = np.asarray(keys, np.int64).reshape(-1)
    return np.stack([k & KEY_MASK, (k >> KEY_BITS) & KEY_MASK, (k >> (2 * KEY_BITS)) & KEY_MASK],
                    axis=1)


@register_jitable
def continuous_level(size, r):
    """The (unclamped) level whose voxel edge is r: log2(size / (8 r))."""
    return np.log2(size / (8.0 * r))


@register_jitable
def read_level(size, depth, r):
    """The continuous level a read with radius r uses, in [0, depth] (scalar r): r <= 0 or NaN
    reads the finest level, r = inf the root."""
    if r > 0.0:
        return min(max(continuous_level(size, r), 0.0), float(depth))  # r = inf: -inf -> 0
    return float(depth)
