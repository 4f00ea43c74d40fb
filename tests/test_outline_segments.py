"""Merged brick outline segments against an independent per-cube edge list."""

import itertools

import numpy as np

from bake.cache.grid import unpack_keys
from preview.viewer.outline_segments import merged_edges


def naive_unit_edges(coords):
    """The set of every cube's 12 edges as ((x0, y0, z0), (x1, y1, z1)) tuples."""
    corners = list(itertools.product((0, 1), repeat=3))
    edges = [(p, q) for p, q in itertools.combinations(corners, 2)
             if sum(abs(a - b) for a, b in zip(p, q, strict=True)) == 1]
    assert len(edges) == 12
    out = set()
    for c in coords:
        c = tuple(int(x) for x in c)
        for p, q in edges:
            out.add((tuple(a + b for a, b in zip(c, p, strict=True)),
                     tuple(a + b for a, b in zip(c, q, strict=True))))
    return out


def unit_pieces(segs):
    """Split axis-aligned segments into their unit segments (as in `naive_unit_edges`)."""
    out = set()
    for p, q in segs:
        p, q = [int(x) for x in p], [int(x) for x in q]
        a = [i for i in range(3) if p[i] != q[i]]
        assert len(a) == 1, (p, q)
        a = a[0]
        for t in range(p[a], q[a]):
            s, e = list(p), list(p)
            s[a], e[a] = t, t + 1
            out.add((tuple(s), tuple(e)))
    return out


def check_shape(segs):
    assert segs.ndim == 3 and segs.shape[1:] == (2, 3) and segs.dtype == np.int64
    d = segs[:, 1] - segs[:, 0]
    assert np.all(np.count_nonzero(d, axis=1) == 1)  # axis-aligned
    assert np.all(d.sum(axis=1) > 0)  # positive length, start < end


def check_maximal(segs):
    lines = {}
    for p, q in segs:
        a = int(np.flatnonzero(q - p)[0])
        line = (a,) + tuple(int(p[i]) for i in range(3) if i != a)
        lines.setdefault(line, []).append((int(p[a]), int(q[a])))
    for spans in lines.values():
        spans.sort()
        for (_, e0), (s1, _) in zip(spans, spans[1:], strict=False):
            assert s1 > e0  # neither touching nor overlapping


def test_single_cube():
    segs = merged_edges(np.array([[3, -2, 5]]))
    check_shape(segs)
    assert len(segs) == 12
    assert {(tuple(p), tuple(q)) for p, q in segs.tolist()} == naive_unit_edges([[3, -2, 5]])


def test_row_of_cubes():
    k = 7
    coords = np.array([[2, 1, z] for z in range(k)])
    segs = merged_edges(coords)
    check_shape(segs)
    lengths = np.abs(segs[:, 1] - segs[:, 0]).sum(axis=1)
    along = segs[:, 1, 2] != segs[:, 0, 2]
    assert len(segs) == 4 + (k + 1) * 4
    assert along.sum() == 4 and np.all(lengths[along] == k)
    assert np.all(lengths[~along] == 1)
    assert unit_pieces(segs) == naive_unit_edges(coords)
    check_maximal(segs)


def test_random_sparse_set():
    rng = np.random.default_rng(7)
    cells = rng.choice(12 ** 3, size=300, replace=False)
    coords = np.stack(np.unravel_index(cells, (12, 12, 12)), axis=1) - 4
    coords = np.concatenate([coords, coords[:20]])  # duplicates are harmless
    segs = merged_edges(coords)
    check_shape(segs)
    check_maximal(segs)
    assert unit_pieces(segs) == naive_unit_edges(coords)
    assert len(segs) < 12 * 300


def test_empty():
    segs = merged_edges(np.zeros((0, 3), np.int64))
    assert segs.shape == (0, 2, 3) and segs.dtype == np.int64
    assert unpack_keys(np.zeros(0, np.int64)).shape == (0, 3)


def test_large_coordinates():
    top = (1 << 21) - 2
    # Near the top only and spanning 0..2^21-2 (one packed key), and 0..2^21-1 (65 bits: sort).
    for coords in ([[top, top, top], [top - 1, top, top], [top, top - 1, top - 1]],
                   [[top, top, top], [0, 0, 0], [top, 0, top], [1, top, 0]],
                   [[top + 1, top + 1, top + 1], [0, 0, 0], [top + 1, 0, top], [1, top, 0]]):
        coords = np.array(coords, np.int64)
        segs = merged_edges(coords)
        check_shape(segs)
        check_maximal(segs)
        assert unit_pieces(segs) == naive_unit_edges(coords)


def test_brick_coordinates_unpacks_keys():
    top = (1 << 21) - 1
    c = np.array([[0, 0, 0], [1, 2, 3], [top, 5, top], [top, top, top]], np.int64)
    keys = c[:, 0] | c[:, 1] << 21 | c[:, 2] << 42
    got = unpack_keys(keys)
    assert got.dtype == np.int64 and np.array_equal(got, c)
