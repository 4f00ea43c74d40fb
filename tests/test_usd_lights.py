"""UsdLux lights against their formulas (bake/scene/usd_lights.py, README "glTF and USD
scenes"): a DiskLight's irradiance on its axis, shaded by the project's area light, against
the equal-area square's exact formula and the disc's; a DomeLight's lat-long texture read
back along directions by OpenEXR's convention, the same in a rotated Z-up stage."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from bake.cli import main as bake_main
from bake.render.geometry import Geometry, Surface
from bake.render.hit_lighting import LightMoments
from bake.render.shade import environment_radiance, shade
from bake.scene.generators import plane
from bake.scene.load import load_scene
from bake.scene.textures import load_image
from tests.test_usd import add_mesh

pytest.importorskip("pxr")

RADIUS, HEIGHT = 0.2, 1.0
INTENSITY, EXPOSURE, COLOR = 3.0, 1.0, (1.0, 0.5, 0.25)  # radiance 6 x COLOR


def _stage(path, up="Y", units=1.0):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if up == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, units)
    add_mesh(stage, "/set/floor", plane(width=4.0 / units, depth=4.0 / units))
    return stage


def test_disk_light_is_the_equal_area_square_and_near_the_disc(tmp_path):
    from pxr import Gf, UsdGeom, UsdLux

    path = tmp_path / "disk.usda"
    stage = _stage(path)
    disk = UsdLux.DiskLight.Define(stage, "/set/disk")
    disk.CreateRadiusAttr(RADIUS)
    disk.CreateIntensityAttr(INTENSITY)
    disk.CreateExposureAttr(EXPOSURE)
    disk.CreateColorAttr(Gf.Vec3f(*COLOR))
    xf = UsdGeom.Xformable(disk)
    xf.AddTranslateOp().Set(Gf.Vec3d(0.3, HEIGHT, -0.2))
    xf.AddRotateXOp().Set(-90.0)  # its -Z (the way it emits) down -Y
    stage.GetRootLayer().Save()

    scene = load_scene(path)
    (light,) = scene.lights
    assert light.type == "area" and light.name == "/set/disk"
    np.testing.assert_allclose(light.intensity * light.color, 6.0 * np.array(COLOR))
    normal = np.cross(light.u, light.v)
    assert np.linalg.norm(normal) == pytest.approx(math.pi * RADIUS**2)  # the disc's area
    np.testing.assert_allclose(normal / np.linalg.norm(normal), [0, -1, 0], atol=1e-12)
    centre = light.position + 0.5 * (light.u + light.v)
    np.testing.assert_allclose(centre, [0.3, HEIGHT, -0.2], atol=1e-12)

    # irradiance on the axis, facing the light, from the project's shading: its per-light
    # moments give the mean geometric factor <g>, irradiance = intensity x <g>
    d = np.array([0.5, 1.0, 3.0]) * RADIUS
    k = len(d)
    P = np.c_[np.full(k, 0.3), HEIGHT - d, np.full(k, -0.2)]
    N = np.tile([0.0, 1.0, 0.0], (k, 1))
    m = LightMoments.zeros(k, 1)
    shade(scene, Geometry(scene), Surface(P, N, N, np.zeros((k, 2)), np.zeros(k, np.int64)),
          N, np.random.default_rng(1), light_samples=1 << 17, face_forward=False, moments=m)
    E = light.intensity * m.E[:, 0]
    L = 6.0  # the brightest channel's radiance
    a = math.sqrt(math.pi) * RADIUS / (2 * d)
    square = 4 * L * a / np.sqrt(1 + a * a) * np.arctan(a / np.sqrt(1 + a * a))
    disc = math.pi * L * RADIUS**2 / (RADIUS**2 + d * d)
    np.testing.assert_allclose(E, square, rtol=5e-3)
    np.testing.assert_allclose(E, disc, rtol=1.5e-2)


def _dome(stage, texture, rotate_x=None):
    from pxr import Gf, Sdf, UsdGeom, UsdLux

    dome = UsdLux.DomeLight.Define(stage, "/set/sky")
    dome.CreateIntensityAttr(2.0)
    dome.CreateExposureAttr(-1.0)
    dome.CreateColorAttr(Gf.Vec3f(*COLOR))
    dome.CreateTextureFileAttr(Sdf.AssetPath(texture))
    dome.CreateTextureFormatAttr("latlong")
    if rotate_x is not None:
        UsdGeom.Xformable(dome).AddRotateXOp().Set(rotate_x)
    return dome


def _latlong(folder, w=32, h=16):
    rng = np.random.default_rng(5)
    Image.fromarray(rng.integers(0, 256, (h, w, 3), dtype=np.uint8)).save(folder / "sky.png")
    return load_image(folder / "sky.png")  # linear, as the project decodes it


def test_dome_texture_reads_back_by_openexr_latlong(tmp_path):
    source = _latlong(tmp_path)
    H, W = source.shape[:2]
    path = tmp_path / "dome.usda"
    stage = _stage(path)
    _dome(stage, "sky.png")
    stage.GetRootLayer().Save()

    env = load_scene(path).environment
    assert env.image is not None and env.image.shape == source.shape
    d = np.random.default_rng(2).normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # OpenEXR: longitude atan2(x, z), +pi at the left edge; latitude +pi/2 at the top row
    col = np.floor((0.5 - np.arctan2(d[:, 0], d[:, 2]) / (2 * np.pi)) * W).astype(int) % W
    row = np.minimum(np.floor(np.arccos(d[:, 1]) / np.pi * H).astype(int), H - 1)
    want = source[row, col] * np.array(COLOR)  # radiance 2 x 2^-1 x COLOR
    np.testing.assert_allclose(environment_radiance(env, d), want, rtol=1e-6)
    # just above the equator and just past (towards -X) +X and +Z: +X is a quarter in
    # from the left, +Z the centre, the upper half's last row
    eq = np.array([[1.0, 0.05, 0.05], [-0.05, 0.05, 1.0]])
    eq /= np.linalg.norm(eq, axis=1, keepdims=True)
    np.testing.assert_allclose(environment_radiance(env, eq), np.array(COLOR) * source[
        [H // 2 - 1, H // 2 - 1], [W // 4, W // 2]], rtol=1e-6)


def test_rotated_dome_in_a_z_up_centimetre_stage_is_the_y_up_one(tmp_path):
    _latlong(tmp_path)
    y_up, z_up = tmp_path / "y.usda", tmp_path / "z.usda"
    stage = _stage(y_up)
    _dome(stage, "sky.png")
    stage.GetRootLayer().Save()
    stage = _stage(z_up, up="Z", units=0.01)
    _dome(stage, "sky.png", rotate_x=90.0)  # the dome's +Y pole up the stage's +Z
    stage.GetRootLayer().Save()
    want, got = load_scene(y_up).environment, load_scene(z_up).environment
    np.testing.assert_array_equal(got.image, want.image)
    np.testing.assert_array_equal(got.color, want.color)


def test_missing_dome_texture_is_one_line(tmp_path, capfd):
    path = tmp_path / "gone.usda"
    stage = _stage(path)
    _dome(stage, "gone.exr")
    stage.GetRootLayer().Save()
    out = tmp_path / "x.rcache"
    assert bake_main([str(path), "-o", str(out)]) == 2
    err = capfd.readouterr().err.strip()
    assert err.endswith("gone.usda: [/set/sky.inputs:texture:file]: dome texture gone.exr "
                        "does not exist") and "\n" not in err, err
    assert not out.exists()
