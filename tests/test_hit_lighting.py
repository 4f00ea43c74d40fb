"""The hit-lighting rungs (bake.render.hit_lighting): what a cached read returns at a hit.

Truth here: the moments' definition on an unoccluded plane, the vMF convolution against
numerical integration, the diffuse part identical between the rungs' bakes, and a glossy
sphere seen in a near-mirror: the ``material`` rung matches the traced reference to noise
where the seed's ``radiance`` rung, baked for another view, cannot.
"""

from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
import pytest
import tomli_w

from bake.cache.brickmap import lookup
from bake.cli import main as bake_main
from bake.errors import SceneError
from bake.pipeline.bakery import bake_scene
from bake.render.geometry import Surface
from bake.render.hit_lighting import LightMoments, at_hit, channels
from bake.render.shade import shade
from bake.render.specular_kernels import _kappa, spread_ratio
from bake.scene.load import scene_from_dict
from bake.scene.types import Light
from preview.cli import main as preview_main
from preview.metrics import rmse
from preview.reflect import Context, render
from tests.conftest import ball_on_floor


def test_moments_of_a_directional_light_on_a_plane(ball_scene):
    """Unoccluded, lit by one directional light of unit irradiance: E = cos, M = E * l."""
    scene = ball_scene
    scene.lights = [scene.lights[1]]  # the directional one
    scene.environment.color = np.zeros(3)
    geometry = Context.build(scene).visible
    k = 50
    rng = np.random.default_rng(0)
    P = np.c_[rng.uniform(-1.5, 1.5, k), np.zeros(k), rng.uniform(1.0, 1.9, k)]  # floor top
    N = np.tile([0.0, 1.0, 0.0], (k, 1))
    surf = Surface(P, N, N, np.zeros((k, 2)), np.zeros(k, np.int64))
    m = LightMoments.zeros(k, 1)
    shade(scene, geometry, surf, N, rng, face_forward=False, moments=m)
    light = scene.lights[0]
    lhat = -light.direction / np.linalg.norm(light.direction)
    np.testing.assert_allclose(m.E[:, 0], light.intensity * lhat[1], rtol=1e-6)
    np.testing.assert_allclose(m.M[:, 0], m.E[:, 0, None] * lhat, rtol=1e-6)
    assert m.channels().shape == (k, 4) and channels("material", 1) == 7


@pytest.mark.parametrize("rho, n", [(0.99, 40.0), (0.95, 80.0), (0.8, 20.0)])
def test_spread_ratio_against_numerical_convolution(rho, n):
    """<f>_vMF / f(mu) by quadrature over the sphere, f = exp(kappa_s (r.l - 1))."""
    kl, ks = _kappa(rho), n / 4
    # mean resultant length of the fitted concentration is rho (the inversion is Banerjee's)
    assert 1 / np.tanh(kl) - 1 / kl == pytest.approx(rho, rel=0.02)
    # quadrature in (theta, phi) about mu = +z; r at angle a from mu
    t = np.linspace(0, np.pi, 2001)[:, None]
    p = np.linspace(0, 2 * np.pi, 721)[None, :]
    l = np.stack(np.broadcast_arrays(np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)))
    w = np.sin(t) * (t[1] - t[0]) * (p[0, 1] - p[0, 0])
    dens = kl / (4 * np.pi * np.sinh(kl)) * np.exp(kl * l[2])
    for a in (0.0, 0.15, 0.4):
        r = np.array([np.sin(a), 0.0, np.cos(a)])
        f = np.exp(ks * (np.tensordot(r, l, 1) - 1))
        conv = float((dens * f * w).sum())
        want = conv / np.exp(ks * (np.cos(a) - 1))
        assert spread_ratio(kl, ks, np.cos(a)) == pytest.approx(want, rel=0.12)


