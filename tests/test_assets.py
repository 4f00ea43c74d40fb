"""Procedural meshes checked against closed-form areas and volumes, not against themselves."""

import importlib.util
import inspect
from pathlib import Path

import numpy as np
import pytest
import trimesh

from bake.scene.generators import GENERATORS, box, lathe, plane, pot, potato, slab, sphere, tube

ROOT = Path(__file__).resolve().parents[1]
CLOSED = ["box", "sphere", "potato", "lathe", "pot", "pan", "cup", "bottle", "slab", "tube"]


def merged(m):
    """Same surface with seam duplicates merged by position (trimesh's default processing)."""
    return trimesh.Trimesh(np.asarray(m.vertices), np.asarray(m.faces))


def ngon_factor(n):
    """Area of a regular n-gon inscribed in the unit circle over the circle's area.

    Each quad of a revolved profile is planar, so a lathe mesh is exactly the solid whose
    cross-sections are these n-gons: its volume is this factor times the smooth volume.
    """
    return n * np.sin(2 * np.pi / n) / (2 * np.pi)


def pappus_volume(profile):
    """Volume of revolution of the closed polygon `profile` (closed through the axis)."""
    r, y = np.asarray(profile, float).T
    r1, y1 = np.roll(r, -1), np.roll(y, -1)
    # integral of r dA over the polygon (Green's theorem), times 2 pi
    return abs(2 * np.pi * np.sum((r * y1 - r1 * y) * (r + r1)) / 6.0)


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_every_generator_default_mesh_is_well_formed(name):
    sig = inspect.signature(GENERATORS[name])
    assert all(p.default is not inspect.Parameter.empty for p in sig.parameters.values())
    m = GENERATORS[name]()
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    assert np.isfinite(v).all() and 0 < len(f) <= 5000
    uv = np.asarray(m.visual.uv)
    assert uv.shape == (len(v), 2) and uv.min() >= 0.0 and uv.max() <= 1.0
    vn = np.asarray(m.vertex_normals)
    np.testing.assert_allclose(np.linalg.norm(vn, axis=1), 1.0, atol=1e-9)
    # smooth normals side with their faces: no vertex normal points into the surface
    fn = m.face_normals
    assert (np.einsum("ijk,ik->ij", vn[f], fn) > 0.3).all()
    if name in CLOSED:
        mm = merged(m)
        assert mm.is_watertight and mm.is_winding_consistent
        assert m.volume > 0  # outward winding


def test_plane_area_orientation_and_uv():
    m = plane(width=2.0, depth=0.5, subdivisions=4)
    assert m.area == pytest.approx(1.0)
    np.testing.assert_allclose(m.face_normals, np.tile([0.0, 1.0, 0.0], (len(m.faces), 1)))
    np.testing.assert_allclose(m.bounds, [[-1.0, 0.0, -0.25], [1.0, 0.0, 0.25]])
    # u follows +X, v follows -Z
    v, uv = np.asarray(m.vertices), m.visual.uv
    np.testing.assert_allclose(uv[:, 0], v[:, 0] / 2.0 + 0.5)
    np.testing.assert_allclose(uv[:, 1], 0.5 - v[:, 2] / 0.5)
    assert len(m.faces) == 2 * 4 * 4
    metric = plane(width=2.0, depth=0.5, subdivisions=4, uv_metres=True)
    np.testing.assert_allclose(metric.visual.uv, uv * [2.0, 0.5])


@pytest.mark.parametrize("sub", [1, 3])
def test_box_area_volume(sub):
    a, b, c = 0.3, 0.5, 0.7
    m = box(extents=(a, b, c), subdivisions=sub)
    assert m.area == pytest.approx(2 * (a * b + b * c + c * a))
    assert m.volume == pytest.approx(a * b * c)
    np.testing.assert_allclose(m.bounds, [[-a / 2, -b / 2, -c / 2], [a / 2, b / 2, c / 2]])
    # convex and centred: every face normal points away from the centre
    centres = m.triangles_center
    assert (np.einsum("ij,ij->i", centres, m.face_normals) > 0).all()


def test_slab_is_thin_along_z():
    m = slab(width=0.4, height=0.2, thickness=0.01)
    np.testing.assert_allclose(m.extents, [0.4, 0.2, 0.01])
    assert m.volume == pytest.approx(0.4 * 0.2 * 0.01)


def test_sphere_area_volume_converge():
    r = 0.3
    errs = []
    for sub in (12, 24, 48):
        m = sphere(radius=r, subdivisions=sub)
        errs.append((abs(m.area / (4 * np.pi * r**2) - 1),
                     abs(m.volume / (4 / 3 * np.pi * r**3) - 1)))
        np.testing.assert_allclose(np.linalg.norm(m.vertices, axis=1), r, rtol=1e-12)
        np.testing.assert_allclose(m.vertex_normals, m.vertices / r, atol=1e-12)
    assert errs[1][0] < 0.01 and errs[1][1] < 0.015  # default tessellation
    assert errs[2][0] < errs[1][0] < errs[0][0] and errs[2][1] < errs[1][1] < errs[0][1]


