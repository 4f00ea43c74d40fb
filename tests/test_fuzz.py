"""Hostile input (issue 7): random mutations of valid scene files and valid cache files give a
valid result or SceneError / CacheError, never another exception, and never a partly written
output file."""

from __future__ import annotations

import copy
import json
import struct
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bake.cache.brickmap import Brickmap, build_brickmap
from bake.cache.cachefile import load_brickmap, save_brickmap
from bake.errors import CacheError, SceneError
from bake.scene.load import load_scene, scene_from_dict
from bake.scene.types import Scene

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

SCENE = """\
[scene]
rate = 0.1
ao_samples = 2
seed = 1
normal_bins = 6

[camera]
position = [0.0, 1.0, 3.0]
look_at = [0.0, 0.2, 0.0]
fov = 40.0
resolution = [16, 9]

[radiance_camera]
mode = "auto"

[environment]
color = [0.2, 0.2, 0.25]

[[lights]]
type = "area"
position = [-0.5, 2.0, -0.5]
u = [1.0, 0.0, 0.0]
v = [0.0, 0.0, 1.0]
intensity = 3.0
samples = 2

[[lights]]
type = "spot"
position = [1.0, 1.0, 1.0]
look_at = [0.0, 0.0, 0.0]
cone = 20.0
penumbra = 5.0
intensity = 1.0

[materials.floor]
color = [0.2, 0.2, 0.2]
reflectivity = 0.7
cone = 10.0
trace_below = 2.0

[materials.ball]
texture = { kind = "checker", scale = 4.0 }
specular = 0.5
shininess = 40.0

[[objects]]
name = "floor"
generator = "plane"
params = { width = 2.0, depth = 2.0, subdivisions = 2 }
material = "floor"

[[objects]]
name = "ball"
generator = "sphere"
params = { radius = 0.3, subdivisions = 1 }
transform = { translate = [0.0, 0.3, 0.0], rotate = [0.0, 30.0, 0.0], scale = 1.0 }
material = "ball"
"""

FUZZ = settings(max_examples=400, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

# Values a mutation may put anywhere: wrong types, extremes, NaN, nesting.
ANY = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8)
    | st.sampled_from(["auto", "cone", "ggx", "area", "point", "plane", "box", "sphere",
                       "floor", "ball", "checker", "explicit", "paper", "footprint"]),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                               max_size=3),
    max_leaves=6)


def _paths(node, prefix=()):
    """Every (path) to a value in a nested dict/list."""
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, prefix + (i,))
    return out


def _set(node, path, value):
    for k in path[:-1]:
        node = node[k]
    if isinstance(node, list) and value is _DELETE:
        del node[path[-1]]
    elif isinstance(node, dict) and value is _DELETE:
        node.pop(path[-1], None)
    else:
        node[path[-1]] = value


_DELETE = object()


def _load_ok(fn, *args):
    try:
        result = fn(*args)
    except SceneError:
        return None
    assert isinstance(result, Scene)
    return result


def test_the_fuzzed_scene_is_valid(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SCENE)
    assert load_scene(p).normal_bins == 6


@FUZZ
@given(data=st.data())
def test_scene_value_mutations(tmp_path, data):
    d = tomllib.loads(SCENE)
    for _ in range(data.draw(st.integers(1, 3))):
        paths = [p for p in _paths(d) if p]
        path = data.draw(st.sampled_from(paths))
        value = data.draw(st.just(_DELETE) | ANY)
        _set(d, path, value)
    _load_ok(scene_from_dict, copy.deepcopy(d), tmp_path / "s.toml")


def _mutated_text(data):
    raw = bytearray(SCENE.encode())
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(raw) - 1))
        op = data.draw(st.sampled_from(["flip", "delete", "insert", "cut"]))
        if op == "flip":
            raw[i] = data.draw(st.integers(0, 255))
        elif op == "delete":
            del raw[i : i + data.draw(st.integers(1, 20))]
        elif op == "insert":
            raw[i:i] = data.draw(st.binary(min_size=1, max_size=8)
                                 | st.sampled_from([b"nan", b"inf", b"-1", b"1e308", b"0",
                                                    b"[", b"]", b"\"", b"=", b"\n"]))
        else:
            del raw[i:]
        if not raw:
            raw = bytearray(b" ")
    return bytes(raw)


@FUZZ
@given(data=st.data())
def test_scene_text_mutations(tmp_path, data):
    p = tmp_path / "m.toml"
    p.write_bytes(_mutated_text(data))
    _load_ok(load_scene, p)


