"""Brickmap cache files: exact round trip, every damaged-file case, atomic saves."""

import json
import struct
import zlib

import numpy as np
import pytest

from bake.cache import cachefile
from bake.cache.brickmap import build_brickmap, lookup
from bake.cache.cachefile import MAGIC, VERSION, VERSION_BINS, load_brickmap, save_brickmap
from bake.errors import CacheError


@pytest.fixture(scope="module")
def bm():
    rng = np.random.default_rng(0)
    P = np.concatenate([rng.normal(0.3, 0.1, (3000, 3)), rng.uniform(-1, 1, (300, 3))])
    return build_brickmap(P, rng.uniform(0, 1e-3, len(P)), rng.uniform(0, 1, (len(P), 3)),
                          0.03, meta={"scene": "test", "rate": 0.5, "kernel": "paper",
                                      "nested": {"list": [1, 2.5, None]}})


def split(raw: bytes):
    """Parse the documented layout independently: (version, header dict, array section)."""
    magic, version, hlen = struct.unpack_from("<8sIQ", raw)
    assert magic == MAGIC
    header = json.loads(raw[20 : 20 + hlen])
    start = -(-(24 + hlen) // 64) * 64
    return version, header, raw[start:]


def join(version, header, section: bytes) -> bytes:
    text = json.dumps(header).encode()
    head = struct.pack("<8sIQ", MAGIC, version, len(text)) + text
    head += struct.pack("<I", zlib.crc32(head))
    return head + b"\0" * (-len(head) % 64) + section


def test_round_trip_is_bit_exact(bm, tmp_path):
    path = tmp_path / "map.rcb"
    save_brickmap(path, bm)
    back = load_brickmap(path)
    assert back.origin.tobytes() == bm.origin.tobytes() and back.size == bm.size
    assert back.meta == bm.meta and back.brick_counts() == bm.brick_counts()
    for a, b in zip(back.levels, bm.levels, strict=True):
        assert a.keys.dtype == b.keys.dtype and a.keys.tobytes() == b.keys.tobytes()
        assert a.data.dtype == b.data.dtype and a.data.shape == b.data.shape
        assert a.data.tobytes() == b.data.tobytes()
    Q = np.random.default_rng(1).normal(0.3, 0.2, (2000, 3))
    for x, y in zip(lookup(back, Q, 0.05), lookup(bm, Q, 0.05), strict=True):
        assert x.tobytes() == y.tobytes()
    save_brickmap(tmp_path / "again.rcb", back)  # deterministic bytes
    assert (tmp_path / "again.rcb").read_bytes() == path.read_bytes()


def test_layout_is_as_documented(bm, tmp_path):
    path = tmp_path / "map.rcb"
    save_brickmap(path, bm)
    raw = path.read_bytes()
    version, header, section = split(raw)
    assert version == VERSION == 1
    hlen = struct.unpack_from("<Q", raw, 12)[0]
    assert struct.unpack_from("<I", raw, 20 + hlen)[0] == zlib.crc32(raw[: 20 + hlen])
    assert header["origin"] == list(bm.origin) and header["depth"] == bm.depth
    start = len(raw) - len(section)
    assert start % 64 == 0
    for lvl, entry in enumerate(header["levels"]):
        for name, dtype in (("keys", "<i8"), ("data", "<f4")):
            d = entry[name]
            assert d["offset"] % 64 == 0 and d["dtype"] == dtype
            blob = section[d["offset"] : d["offset"] + d["nbytes"]]
            assert zlib.crc32(blob) == d["crc32"]
            arr = np.frombuffer(blob, dtype=dtype).reshape(d["shape"])
            assert np.array_equal(arr, getattr(bm.levels[lvl], name))


def test_empty_map_and_no_meta_round_trip(tmp_path):
    empty = build_brickmap(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), 0.25,
                           bounds=(np.zeros(3), np.ones(3)))
    save_brickmap(tmp_path / "e.rcb", empty)
    back = load_brickmap(tmp_path / "e.rcb")
    assert back.brick_counts() == [0] * (empty.depth + 1) and back.meta == {}
    assert lookup(back, [[0.5, 0.5, 0.5]], 0.1)[1][0] == 0


def expect_error(path, *words):
    with pytest.raises(CacheError) as err:
        load_brickmap(path)
    assert err.value.file == path
    for w in words:
        assert w in str(err.value)


def test_missing_file_and_wrong_magic(tmp_path):
    expect_error(tmp_path / "nope.rcb", "cannot read")
    p = tmp_path / "x.rcb"
    p.write_bytes(b"PK\x03\x04 definitely a zip file" * 4)
    expect_error(p, "not a brickmap cache")
    p.write_bytes(b"")
    expect_error(p, "not a brickmap cache")


@pytest.mark.parametrize("version", [0, VERSION_BINS + 1, 2**32 - 1])
def test_other_versions_are_refused(bm, tmp_path, version):
    p = tmp_path / "v.rcb"
    save_brickmap(p, bm)
    _, header, section = split(p.read_bytes())
    p.write_bytes(join(version, header, section))
    expect_error(p, f"version {version}", "reads version 1")