def test_lathe_volume_matches_pappus():
    # cylinder with a conical roof and an overhang, walked with the outside on the right
    prof = [[0.0, 0.0], [0.05, 0.0], [0.05, 0.08], [0.07, 0.09], [0.0, 0.15]]
    for seg in (8, 32):
        m = lathe(prof, segments=seg)
        assert merged(m).is_watertight
        assert m.volume == pytest.approx(pappus_volume(prof) * ngon_factor(seg), rel=1e-9)


def test_lathe_uv_is_angle_and_arc_length():
    prof = [[0.0, 0.0], [0.1, 0.0], [0.1, 0.3]]  # arc lengths 0.1 then 0.3
    m = lathe(prof, segments=4)
    v, uv = np.asarray(m.vertices), m.visual.uv
    ring = np.isclose(v[:, 1], 0.0) & np.isclose(np.hypot(v[:, 0], v[:, 2]), 0.1)
    np.testing.assert_allclose(uv[ring, 1], 0.25)
    top = np.isclose(v[:, 1], 0.3)
    np.testing.assert_allclose(uv[top, 1], 1.0)
    # u = angle / 360 with z = -r sin(angle): a quarter turn sits at -Z
    quarter = ring & np.isclose(uv[:, 0], 0.25)
    np.testing.assert_allclose(v[quarter][:, [0, 2]], [[0.0, -0.1]] * quarter.sum(), atol=1e-12)


def test_lathe_crease_splits_normals():
    m = lathe([[0.0, 0.0], [0.05, 0.0], [0.05, 0.1], [0.0, 0.1]], segments=16)
    v, vn = np.asarray(m.vertices), np.asarray(m.vertex_normals)
    corner = np.isclose(v[:, 1], 0.0) & np.isclose(np.hypot(v[:, 0], v[:, 2]), 0.05)
    # the bottom corner has a copy facing down and a copy facing out, nothing in between
    ny = np.round(vn[corner, 1], 9)
    assert set(ny) == {-1.0, 0.0}


def test_pot_body_volume_and_handles():
    R, H, w, seg = 0.1, 0.12, 0.004, 48
    body = pot(radius=R, height=H, wall=w, segments=seg, handles=False)
    # profile volume from Pappus, rim excluded, is a strict lower bound; the rolled rim adds
    # a half torus of radius w/2 at radius R - w/2
    shell = np.pi * R**2 * H - np.pi * (R - w) ** 2 * (H - w)
    rim = 0.5 * np.pi * (w / 2) ** 2 * 2 * np.pi * (R - w / 2)
    assert body.volume == pytest.approx((shell + rim) * ngon_factor(seg), rel=2e-3)
    full = pot(radius=R, height=H, wall=w, segments=seg)
    assert full.volume > body.volume
    assert full.bounds[1, 0] > R * 1.2 and full.bounds[0, 0] < -R * 1.2  # two handles


def test_tube_straight_volume_area():
    r, L, n = 0.02, 0.3, 16
    m = tube(path=[[0, 0, 0], [0, 0, L]], radius=r, segments=n)
    poly_area = 0.5 * n * r * r * np.sin(2 * np.pi / n)
    assert m.volume == pytest.approx(poly_area * L, rel=1e-9)
    side = n * 2 * r * np.sin(np.pi / n) * L
    assert m.area == pytest.approx(side + 2 * poly_area, rel=1e-9)


def test_bent_tube_is_closed_and_outward():
    t = np.linspace(0, np.pi, 20)
    m = tube(path=np.c_[np.cos(t), np.sin(t), 0 * t] * 0.1, radius=0.01, segments=10)
    assert merged(m).is_watertight and m.volume > 0
    # the ring keeps its radius around the bent path
    centre_dist = np.abs(np.hypot(m.vertices[:, 0], m.vertices[:, 1]) - 0.1)
    assert centre_dist.max() <= 0.01 + 1e-9


def test_potato_deterministic_and_seeded():
    a, b, c = potato(seed=3), potato(seed=3), potato(seed=4)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.vertex_normals, b.vertex_normals)
    assert not np.allclose(a.vertices, c.vertices)
    # lumpy, not an exact ellipsoid, and about the requested size
    ell = a.vertices / np.array([0.04 * 1.5, 0.04 * 0.85, 0.04])
    rr = np.linalg.norm(ell, axis=1)
    assert 0.02 < rr.std() and 0.7 < rr.min() and rr.max() < 1.3
    smooth = potato(lumpiness=0.0)
    e = smooth.vertices / np.array([0.06, 0.034, 0.04])
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, rtol=1e-9)


def _load_generate():
    spec = importlib.util.spec_from_file_location("gen", ROOT / "assets" / "generate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_committed_spoon_glb_loads_and_is_current():
    path = ROOT / "assets" / "meshes" / "spoon.glb"
    data = path.read_bytes()
    assert len(data) < 100_000
    scene = trimesh.load(path)
    (m,) = scene.geometry.values()
    assert m.visual.uv.shape == (len(m.vertices), 2)
    assert merged(m).is_watertight and m.volume > 0
    # the committed file is the script's current output (float32 in the file)
    fresh = _load_generate().ladle()
    np.testing.assert_array_equal(m.faces, fresh.faces)
    for got, want in ((m.vertices, fresh.vertices), (m.visual.uv, fresh.visual.uv),
                      (m.vertex_normals, fresh.vertex_normals)):
        np.testing.assert_allclose(got, want, atol=1e-6)