def _glossy_ball(mesh_dir, **scene_keys):
    d = ball_on_floor(mesh_dir)
    d["lights"] = [{"type": "point", "position": [1.5, 2.5, 1.0], "intensity": 6.0}]
    d["environment"] = {"color": [0.02, 0.02, 0.02]}
    d["materials"]["ball"] = {"color": [0.3, 0.1, 0.05], "specular": 0.8, "shininess": 60.0}
    # a near-mirror floor: a narrow cone that is still read from the cache
    d["materials"]["floor"] = {"color": [0.05, 0.05, 0.05], "reflectivity": 0.9,
                               "cone": 4.0, "trace_below": 0.0}
    # every hit read (no near field): the rungs differ only in what a read returns
    d["scene"].update(rate=0.02, **{"near_field": 0.0, **scene_keys})
    return d


def test_material_rung_matches_traced_where_baked_radiance_cannot(mesh_dir):
    size, s = (64, 36), 16
    base = _glossy_ball(mesh_dir)
    scene = scene_from_dict(copy.deepcopy(base), mesh_dir / "s.toml")
    ctx = Context.build(scene)
    ref = render(ctx, "traced", 256, size=size, seed=5)
    errors = {}
    for rung, camera in (("material", None), ("radiance", [0.0, 5.0, -4.0])):
        d = copy.deepcopy(base)
        d["scene"]["hit_lighting"] = rung
        if camera is not None:  # baked for a direction the floor never reflects
            d["radiance_camera"] = {"mode": "explicit", "position": camera}
        sc = scene_from_dict(d, mesh_dir / "s.toml")
        bm = bake_scene(sc, geometry=ctx.visible).brickmap
        assert bm.meta["hit_lighting"] == rung
        img = render(Context(sc, ctx.visible, ctx.reflected), "cache", s, brickmap=bm,
                     size=size, seed=1).image
        errors[rung] = rmse(img, ref.image, ref.reflector)
    noise = rmse(render(ctx, "traced", 256, size=size, seed=6).image, ref.image, ref.reflector)
    assert errors["material"] < 3 * noise + 2e-3, (errors, noise)
    assert errors["radiance"] > 2 * errors["material"], errors


def test_diffuse_part_is_the_same_bake_in_both_rungs(mesh_dir):
    """A scene with no specular term: the material rung's D equals the radiance rung's
    radiance exactly (same samples), and its at-hit evaluation adds nothing."""
    d = ball_on_floor(mesh_dir)
    d["materials"]["ball"]["specular"] = 0.0
    maps = {}
    for rung in ("radiance", "material"):
        d["scene"]["hit_lighting"] = rung
        d["radiance_camera"] = {"mode": "scene"}
        maps[rung] = bake_scene(scene_from_dict(copy.deepcopy(d), mesh_dir / "s.toml")).brickmap
    P = np.random.default_rng(1).uniform(-0.5, 0.5, (400, 3)) + [0, 0.5, 0]
    a, _ = lookup(maps["radiance"], P, 0.02)
    b, _ = lookup(maps["material"], P, 0.02)
    assert b.shape[1] == channels("material", len(d["lights"]))
    np.testing.assert_allclose(b[:, :3], a, rtol=1e-5, atol=1e-7)


def test_unknown_rung_is_a_scene_error(mesh_dir):
    d = ball_on_floor(mesh_dir)
    d["scene"]["hit_lighting"] = "lumen"
    with pytest.raises(SceneError, match="hit_lighting"):
        scene_from_dict(d, mesh_dir / "s.toml")