# ---------------------------------------------------------------------------------------
# Cache files
# ---------------------------------------------------------------------------------------
def _small_map(bins):
    rng = np.random.default_rng(2)
    P = rng.random((300, 3))
    N = rng.normal(size=(300, 3))
    return build_brickmap(P, np.full(300, 1e-3), rng.random((300, 3)), 0.1, meta={"a": 1},
                          normals=N if bins else None, normal_bins=6 if bins else 0)


@pytest.fixture(scope="module")
def cache_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("caches")
    out = []
    for bins in (False, True):
        p = d / f"c{int(bins)}.rcb"
        save_brickmap(p, _small_map(bins))
        out.append(p.read_bytes())
    return out


def _load_cache_ok(path):
    try:
        bm = load_brickmap(path)
    except CacheError:
        return None
    assert isinstance(bm, Brickmap)
    return bm


def _split(raw):
    magic, version, hlen = struct.unpack_from("<8sIQ", raw)
    header = json.loads(raw[20 : 20 + hlen])
    start = -(-(24 + hlen) // 64) * 64
    return version, header, raw[start:]


def _join(version, header, section):
    text = json.dumps(header).encode()
    head = struct.pack("<8sIQ", b"RCBRICK\0", version, len(text)) + text
    head += struct.pack("<I", zlib.crc32(head))
    return head + b"\0" * (-(len(head)) % 64) + section


@FUZZ
@given(data=st.data())
def test_cache_byte_mutations(tmp_path, cache_files, data):
    raw = bytearray(cache_files[data.draw(st.integers(0, 1))])
    for _ in range(data.draw(st.integers(1, 3))):
        if not raw:
            break
        i = data.draw(st.integers(0, len(raw) - 1))
        op = data.draw(st.sampled_from(["flip", "delete", "insert", "cut"]))
        if op == "flip":
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "delete":
            del raw[i : i + data.draw(st.integers(1, 64))]
        elif op == "insert":
            raw[i:i] = data.draw(st.binary(min_size=1, max_size=16))
        else:
            del raw[i:]
    p = tmp_path / "m.rcb"
    p.write_bytes(bytes(raw))
    _load_cache_ok(p)


@FUZZ
@given(data=st.data())
def test_cache_header_mutations_with_valid_crc(tmp_path, cache_files, data):
    """Mutations past the header CRC: the header's contents must be validated on their own."""
    version, header, section = _split(cache_files[data.draw(st.integers(0, 1))])
    for _ in range(data.draw(st.integers(1, 3))):
        paths = [p for p in _paths(header) if p and p[0] != "meta"]
        path = data.draw(st.sampled_from(paths))
        _set(header, path, data.draw(st.just(_DELETE) | ANY))
    version = data.draw(st.sampled_from([version, 1, 2]))
    p = tmp_path / "h.rcb"
    p.write_bytes(_join(version, header, section))
    _load_cache_ok(p)


# ---------------------------------------------------------------------------------------
# Regressions found by the fuzz tests (one each)
# ---------------------------------------------------------------------------------------
def test_regression_array_description_not_an_object(tmp_path, cache_files):
    version, header, section = _split(cache_files[0])
    header["levels"][0]["keys"] = 5
    p = tmp_path / "r.rcb"
    p.write_bytes(_join(version, header, section))
    with pytest.raises(CacheError):
        load_brickmap(p)


# ---------------------------------------------------------------------------------------
# Never a partly written output
# ---------------------------------------------------------------------------------------
@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_bake_cli_writes_a_whole_cache_or_nothing(tmp_path, data):
    from bake.cli import main

    scene = tmp_path / "s.toml"
    scene.write_bytes(_mutated_text(data))
    out = tmp_path / "out.rcache"
    out.unlink(missing_ok=True)
    code = main([str(scene), "-o", str(out), "--json"])
    leftovers = [q.name for q in tmp_path.iterdir() if q.name not in ("s.toml", "out.rcache")]
    assert not leftovers, leftovers
    if code == 0:
        assert isinstance(load_brickmap(out), Brickmap)
    else:
        assert code == 2 and not out.exists()


def _mutated_dict(path, value):
    d = tomllib.loads(SCENE)
    _set(d, path, value)
    return d


@pytest.mark.parametrize("path,value", [
    (("materials", "ball", "texture", "kind"), []),  # unhashable: was a TypeError
    (("camera", "position"), None),  # a required key set to None: was a TypeError
    (("objects", 1, "transform", "scale"), [None, None, []]),  # was a ValueError
    (("objects", 1, "transform", "scale"), [1, True, "x"]),
    (("objects", 1, "params", "subdivisions"), 5000),  # was a 2 GB allocation (OOM kill)
    (("objects", 0, "params", "subdivisions"), 10**12),
])
def test_regression_scene_values_of_the_wrong_type(tmp_path, path, value):
    with pytest.raises(SceneError):
        scene_from_dict(_mutated_dict(path, value), tmp_path / "s.toml")
