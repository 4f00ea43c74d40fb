"""assets/potato.usda is the script's current output, and assets/potato_usd.toml (the TOML
over it) is assets/potato.toml's scene: same geometry to float32, materials, lights,
camera and settings, and the same traced image."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from bake.scene.load import load_scene
from preview.cli import main as preview_main
from preview.reflect import Context, render

pytest.importorskip("pxr")

ASSETS = Path(__file__).resolve().parents[1] / "assets"
FIELDS = ("color", "emission", "diffuse", "specular", "shininess", "reflectivity", "cone",
          "roughness", "trace_below")


def _generate():
    spec = importlib.util.spec_from_file_location("gen", ASSETS / "generate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_committed_potato_usda_is_current():
    assert (ASSETS / "potato.usda").read_text() == _generate().potato_usda()


def test_potato_usd_toml_is_the_potato_scene():
    want, got = load_scene(ASSETS / "potato.toml"), load_scene(ASSETS / "potato_usd.toml")
    assert [o.name for o in got.objects] == ["/set/table", "/set/wall", "/set/potato"]
    for a, b in zip(want.objects, got.objects, strict=True):
        np.testing.assert_array_equal(a.faces, b.faces)
        for k in ("vertices", "normals", "uv"):
            np.testing.assert_allclose(getattr(a, k), getattr(b, k), atol=1e-6, err_msg=k)
        assert (a.reflected, a.reflector, a.rate) == (b.reflected, b.reflector, b.rate)
        assert (a.material.lobe, a.material.texture) == (b.material.lobe, b.material.texture)
        for k in FIELDS:
            np.testing.assert_allclose(getattr(a.material, k), getattr(b.material, k),
                                       rtol=1e-6, err_msg=f"{a.name} {k}")
    for a, b in zip(want.lights, got.lights, strict=True):
        assert (a.type, a.intensity) == (b.type, b.intensity)
        for k in ("position", "u", "v", "direction", "color"):
            if getattr(a, k) is not None:
                np.testing.assert_allclose(getattr(a, k), getattr(b, k), atol=1e-6, err_msg=k)
    np.testing.assert_allclose(want.environment.color, got.environment.color, atol=1e-7)
    ca, cb = want.camera, got.camera
    np.testing.assert_allclose(ca.position, cb.position, atol=1e-9)
    for a, b in zip(ca.basis(), cb.basis(), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)
    assert (ca.fov, ca.width, ca.height) == pytest.approx((cb.fov, cb.width, cb.height))
    assert (want.rate, want.ao_samples, want.seed) == (got.rate, got.ao_samples, got.seed)
    size = (64, 36)
    img_a = render(Context.build(want), "traced", 4, size=size, seed=3).image
    img_b = render(Context.build(got), "traced", 4, size=size, seed=3).image
    rmse = float(np.sqrt(np.mean((img_a - img_b) ** 2)))
    assert rmse < 1e-5 * float(img_a.mean()) + 1e-7, rmse


def test_the_readme_command_renders_the_stage(tmp_path):
    out = tmp_path / "potato.png"
    assert preview_main(["render", str(ASSETS / "potato.usda"), "--method", "traced",
                         "--samples", "1", "--size", "32x18", "-o", str(out)]) == 0
    assert out.is_file() and out.with_suffix(".exr").is_file()
