"""Brickmap cache files: self-describing, versioned, written atomically, checked on load.

Layout (all integers little-endian)::

    offset 0   magic          8 bytes  b"RCBRICK\\0"
    offset 8   version        uint32   1
    offset 12  header length  uint64   H, bytes of the JSON header
    offset 20  JSON header    H bytes  UTF-8
    20 + H     header CRC32   uint32   zlib.crc32 of bytes [0, 20 + H)
    D          array section  D = first multiple of 64 at or after 24 + H

The JSON header holds ``format``, ``origin`` (3 floats), ``size``, ``channels`` (C),
``depth``, ``data_layout``, ``meta`` (the map's free-form metadata) and ``levels``: one entry
per level with ``nb`` (brick count) and two array descriptions, ``keys`` and ``data``, each
``{"dtype", "shape", "offset", "nbytes", "crc32"}``. ``offset`` is relative to D and a
multiple of 64 (so arrays are 64-byte aligned in the file); arrays are raw C-order
little-endian: ``keys`` ``<i8`` (nb,) sorted packed brick coordinates
``bx | by << 21 | bz << 42``; ``data`` ``<f4`` (nb, 8, 8, 8, C+1) indexed
[brick, iz, iy, ix, channel], C weighted radiance sums then the weight. Floats go through
JSON's shortest round-trip repr, so a load reproduces the saved map bit for bit.

Loading needs nothing but this file. Every problem (missing, not a cache, another version,
truncated, CRC mismatch, inconsistent header) raises `CacheError` naming the file.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from pathlib import Path

import numpy as np

from bake.cache.brickmap import BrickLevel, Brickmap
from bake.errors import CacheError
from bake.files import atomic_write

MAGIC = b"RCBRICK\0"
VERSION = 1  # the plain layout; a map without normal bins is still written as version 1
VERSION_BINS = 2  # version 1 plus "bins": six normal-bin maps' levels (`bake.cache.normal_bins`)
_PREFIX = struct.Struct("<8sIQ")  # magic, version, header length
_CRC = struct.Struct("<I")
_ALIGN = 64
_MAX_HEADER = 64 << 20  # a header this large is damage, not a brickmap
_LAYOUT = "data[brick, iz, iy, ix, channel]: C weighted radiance sums, then the weight"


def _align(n: int) -> int:
    return -(-n // _ALIGN) * _ALIGN


def _bytes(arr: np.ndarray) -> np.ndarray:
    """A C-contiguous array's bytes as a flat uint8 view (memoryview.cast rejects empties)."""
    return arr.reshape(-1).view(np.uint8)


def _describe(arr: np.ndarray, offset: int) -> dict:
    return {"dtype": arr.dtype.str, "shape": list(arr.shape), "offset": offset,
            "nbytes": arr.nbytes, "crc32": zlib.crc32(_bytes(arr))}


