"""The seed paper's known errors, measured and reduced (issue 7), plus numerical stability."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from bake.cache.brickmap import build_brickmap, lookup, lookup_level
from bake.cache.cachefile import VERSION, VERSION_BINS, load_brickmap, save_brickmap
from bake.cache.normal_bins import bin_weights
from bake.errors import CacheError
from bake.pipeline.bakery import bake_scene
from bake.render.lobes import filter_radius
from bake.scene.load import scene_from_dict
from bake.scene.types import RadianceCamera
from preview import hard_cases
from preview.reflect import Context, render
from tests.conftest import ball_on_floor, transformed


def finite(*arrays):
    return all(np.all(np.isfinite(a)) for a in arrays)


# ---------------------------------------------------------------------------------------
# 1. Close-together surfaces: normal-aware voxels
# ---------------------------------------------------------------------------------------
def two_sided_wall(n=20000, gap=0.005, seed=0):
    rng = np.random.default_rng(seed)
    z = np.where(rng.random(n) < 0.5, gap / 2, -gap / 2)
    P = np.c_[rng.random(n) * 0.3, rng.random(n) * 0.3, 0.15 + z]
    N = np.zeros((n, 3))
    N[:, 2] = np.sign(z)
    rad = np.where(N[:, 2:] > 0, [1.0, 0, 0], [0, 1.0, 0])
    return P, N, rad


def test_bin_weights_partition_unity_and_survive_bad_normals():
    N = np.random.default_rng(1).normal(size=(1000, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    assert np.allclose(bin_weights(N).sum(axis=1), 1.0)
    w = bin_weights([[0, 0, 0], [np.nan, 0, 0], [1e-30, 0, 0]])
    assert finite(w) and np.allclose(w.sum(axis=1), 1.0)


def test_normal_bins_stop_a_thin_wall_leaking():
    P, N, rad = two_sided_wall()
    bm = build_brickmap(P, np.full(len(P), 1e-5), rad, 0.003, normals=N, normal_bins=6)
    q = np.array([[0.15, 0.15, 0.15 + 0.0025]] * 3)
    plain, _ = lookup(bm, q, 0.01)
    front, cf = lookup(bm, q, 0.01, N=np.tile([0, 0, 1.0], (3, 1)))
    back, _ = lookup(bm, q, 0.01, N=np.tile([0, 0, -1.0], (3, 1)))
    assert plain[0, 1] > 0.1  # the plain sphere filter mixes the two sides
    assert front[0, 1] < 1e-6 and abs(front[0, 0] - 1) < 1e-5 and cf[0] > 0.99
    assert back[0, 0] < 1e-6 and abs(back[0, 1] - 1) < 1e-5
    # the bins' sums add up to the plain map's (each point's area is partitioned)
    total = sum(b.levels[0].data[..., 3].sum() for b in bm.bins)
    assert np.isclose(total, bm.levels[0].data[..., 3].sum(), rtol=1e-5)


def test_binned_cache_round_trips_and_plain_stays_version_1(tmp_path):
    P, N, rad = two_sided_wall(4000)
    plain = build_brickmap(P, np.full(len(P), 1e-5), rad, 0.01)
    binned = build_brickmap(P, np.full(len(P), 1e-5), rad, 0.01, normals=N, normal_bins=6)
    for bm, version in ((plain, VERSION), (binned, VERSION_BINS)):
        path = tmp_path / f"v{version}.rcb"
        save_brickmap(path, bm)
        assert int.from_bytes(path.read_bytes()[8:12], "little") == version
        back = load_brickmap(path)
        assert (back.bins is None) == (bm.bins is None) and back.nbytes == bm.nbytes
        q = P[:50] + 0.001
        a, _ = lookup(bm, q, 0.02, N=N[:50])
        b, _ = lookup(back, q, 0.02, N=N[:50])
        assert np.array_equal(a, b)
    raw = bytearray((tmp_path / "v1.rcb").read_bytes())
    raw[8:12] = VERSION_BINS.to_bytes(4, "little")  # a v2 label on a v1 body
    (tmp_path / "bad.rcb").write_bytes(bytes(raw))
    with pytest.raises(CacheError):
        load_brickmap(tmp_path / "bad.rcb")


def test_slab_leak_falls_to_near_zero():
    # 8 samples: filter radii as wide as 16 samples' were before the radius scale became
    # 0.71 (`reflect_kernels.FILTER_SCALE`), so the plain lookup's leak through the 5 mm
    # wall stays the size this case was built to show (16 samples: 0.7% of the light)
    res = hard_cases.leak_case(size=(80, 45), samples=8)
    assert res["front_pixels"] > 200
    assert res["bins0"]["leak"] > 0.01, res
    assert res["bins6"]["leak"] < 1e-3, res
    assert res["bins6"]["rmse"] < 0.5 * res["bins0"]["rmse"]


# ---------------------------------------------------------------------------------------
# 2. View-dependent shading: the radiance camera
# ---------------------------------------------------------------------------------------
def test_auto_radiance_camera_beats_the_scene_camera_on_both_reflectors():
    # at 96x54 a pixel spans ~8 mm on the table: a bake at twice the scene rate changes no
    # conclusion (auto 0.076 vs scene 0.151 on the table either way) and takes 2.4x less
    res = hard_cases.view_case(size=(96, 54), samples=16, reference_samples=64, rate=0.008)
    for refl in ("table", "wall"):
        e = res["rmse"][refl]
        assert e["pixels"] > 20, res
        assert e["auto"] < e["scene"], (refl, e)
        # The term evaluated at the hit beats the scene camera; against auto at 16 samples it
        # is noisier (a highlight seen along each ray's own direction), see the report.
        assert e["material"] < e["scene"], (refl, e)


def test_explicit_and_scene_radiance_cameras_still_bake(ball_scene):
    for rc in (RadianceCamera("scene"), RadianceCamera("explicit", np.array([0.0, 2, 2]))):
        sc = copy.copy(ball_scene)
        sc.hit_lighting = "radiance"  # (only that rung bakes for a radiance camera)
        sc.radiance_camera = rc
        bm = bake_scene(sc, rate=0.1).brickmap
        assert bm.meta["radiance_camera"] != "auto"
        assert finite(bm.levels[-1].data)


# ---------------------------------------------------------------------------------------
# 3. Sharp mirrors: trace_below
# ---------------------------------------------------------------------------------------
def test_trace_below_makes_cache_equal_traced(ball_scene_dict, mesh_dir):
    d = copy.deepcopy(ball_scene_dict)
    d["materials"]["floor"]["trace_below"] = 90.0
    scene = scene_from_dict(d, mesh_dir / "s.toml")
    ctx = Context.build(scene)
    bm = bake_scene(scene, rate=0.1, geometry=ctx.visible).brickmap
    a = render(ctx, "traced", 4, size=(32, 18), seed=2).image
    b = render(ctx, "cache", 4, brickmap=bm, size=(32, 18), seed=2).image
    assert np.array_equal(a, b)
    d["materials"]["floor"]["trace_below"] = 0.0
    scene = scene_from_dict(d, mesh_dir / "s.toml")
    c = render(Context(scene, ctx.visible, ctx.reflected), "cache", 4, brickmap=bm,
               size=(32, 18), seed=2).image
    assert not np.array_equal(a, c)


def test_mirror_threshold_crossing():
    rows = [{"cone": 1, "cache": 3, "traced": 1}, {"cone": 4, "cache": 2, "traced": 2},
            {"cone": 16, "cache": 1, "traced": 3}]
    assert hard_cases.crossing(rows) == pytest.approx(4.0)
    assert hard_cases.crossing([{"cone": 1, "cache": 1, "traced": 2}]) == 0.0


def test_default_trace_below_is_documented():
    import re
    from pathlib import Path

    from bake.scene.types import Material

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    documented = float(re.search(r"trace_below = ([0-9.]+)", readme).group(1))
    assert Material("m").trace_below == documented == 3.0


# ---------------------------------------------------------------------------------------
# Numerical stability (issue 7): no NaN or inf, sensible values
# ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def unit_map():
    rng = np.random.default_rng(5)
    n = 30000
    P = rng.random((n, 3))
    rad = np.c_[P[:, 0], np.ones(n), 0.5 * np.ones(n)]
    N = rng.normal(size=(n, 3))
    return build_brickmap(P, np.full(n, 1e-6), rad, 1 / 64, normals=N, normal_bins=6), P


@pytest.mark.parametrize("cone", [0.0, 1e-4, 45.0, 89.9999])
@pytest.mark.parametrize("s", [1, 16])
def test_filter_radius_at_extreme_cones(cone, s):
    h = np.array([0.0, 1e-300, 1e-12, 1.0, 1e30, -1.0])
    for kernel in ("footprint", "paper"):
        r = filter_radius(kernel, h, np.full(len(h), np.tan(np.radians(cone))), s)
        assert finite(r) and np.all(r >= 0)


@pytest.mark.parametrize("r", [0.0, 1e-300, 1e-9, 1 / 64 / 10, 1 / 64, 0.5, 1.0, 10.0, 1e300,
                               np.inf, np.nan, -1.0])
def test_lookup_radii_below_finest_and_above_root(unit_map, r):
    bm, _ = unit_map
    q = np.array([[0.5, 0.5, 0.5], [0.25, 0.7, 0.1]])
    rgb, cov = lookup(bm, q, r)
    assert finite(rgb, cov) and np.all(cov > 0.5)
    assert np.allclose(rgb[:, 1], 1.0, atol=1e-4)  # a constant channel reads back exactly
    rgb, cov = lookup(bm, q, r, N=[[0, 1, 0], [1, 1, 1]])
    assert finite(rgb, cov) and np.allclose(rgb[:, 1], 1.0, atol=1e-4)


def test_lookup_outside_the_bounds_and_at_nan(unit_map):
    bm, _ = unit_map
    q = np.array([[2.0, 0.5, 0.5], [-1e30, 0, 0], [np.nan, 0.5, 0.5], [np.inf, 0, 0]])
    for N in (None, np.tile([0, 0, 1.0], (4, 1))):
        rgb, cov = lookup(bm, q, 0.05, N=N)
        assert finite(rgb, cov) and np.all(cov == 0) and np.all(rgb == 0)


def test_points_on_voxel_brick_and_level_boundaries(unit_map):
    bm, _ = unit_map
    pts = []
    for lvl in range(bm.depth + 1):
        n = 8 << lvl
        for i in (0, 1, 7, 8, n // 2, n - 1, n):  # voxel faces, brick faces, the cube's faces
            u = i / n
            pts.append([u, u, u])
            pts.append([u, 0.5, 0.5])
    q = bm.origin + np.array(pts) * bm.size
    for lvl in range(bm.depth + 1):
        rgb, cov = lookup_level(bm, q, lvl)
        assert finite(rgb, cov) and np.all(cov > 0)
        assert np.allclose(rgb[:, 1], 1.0, atol=1e-4)
    # radii exactly on level boundaries (voxel_size(l) == r) read without a seam
    for lvl in range(bm.depth + 1):
        rgb, _ = lookup(bm, q, bm.voxel_size(lvl))
        assert finite(rgb) and np.allclose(rgb[:, 1], 1.0, atol=1e-4)


def test_tiny_weights_read_finite():
    P = np.array([[0.1, 0.1, 0.1], [0.9, 0.9, 0.9], [0.5, 0.5, 0.5]])
    for area in (1e-30, 1e-40, 1e-44):  # float32 subnormal and below
        bm = build_brickmap(P, np.full(3, area), np.ones((3, 3)), 0.05,
                            normals=np.tile([0, 1.0, 0], (3, 1)), normal_bins=6)
        for N in (None, [[0, 1.0, 0]] * 3):
            rgb, cov = lookup(bm, P, 0.01, N=N)
            assert finite(rgb, cov) and np.all(rgb <= 1.0 + 1e-5) and np.all(rgb >= 0)


def tiny_scene(mesh_dir, **material):
    d = ball_on_floor(mesh_dir)
    d["camera"]["resolution"] = [32, 18]
    d["materials"]["floor"].update(material)
    return d


def cache_and_traced(d, mesh_dir, samples=4, rate=0.1, size=(32, 18), seed=0):
    scene = scene_from_dict(d, mesh_dir / "s.toml")
    ctx = Context.build(scene)
    bm = bake_scene(scene, rate=rate, geometry=ctx.visible).brickmap
    c = render(ctx, "cache", samples, brickmap=bm, size=size, seed=seed)
    t = render(ctx, "traced", samples, size=size, seed=seed)
    return c, t


@pytest.mark.parametrize("cone", [0.0, 1e-4, 89.9])
@pytest.mark.parametrize("samples", [1, 3])
def test_extreme_cones_and_one_sample_render_finite(mesh_dir, cone, samples):
    d = tiny_scene(mesh_dir, cone=cone, trace_below=0.0)
    c, t = cache_and_traced(d, mesh_dir, samples)
    assert finite(c.image, t.image) and c.reflector.any()
    assert np.all(c.image >= 0) and np.all(t.image >= 0)


def test_ggx_extremes_render_finite(mesh_dir):
    for rough in (0.0, 1e-4, 1.0):
        d = tiny_scene(mesh_dir, lobe="ggx", roughness=rough, trace_below=0.0)
        c, t = cache_and_traced(d, mesh_dir, 2)
        assert finite(c.image, t.image)


def test_contact_and_grazing_views(mesh_dir):
    """The ball touches the floor (h -> 0 at the contact); the camera grazes the floor."""
    d = tiny_scene(mesh_dir)
    d["objects"][1]["transform"]["translate"] = [0.0, 0.5, 0.0]  # resting: bottom at y = 0
    d["camera"]["position"] = [0.0, 0.02, 4.0]
    d["camera"]["look_at"] = [0.0, 0.0, 0.0]
    c, t = cache_and_traced(d, mesh_dir, 4)
    assert finite(c.image, t.image) and c.reflector.any()
    m = c.reflector
    assert np.sqrt(np.mean((c.image[m] - t.image[m]) ** 2)) < 0.5


@pytest.mark.parametrize("scale,offset", [(1e-4, 0.0), (1e5, 0.0), (1.0, 1e6)])
def test_extreme_scale_and_distance_from_origin(mesh_dir, scale, offset):
    d = transformed(tiny_scene(mesh_dir), scale, (offset, offset, offset))
    c, t = cache_and_traced(d, mesh_dir, 4, rate=0.1 * scale)
    assert finite(c.image, t.image) and c.reflector.sum() > 50
    base_c, _ = cache_and_traced(tiny_scene(mesh_dir), mesh_dir, 4)
    m = c.reflector & base_c.reflector
    assert np.sqrt(np.mean((c.image[m] - base_c.image[m]) ** 2)) < 0.05


def write_obj(path, verts, faces, normals=None):
    lines = [f"v {x} {y} {z}" for x, y, z in verts]
    if normals is not None:
        lines += [f"vn {x} {y} {z}" for x, y, z in normals]
        lines += [f"f {a + 1}//{a + 1} {b + 1}//{b + 1} {c + 1}//{c + 1}" for a, b, c in faces]
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def test_hostile_meshes_render_finite(mesh_dir):
    """Degenerate, sliver and zero-area triangles; coincident faces; a non-manifold fan (three
    triangles on one edge); flipped and zero normals; rays starting on shared edges."""
    V = [[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1], [0, 0, 0],  # a fan around the centre
         [0, 1, 0], [0, 1, -1], [0.5, 0.5, 0.5], [0, 0.5, 0.5 + 1e-9], [1, 1, 1]]
    F = [[0, 4, 1], [1, 4, 2], [2, 4, 3], [3, 4, 0],  # floor: 4 triangles, shared edges
         [4, 5, 6], [4, 5, 9], [4, 5, 7],  # three triangles sharing edge 4-5: non-manifold
         [4, 5, 6],  # a coincident duplicate
         [7, 7, 8], [7, 8, 8], [4, 4, 4],  # degenerate and zero-area
         [7, 8, 9]]  # a sliver
    Nrm = np.zeros((len(V), 3))
    Nrm[:5] = [0, -1, 0]  # flipped (points under the floor)
    Nrm[5:] = 0.0  # missing
    write_obj(mesh_dir / "hostile.obj", V, F, Nrm)
    d = tiny_scene(mesh_dir, trace_below=0.0)
    d["objects"].append({"name": "hostile", "mesh": "hostile.obj", "material": "ball",
                         "transform": {"translate": [0.0, 0.01, 0.0], "scale": 0.5}})
    c, t = cache_and_traced(d, mesh_dir, 4)
    assert finite(c.image, t.image) and np.all(c.image >= 0)
    # Camera placed exactly on the fan's centre vertex direction: rays from shared edges.
    d["camera"]["position"] = [0.0, 2.0, 0.0]
    d["camera"]["look_at"] = [0.0, 0.0, 0.0]
    d["camera"]["up"] = [0.0, 0.0, -1.0]
    c, t = cache_and_traced(d, mesh_dir, 4)
    assert finite(c.image, t.image)


def test_hard_cases_markdown_section():
    rows = [{"cone": 1.0, "cache": 3.0, "traced": 1.0}, {"cone": 8.0, "cache": 1.0, "traced": 2.0}]
    hc = {"leak": {"bins0": {"leak": 0.04, "bytes": 10, "lookups_per_s": 5e6},
                   "bins6": {"leak": 0.0, "bytes": 30, "lookups_per_s": 1e6}},
          "view": {"rmse": {r: {"hand": 0.1, "scene": 0.2, "auto": 0.1, "material": 0.05} for r in
                            ("table", "wall")}},
          "mirror": {"samples": 16, "reference_samples": 256, "rows": rows,
                     "threshold": hard_cases.crossing(rows)}}
    md = hard_cases.markdown(hc)
    assert md.startswith("## Hard cases") and "| 0.04 | 0 |" in md and "wall" in md
    assert "| | RMSE (auto -> material rung) | 0.1 | 0.05 |" in md
