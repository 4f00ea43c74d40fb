"""The beauty pass's per-fragment material against its Python definitions: the GLSL copies of
`bake.scene.noise`'s hashes (exact), `bake.scene.textures`' kinds and `bake.scene.detail`'s
bump (float32 GLSL against float64 numpy at the same float32 points, to tolerances argued
below), the fragments' wiring against the CPU's material at the traced hits, and a beauty
shot against the CPU's own shading. Failing images go to VIEWER_FAILURES (`dump`)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_viewer import _grow, _settings, dump

from bake.render.shade import material_arrays
from bake.scene import noise
from bake.scene.detail import SCRATCH_DEFAULTS, perturb_normal
from bake.scene.load import load_scene, scene_from_dict
from bake.scene.textures import evaluate_texture
from bake.scene.types import Material
from preview.reflect import Context
from preview.viewer import textures_gl
from preview.viewer.renderer import Renderer
from tests.conftest import ball_on_floor

ROOT = Path(__file__).resolve().parents[1]
KITCHEN = ROOT / "assets" / "kitchen.toml"
POTATO = ROOT / "assets" / "potato.toml"
# Colours: float32 keeps 2^-24 of a lattice coordinate; the finest noise lattice reaches
# |q| ~ 2e3 (tile speckle: 40 a tile, 4x at the last octave), so positions carry ~1.2e-4 of
# lattice error, times the noise's slope (<~ 2.5) and the colour's weight on it (<~ 0.4):
# ~1e-4 (measured 1.1e-4 at worst). 1e-3 keeps a 10x margin and is under one 8-bit sRGB step
# for linear values above 0.05.
COLOUR_TOL = 1e-3
# Normals: dents are smooth (measured worst 1e-5 rad). Scratches are steep V-grooves whose
# slope turns by 2 / width^2 (~70) per unit of noise, and at 400 grooves a metre the noise's
# lattice coordinates reach ~1e3, where float32 loses ~1e-4: ~1e-3 rad at the default depth
# 0.3, in proportion to depth (measured 99.9th percentile 1.4e-3 at depth 0.6). So 1e-3 rad x
# max(1, depth / 0.3): a twentieth of a degree, far under what a highlight shows.
NORMAL_TOL = 1e-3
# Points allowed past the tolerance: where float32 rounding moves a point across a
# discontinuity (a floor: tile, checker square, Worley cell; the density threshold of an eye;
# the crease at a scratch's zero crossing), a set of measure ~ rounding error x crossings.
OUTLIERS = 1e-3
SHOT = (320, 180)


@pytest.fixture(scope="module")
def kitchen():
    return load_scene(KITCHEN)


def _surface_points(objects, n, seed=0):
    """n float32 (uv, P, unit N) on the objects' triangles (uniform barycentrics)."""
    rng = np.random.default_rng(seed)
    out = []
    for o in objects:
        tri = o.faces[rng.integers(0, len(o.faces), n // len(objects))]
        w = rng.dirichlet([1, 1, 1], len(tri))
        uv, P, N = (np.einsum("ij,ijk->ik", w, a[tri]) for a in (o.uv, o.vertices, o.normals))
        out.append((uv, P, N / np.linalg.norm(N, axis=1, keepdims=True)))
    return [np.concatenate(x).astype(np.float32) for x in zip(*out, strict=True)]


def _beyond(err, tol):
    """Fraction of points past tol, asserting something is measured at all."""
    assert len(err) > 1000
    return float(np.mean(err > tol))


def test_hashes_match_exactly(gl):
    """splitmix64 cell hashes in uvec2 arithmetic equal numpy's uint64 bit for bit, 2D and 3D,
    negative cells included; to_unit is numpy's truncated to 24 bits."""
    rng = np.random.default_rng(1)
    cells = rng.integers(-2**20, 2**20, (20000, 3))
    P = cells.astype(np.float32) + 0.5  # floor(P) is the cell, exactly
    seed = 123456789
    mat = Material("m", texture={"kind": "tiles", "seed": seed})
    got = textures_gl.probe(gl, mat, P[:, :2], P, np.tile([0, 1, 0], (len(P), 1)))
    h3, h2 = noise.hash_cells(cells, seed), noise.hash_cells(cells[:, :2], seed)
    assert np.array_equal(got.hash3, h3), f"{np.mean(got.hash3 != h3):.1%} of 3D hashes differ"
    assert np.array_equal(got.hash2, h2), f"{np.mean(got.hash2 != h2):.1%} of 2D hashes differ"
    unit = np.stack([noise.to_unit(h3, c) for c in range(4)], -1)
    assert np.array_equal(got.unit, np.floor(unit * 2**24) / 2**24)


def _textures(kitchen):
    """(name, Material) of every procedural kind: the kitchen's own, defaults, other seeds."""
    mats = [(f"kitchen {o.name}", o.material) for o in kitchen.objects
            if o.material.texture is not None]
    mats += [(kind, Material(kind, texture={"kind": kind}, diffuse=0.7))
             for kind in ("constant", "checker", "tiles", "wood", "spots")]
    mats += [("tiles seed 99", Material("t", texture={"kind": "tiles", "seed": 99,
                                                      "tile_size": 0.03}))]
    return mats


def test_textures_match_python(gl, kitchen):
    """Every procedural kind per point against `evaluate_texture` at the same float32 points
    (on the kitchen's surfaces: its uvs and world positions), times diffuse."""
    # (not the groom's triangles: their u is a strand number, in the thousands, where float32
    # cannot hold a tile's speckle, ~1e4 lattice units a uv unit; meshes' uvs are near [0, 1])
    uv, P, N = _surface_points([o for o in kitchen.objects if o.hair is None], 24000)
    uv = uv * np.float32(3.0) - np.float32(1.0)  # negative uvs and several tiles too
    failures = []
    for name, m in _textures(kitchen):
        got = textures_gl.probe(gl, m, uv, P, N).albedo
        params = {k: v for k, v in m.texture.items() if k != "kind"}
        want = evaluate_texture(m.texture["kind"], params, uv.astype(np.float64),
                                P.astype(np.float64)) * m.diffuse
        err = np.abs(got - want).max(axis=1)
        if m.texture["kind"] != "constant":
            assert want.std(axis=0).max() > 10 * COLOUR_TOL, f"{name}: the points see no pattern"
        if _beyond(err, COLOUR_TOL) > OUTLIERS:
            failures.append(f"{name}: {_beyond(err, COLOUR_TOL):.2%} of points off by more than "
                            f"{COLOUR_TOL} (worst {err.max():.3g})")
    assert not failures, "; ".join(failures)


def test_image_texture_matches_python(gl, tmp_path):
    """An image texture is the file's pixels, bilinear and wrapping, v = 0 at the bottom row.
    GL may weigh the taps with 8 fractional bits (NVIDIA does): 2^-8 of a texel step."""
    from PIL import Image

    rng = np.random.default_rng(2)
    Image.fromarray(rng.integers(0, 256, (7, 11, 3), dtype=np.uint8)).save(tmp_path / "i.png")
    m = Material("img", texture={"kind": "image", "file": str(tmp_path / "i.png"),
                                 "scale": [2.0, 1.5]})
    uv = rng.uniform(-2, 2, (5000, 2)).astype(np.float32)
    got = textures_gl.probe(gl, m, uv, np.zeros((5000, 3), np.float32),
                            np.tile(np.float32([0, 1, 0]), (5000, 1))).albedo
    want = evaluate_texture("image", {k: v for k, v in m.texture.items() if k != "kind"},
                            uv.astype(np.float64), np.zeros((5000, 3)))
    err = np.abs(got - want).max(axis=1)
    assert _beyond(err, 2**-8 + 1e-5) == 0, f"worst {err.max():.3g}"


def test_bump_matches_detail(gl, kitchen):
    """Dents, scratches and both, as `perturb_normal`, on the kitchen's dented and scratched
    objects (their own parameters) and with other seeds."""
    detailed = [o for o in kitchen.objects if o.material.dents or o.material.scratches]
    uv, P, N = _surface_points(detailed, 24000, seed=3)
    cases = [(o.name, o.material) for o in detailed]
    cases += [("dents", Material("d", dents={"seed": 7})),
              ("scratches", Material("s", scratches={"seed": 8, "direction": [0, 1, 1]})),
              ("both", Material("b", dents={"amplitude": 0.004, "scale": 0.02},
                                scratches={"depth": 0.6}))]
    failures = []
    for name, m in cases:
        got = textures_gl.probe(gl, m, uv, P, N).normal.astype(np.float64)
        want = perturb_normal(P.astype(np.float64), N.astype(np.float64), m.dents, m.scratches)
        err = np.linalg.norm(got - want, axis=1)  # the chord: the angle, for small angles
        tilt = np.linalg.norm(want - N, axis=1)
        assert np.median(tilt) > 10 * NORMAL_TOL, f"{name}: the bump hardly tilts"
        depth = (m.scratches or {}).get("depth", SCRATCH_DEFAULTS["depth"])
        tol = NORMAL_TOL * max(1.0, depth / 0.3)
        if _beyond(err, tol) > OUTLIERS:
            failures.append(f"{name}: {_beyond(err, tol):.2%} of normals off by more "
                            f"than {tol:.3g} rad (worst {err.max():.3g})")
    assert not failures, "; ".join(failures)


def test_fragments_take_the_material_at_their_hit(gl, kitchen):
    """Lit only by a white environment, a beauty pixel is emission + albedo, which must be
    the CPU's material (`material_arrays`) at that pixel's traced hit: the uv, P and object
    each fragment is given (not the corners' colours)."""
    scene = replace(kitchen, lights=[], environment=replace(kitchen.environment,
                                                            color=np.ones(3)))
    w, h = SHOT
    r = Renderer(gl, scene)
    r.draw(_settings(mode="beauty"), SHOT)
    frame = r.read_linear()[..., :3]
    cp, _ = Context.build(scene).camera_pass(w, h)
    albedo, emission, _, _ = material_arrays(scene, cp.surf)
    want = np.zeros((w * h, 3))
    want[cp.pix] = albedo + emission
    want = want.reshape(h, w, 3)
    hit = np.zeros(w * h, bool)
    hit[cp.pix] = True
    hit = hit.reshape(h, w)
    inner = hit & ~_grow(~hit)
    objs = np.full(w * h, -1)
    objs[cp.pix] = cp.surf.obj
    objs = objs.reshape(h, w)
    inner &= ~_grow(objs != np.roll(objs, 1, axis=1)) & ~_grow(objs != np.roll(objs, 1, axis=0))
    rel = np.abs(frame - want).max(axis=2)[inner] / np.maximum(want.max(axis=2)[inner], 1e-2)
    if not (np.median(rel) < 0.01 and np.mean(rel < 0.05) > 0.97):
        where = dump("beauty_albedo", image=frame, reference=want,
                     difference=np.abs(frame - want))
        pytest.fail(f"beauty albedo off the CPU's at the hits: median rel {np.median(rel):.3f}, "
                    f"{np.mean(rel < 0.05):.1%} within 5%; see {where}")


# Beauty against the CPU's own shading (preview render --component own's), 320x180 linear
# RMSE, measured on llvmpipe: with the textures at the corners and face-interpolated normals
# (before) and per fragment (now). Each bound sits halfway between the two, so corners fail it
# and a driver's float differences pass it; what stays is the viewer's simpler lighting (no
# shadows, no AO, area lights as points at their centres).
#   scene    region       before   now
#   kitchen  image        0.119    0.061
#   kitchen  backsplash   0.167    0.057   (tiles)
#   kitchen  board        0.120    0.092   (wood)
#   potato   potato       0.096    0.062   (spots)
BOUNDS = [(KITCHEN, None, 0.090), (KITCHEN, "backsplash", 0.112), (KITCHEN, "board", 0.106),
          (POTATO, "potato", 0.079)]


@pytest.mark.parametrize("path, region, bound", BOUNDS,
                         ids=[f"{p.stem}-{r or 'image'}" for p, r, _ in BOUNDS])
def test_beauty_is_closer_to_own_shading(gl, path, region, bound):
    scene = load_scene(path)
    w, h = SHOT
    cp, _ = Context.build(scene).camera_pass(w, h)
    own = cp.image.reshape(h, w, 3)
    r = Renderer(gl, scene)
    r.draw(_settings(mode="beauty"), SHOT)
    frame = r.read_linear()[..., :3]
    mask = np.ones((h, w), bool)
    if region is not None:
        objs = np.full(w * h, -1)
        objs[cp.pix] = cp.surf.obj
        mask = objs.reshape(h, w) == [o.name for o in scene.objects].index(region)
        assert mask.sum() > 500
    rmse = float(np.sqrt(np.mean((frame - own)[mask] ** 2)))
    if not rmse < bound:
        where = dump(f"beauty_own_{path.stem}_{region}", image=frame, reference=own,
                     difference=np.abs(frame - own))
        pytest.fail(f"{path.stem} {region or 'image'}: RMSE {rmse:.4f} against own shading, "
                    f"bound {bound}; see {where}")


def test_fragment_detail_off_draws_the_corners(gl, mesh_dir):
    """`Settings.fragment_detail` off: the kitchen's beauty is the corners' look again,
    farther from the CPU's own shading than the bound the per-fragment frame meets (BOUNDS);
    a scene with no texture and no dents draws the same frame either way."""
    w, h = SHOT
    scene = load_scene(KITCHEN)
    own = Context.build(scene).camera_pass(w, h)[0].image.reshape(h, w, 3)
    r = Renderer(gl, scene)
    frames = {}
    for detail in (True, False):
        r.draw(_settings(mode="beauty", fragment_detail=detail), SHOT)
        frames[detail] = r.read_linear()[..., :3]
    err = {d: float(np.sqrt(np.mean((f - own) ** 2))) for d, f in frames.items()}
    bound = BOUNDS[0][2]
    assert err[True] < bound < err[False], err
    plain = scene_from_dict(ball_on_floor(mesh_dir), mesh_dir / "plain.toml")
    r = Renderer(gl, plain)
    for detail in (True, False):
        r.draw(_settings(mode="beauty", fragment_detail=detail), SHOT)
        frames[detail] = r.read_linear()[..., :3]
    np.testing.assert_allclose(frames[False], frames[True], atol=1e-6)