def _encode(bm: Brickmap):
    """(prefix + header + crc bytes, arrays in file order, their offsets relative to D)."""
    arrays, offset = [], 0

    def describe_levels(levels):
        nonlocal offset
        out = []
        for lv in levels:
            entry = {"nb": int(lv.keys.shape[0])}
            for name, arr, dt in (("keys", lv.keys, "<i8"), ("data", lv.data, "<f4")):
                arr = np.ascontiguousarray(arr, dtype=dt)
                entry[name] = _describe(arr, offset)
                arrays.append((offset, arr))
                offset = _align(offset + arr.nbytes)
            out.append(entry)
        return out

    levels = describe_levels(bm.levels)
    header = {"format": "brickmap radiance cache", "origin": [float(x) for x in bm.origin],
              "size": float(bm.size), "channels": bm.channels, "depth": bm.depth,
              "data_layout": _LAYOUT, "meta": bm.meta, "levels": levels}
    if bm.bins:
        header["bins"] = [{"depth": b.depth, "levels": describe_levels(b.levels)}
                          for b in bm.bins]
    # allow_nan=False: NaN is not JSON; a bad meta fails here, before any file is touched.
    text = json.dumps(header, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    head = _PREFIX.pack(MAGIC, VERSION_BINS if bm.bins else VERSION, len(text)) + text
    return head + _CRC.pack(zlib.crc32(head)), arrays


def _write_array(f, arr: np.ndarray) -> None:
    f.write(_bytes(arr))


def save_brickmap(path, bm: Brickmap) -> None:
    """Write bm to path atomically (`bake.files.atomic_write`: temp file, fsync, rename)."""
    head, arrays = _encode(bm)
    base = _align(len(head))

    def write(tmp):
        with open(tmp, "wb") as f:
            f.write(head)
            for offset, arr in arrays:
                f.write(b"\0" * (base + offset - f.tell()))
                _write_array(f, arr)

    atomic_write(path, write)


def _read_exact(f, buf, where: str, path):
    view = memoryview(_bytes(buf))
    got = 0
    while got < len(view):
        k = f.readinto(view[got:])
        if not k:
            raise CacheError(f"truncated: file ends inside {where}", path)
        got += k


def _header(f, path, file_size):
    first = f.read(_PREFIX.size)
    if first[:8] != MAGIC[: len(first[:8])] or not first:
        raise CacheError("not a brickmap cache (bad magic)", path)
    if len(first) < _PREFIX.size:
        raise CacheError("truncated: file ends inside the prefix", path)
    _, version, hlen = _PREFIX.unpack(first)
    if version not in (VERSION, VERSION_BINS):
        newer = " (written by a newer version)" if version > VERSION_BINS else ""
        raise CacheError(f"cache version {version}{newer}; this reads version {VERSION} and"
                         f" {VERSION_BINS} (normal bins)", path)
    if hlen > _MAX_HEADER:
        raise CacheError(f"corrupted: header length {hlen}", path)
    if _PREFIX.size + hlen + _CRC.size > file_size:
        raise CacheError("truncated: file ends inside the header", path)
    text = f.read(hlen)
    (crc,) = _CRC.unpack(f.read(_CRC.size))
    if zlib.crc32(first + text) != crc:
        raise CacheError("corrupted: header CRC32 mismatch", path)
    try:
        header = json.loads(text)
    except ValueError as e:
        raise CacheError(f"corrupted: header is not JSON ({e})", path) from None
    if not isinstance(header, dict):
        raise CacheError("corrupted: header is not a JSON object", path)
    if (version == VERSION_BINS) != ("bins" in header):
        raise CacheError(f"inconsistent: a version {version} header"
                         f" {'without' if version == VERSION_BINS else 'with'} normal bins", path)
    return header, _align(_PREFIX.size + hlen + _CRC.size)


def _check_array(desc, dtype, shape, end, where, path):
    """Validate one array description; returns its (offset, nbytes)."""
    if not isinstance(desc, dict):
        raise CacheError(f"inconsistent: {where} is described by {type(desc).__name__},"
                         " not an object", path)
    if desc.get("dtype") != dtype or list(desc.get("shape", ())) != list(shape):
        raise CacheError(f"inconsistent: {where} is {desc.get('dtype')} {desc.get('shape')},"
                         f" expected {dtype} {list(shape)}", path)
    offset, nbytes = desc["offset"], desc["nbytes"]
    if nbytes != int(np.prod(shape)) * np.dtype(dtype).itemsize:
        raise CacheError(f"inconsistent: {where} nbytes {nbytes} does not match its shape", path)
    if not isinstance(offset, int) or offset % _ALIGN or offset < end:
        raise CacheError(f"inconsistent: {where} offset {offset} misaligned or overlapping", path)
    return offset, nbytes


def load_brickmap(path) -> Brickmap:
    """Read a cache written by `save_brickmap`; raises CacheError on any problem."""
    path = Path(path)
    try:
        f = open(path, "rb", buffering=0)
    except OSError as e:
        raise CacheError(f"cannot read: {e.strerror or e}", path) from None
    with f:
        file_size = os.fstat(f.fileno()).st_size
        header, base = _header(f, path, file_size)
        try:
            C, depth = int(header["channels"]), int(header["depth"])
            groups = [(depth, header["levels"])]  # the map, then its normal bins (if any)
            bins = header.get("bins")
            if bins is not None:
                if not isinstance(bins, list) or len(bins) != 6:
                    raise CacheError("inconsistent: 'bins' must list 6 normal-bin maps", path)
                groups += [(int(b["depth"]), b["levels"]) for b in bins]
            for gdepth, entries in groups:
                if C < 1 or not isinstance(entries, list) or len(entries) != gdepth + 1:
                    raise CacheError(f"inconsistent: {len(entries)} levels for depth {gdepth},"
                                     f" {C} channels", path)
            entries = [e for _, g in groups for e in g]
            nbs = [int(e["nb"]) for e in entries]
            if min(nbs) < 0:
                raise CacheError("inconsistent: negative brick count", path)
            plan, end = [], 0
            for lvl, (e, nb) in enumerate(zip(entries, nbs, strict=True)):
                for name, dt, shape in (("keys", "<i8", (nb,)),
                                        ("data", "<f4", (nb, 8, 8, 8, C + 1))):
                    off, nbytes = _check_array(e[name], dt, shape, end, f"level {lvl} {name}",
                                               path)
                    plan.append((lvl, name, off, nbytes, e[name]["crc32"]))
                    end = off + nbytes
            origin, size, meta = header["origin"], header["size"], header["meta"]
        except (KeyError, TypeError, ValueError) as e:
            raise CacheError(f"inconsistent header: {type(e).__name__}: {e}", path) from None
        if base + end > file_size:
            raise CacheError(f"truncated: {file_size} bytes, arrays need {base + end}", path)
        # All levels' bricks in one array: Brickmap then uses it without a copy.
        flat = np.empty((sum(nbs), 8, 8, 8, C + 1), dtype="<f4")
        starts = np.concatenate([[0], np.cumsum(nbs)]).astype(int)
        keys = [np.empty(nb, dtype="<i8") for nb in nbs]
        for lvl, name, off, _, crc in plan:
            arr = keys[lvl] if name == "keys" else flat[starts[lvl] : starts[lvl + 1]]
            f.seek(base + off)
            _read_exact(f, arr, f"level {lvl} {name}", path)
            if zlib.crc32(_bytes(arr)) != crc:
                raise CacheError(f"corrupted: level {lvl} {name} CRC32 mismatch", path)
    if not isinstance(meta, dict):
        raise CacheError("inconsistent header: meta is not an object", path)
    try:
        levels = [BrickLevel(k.astype(np.int64, copy=False),
                             flat[starts[i] : starts[i + 1]].astype(np.float32, copy=False))
                  for i, k in enumerate(keys)]
        maps, first = [], 0
        for gdepth, _ in groups:  # each group's levels are views of `flat`, in file order
            maps.append(Brickmap(np.array(origin, dtype=np.float64), size,
                                 levels[first : first + gdepth + 1], meta))
            first += gdepth + 1
        bm = maps[0]
        bm.bins = maps[1:] or None
        return bm
    except (ValueError, TypeError) as e:
        raise CacheError(f"inconsistent: {e}", path) from None