def test_commands_read_and_bake_the_rung_asked_for(mesh_dir, tmp_path, capsys, gl):
    """--hit-lighting on render and shot: bakes that rung, refuses a cache of another, and the
    viewer shows a material map's view-independent part."""
    scene_file = mesh_dir / "scene.toml"
    scene_file.write_text(tomli_w.dumps(_glossy_ball(mesh_dir, hit_lighting="radiance")))
    cache = tmp_path / "m.rcache"
    d = _glossy_ball(mesh_dir, hit_lighting="material")
    (mesh_dir / "material.toml").write_text(tomli_w.dumps(d))
    assert bake_main([str(mesh_dir / "material.toml"), "-o", str(cache), "--json"]) == 0
    out = tmp_path / "r.png"
    base = ["render", str(scene_file), "--method", "cache", "--samples", "2", "--size", "16x9",
            "-o", str(out)]
    capsys.readouterr()
    assert preview_main(base + ["--cache", str(cache)]) == 2  # this file asks for radiance
    err = capsys.readouterr().err
    assert "'material' hit-lighting rung" in err and "Traceback" not in err
    assert preview_main(base + ["--cache", str(cache), "--hit-lighting", "material"]) == 0
    assert preview_main(base + ["--hit-lighting", "material", "--json"]) == 0  # bakes it
    shot = tmp_path / "s.png"
    assert preview_main(["shot", str(scene_file), "--mode", "cache", "--cache", str(cache),
                         "--hit-lighting", "material", "--size", "32x18", "-o", str(shot)]) == 0
    assert shot.stat().st_size > 0


def _blinn_phong(N, wo, l, spec, n):
    h = l + wo
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    return spec * (n + 8) / (8 * np.pi) * np.maximum(np.einsum("...j,...j->...", N, h), 0) ** n


def test_area_light_highlight_is_the_lights_rectangle_not_a_vmf():
    """A glossy floor (Blinn-Phong n = 80) under a 1 m square area light, seen from views
    whose mirror directions sweep from the light's centre past its edge. The specular over
    the light (a midpoint-rule integral on a 400 x 400 grid of it, the independent truth) is
    what the at-hit rung returns from E and M, averaged over its per-hit light points: within
    3% of the peak everywhere. The moments' vMF alone puts the highlight's energy at its
    centre: 10% over it there, 25% under it near the edge (13% of the peak)."""
    light = Light(type="area", color=np.ones(3), intensity=1.0,
                  position=np.array([-0.5, 1.0, -0.5]), u=np.array([1.0, 0, 0]),
                  v=np.array([0, 0, 1.0]))  # u x v points down
    mat = SimpleNamespace(specular=0.5, shininess=80.0)
    scene = SimpleNamespace(lights=[light], objects=[SimpleNamespace(material=mat, hair=None)])
    k = 64
    P = np.zeros((k, 3))
    P[:, 0] = np.linspace(-0.3, 0.3, k)
    N = np.tile([0.0, 1.0, 0.0], (k, 1))
    ang = np.radians(np.linspace(0, 40, k))
    wo = np.c_[np.zeros(k), np.cos(ang), np.sin(ang)]
    t = (np.arange(400) + 0.5) / 400
    y = (light.position + t[:, None, None] * light.u + t[None, :, None] * light.v).reshape(-1, 3)
    l = y[None] - P[:, None]
    d2 = (l ** 2).sum(-1)
    l /= np.sqrt(d2)[..., None]
    g = l[..., 1] * l[..., 1] / d2  # cosines at the floor and at the light, area 1
    truth = (_blinn_phong(N[:, None], wo[:, None], l, 0.5, 80.0) * g).mean(1)
    V = np.zeros((k, 7), np.float32)  # D = 0, then E and M (`LightMoments.channels`)
    V[:, 3], V[:, 4:] = g.mean(1), (g[..., None] * l).mean(1)
    surf = Surface(P, N, N, np.zeros((k, 2)), np.zeros(k, np.int64))
    sampled = np.mean([at_hit(scene, surf, wo, V, seed=s)[:, 0] for s in range(1500)], axis=0)
    vmf = at_hit(scene, surf, wo, V, area_samples=0)[:, 0]
    err = lambda a: np.abs(a - truth).max() / truth.max()  # noqa: E731
    assert err(sampled) < 0.03, err(sampled)
    assert err(vmf) > 0.08, err(vmf)
