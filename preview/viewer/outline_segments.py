"""Brick outlines as few, long line segments.

Drawing a level's outlines as 12 GL_LINES per brick costs ~140 ns per line primitive on Mesa
llvmpipe (100k bricks = 1.2M lines = 170 ms a frame). Bricks of one level sit on a regular
integer grid, so edges shared by neighbours are duplicates and collinear edges that touch
end to end lie on one grid line: `merged_edges` drops the duplicates and merges each run into
one segment. The union of the segments is the union of all the edges, so the same pixels are
drawn with far fewer primitives.
"""

from __future__ import annotations

import numpy as np

_OFFSETS = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], np.int64)


def _unique_sorted(u, v, s):
    """The distinct (u, v, s) rows of non-negative int64 columns, sorted by (u, v, s)."""
    bv, bs = int(v.max()).bit_length(), int(s.max()).bit_length()
    if int(u.max()).bit_length() + bv + bs <= 63:  # one packed int64 key
        key = np.sort(u << (bv + bs) | v << bs | s)  # np.unique is several times slower
        key = key[np.append(True, key[1:] != key[:-1])]
        return key >> (bv + bs), (key >> bs) & ((1 << bv) - 1), key & ((1 << bs) - 1)
    order = np.lexsort((s, v, u))
    u, v, s = u[order], v[order], s[order]
    keep = np.ones(len(u), bool)
    keep[1:] = (u[1:] != u[:-1]) | (v[1:] != v[:-1]) | (s[1:] != s[:-1])
    return u[keep], v[keep], s[keep]


def merged_edges(coords):
    """Every edge of every brick (unit cubes at integer coords (n,3)), deduplicated and merged
    along grid lines: returns (m, 2, 3) int64 segment end points in brick-grid units, each
    segment axis-aligned, maximal (no two returned segments on the same grid line touch or
    overlap), and their union equals the union of all the cubes' 12 edges."""
    c = np.asarray(coords, np.int64).reshape(-1, 3)
    if len(c) == 0:
        return np.zeros((0, 2, 3), np.int64)
    lo = c.min(axis=0)
    c = c - lo  # small non-negative values pack into one int64 key more often
    out = []
    for a in range(3):
        ua, va = [x for x in range(3) if x != a]
        u = (c[:, ua, None] + _OFFSETS[:, 0]).reshape(-1)
        v = (c[:, va, None] + _OFFSETS[:, 1]).reshape(-1)
        u, v, s = _unique_sorted(u, v, np.repeat(c[:, a], 4))
        # A run starts where the line changes or the start does not follow the previous one.
        first = np.ones(len(s), bool)
        first[1:] = (u[1:] != u[:-1]) | (v[1:] != v[:-1]) | (s[1:] != s[:-1] + 1)
        begin = np.flatnonzero(first)
        end = np.append(begin[1:], len(s)) - 1
        seg = np.empty((len(begin), 2, 3), np.int64)
        seg[:, :, ua] = u[begin, None]
        seg[:, :, va] = v[begin, None]
        seg[:, 0, a] = s[begin]
        seg[:, 1, a] = s[end] + 1
        out.append(seg)
    return np.concatenate(out) + lo