def test_truncated_anywhere(bm, tmp_path):
    good = tmp_path / "good.rcb"
    save_brickmap(good, bm)
    raw = good.read_bytes()
    p = tmp_path / "cut.rcb"
    hlen = struct.unpack_from("<Q", raw, 12)[0]
    for n in [4, 8, 15, 20, 20 + hlen // 2, 20 + hlen + 2, 20 + hlen + 4, 20 + hlen + 40,
              len(raw) // 2, len(raw) - 1]:
        p.write_bytes(raw[:n])
        expect_error(p, "truncated")


def test_corrupted_bytes_are_detected(bm, tmp_path):
    good = tmp_path / "good.rcb"
    save_brickmap(good, bm)
    raw = good.read_bytes()
    hlen = struct.unpack_from("<Q", raw, 12)[0]
    _, header, _ = split(raw)
    start = len(raw) - len(split(raw)[2])
    lv = header["levels"][-1]["data"]
    p = tmp_path / "bad.rcb"
    last = len(header["levels"]) - 1
    # Each damaged spot, and the part of the file the error must name.
    spots = {"header": (20 + hlen // 2, "header CRC32 mismatch"),
             "header crc": (20 + hlen + 1, "header CRC32 mismatch"),
             "data": (start + lv["offset"] + lv["nbytes"] // 3,
                      f"level {last} data CRC32 mismatch"),
             "keys": (start + header["levels"][1]["keys"]["offset"],
                      "level 1 keys CRC32 mismatch")}
    for at, names in spots.values():
        bad = bytearray(raw)
        bad[at] ^= 0x10
        p.write_bytes(bytes(bad))
        expect_error(p, "corrupted", names)


@pytest.mark.parametrize("edit", ["shape", "nb", "dtype", "offset", "depth", "channels",
                                  "unsorted", "missing", "meta"])
def test_inconsistent_headers_are_refused(bm, tmp_path, edit):
    p = tmp_path / "i.rcb"
    save_brickmap(p, bm)
    _, h, section = split(p.read_bytes())
    section = bytearray(section)
    lv = h["levels"][2]
    if edit == "shape":
        lv["data"]["shape"][4] = 3
    elif edit == "nb":
        lv["nb"] += 1
    elif edit == "dtype":
        lv["keys"]["dtype"] = "<i4"
    elif edit == "offset":
        lv["data"]["offset"] += 8
    elif edit == "depth":
        h["depth"] += 1
    elif edit == "channels":
        h["channels"] = 4
    elif edit == "unsorted":  # swap two keys and fix the CRC: valid bytes, invalid map
        k = lv["keys"]
        keys = np.frombuffer(section, "<i8", k["shape"][0], k["offset"]).copy()
        keys[[0, 1]] = keys[[1, 0]]
        section[k["offset"] : k["offset"] + k["nbytes"]] = keys.tobytes()
        k["crc32"] = zlib.crc32(keys.tobytes())
    elif edit == "missing":
        del h["size"]
    elif edit == "meta":
        h["meta"] = [1, 2]
    p.write_bytes(join(VERSION, h, bytes(section)))
    expect_error(p, "inconsistent")


def test_unsaveable_meta_touches_nothing(bm, tmp_path):
    p = tmp_path / "m.rcb"
    save_brickmap(p, bm)
    before = p.read_bytes()
    bad = type(bm)(bm.origin, bm.size, bm.levels, {"x": float("nan")})
    with pytest.raises(ValueError):
        save_brickmap(p, bad)
    assert p.read_bytes() == before and sorted(tmp_path.iterdir()) == [p]


def test_interrupted_save_leaves_previous_file(bm, tmp_path, monkeypatch):
    p = tmp_path / "map.rcb"
    save_brickmap(p, bm)
    before = p.read_bytes()
    calls = []

    def dying_write(f, arr):
        calls.append(1)
        if len(calls) == 3:  # part-way through the arrays: the temp file is half written
            f.write(arr.tobytes()[: arr.nbytes // 2])
            raise OSError(28, "No space left on device")
        f.write(arr.tobytes())

    monkeypatch.setattr(cachefile, "_write_array", dying_write)
    with pytest.raises(OSError, match="No space"):
        save_brickmap(p, bm)
    assert len(calls) == 3
    assert p.read_bytes() == before
    assert sorted(tmp_path.iterdir()) == [p]  # no temp file left behind
    monkeypatch.undo()
    assert load_brickmap(p).brick_counts() == bm.brick_counts()


def test_interrupted_rename_cleans_up(bm, tmp_path, monkeypatch):
    p = tmp_path / "new.rcb"

    def no_replace(a, b):
        raise KeyboardInterrupt

    monkeypatch.setattr(cachefile.os, "replace", no_replace)
    with pytest.raises(KeyboardInterrupt):
        save_brickmap(p, bm)
    assert list(tmp_path.iterdir()) == []
