"""Every scene in assets/ loads, and is the scene its comments say it is.

Regression: assets/fur.toml and assets/potato_specular.toml were read by no test, so a change
to the scene format (a renamed key, a stricter check) could break them unseen; the benchmarks
and the hard-cases report that use them would only fail when someone ran them. Loading is
cheap (no bake, no render): the groom is grown, the meshes generated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bake.scene.load import load_scene

ASSETS = Path(__file__).resolve().parents[1] / "assets"
SCENES = sorted(p.name for p in ASSETS.glob("*.toml"))


def test_the_assets_are_all_here():
    """The parametrized test below runs on whatever is in assets/: make sure it found them."""
    assert {"fur.toml", "kitchen.toml", "potato.toml", "potato_specular.toml",
            "slab.toml"} <= set(SCENES)


@pytest.mark.parametrize("name", SCENES)
def test_every_asset_scene_loads(name):
    scene = load_scene(ASSETS / name)
    assert scene.path == ASSETS / name
    assert scene.objects and scene.camera.width > 0 and scene.camera.height > 0
    assert len({o.name for o in scene.objects}) == len(scene.objects)
    for o in scene.objects:
        assert len(o.faces) > 0 and np.isfinite(o.vertices).all(), o.name
        assert o.faces.max() < len(o.vertices), o.name
        assert o.material.name in scene.materials, o.name
    # Every asset is a reflection test: something shows reflections, and something it can
    # reflect goes into the cache.
    assert any(o.reflector for o in scene.objects)
    assert any(o.reflected and "bake" in o.visibility for o in scene.objects)


def test_fur_has_its_groom_at_both_granularities():
    scene = load_scene(ASSETS / "fur.toml")
    by_name = {o.name: o for o in scene.objects}
    assert set(by_name) == {"floor", "wall", "ball", "fur", "fur@g0.1"}
    full, coarse = by_name["fur"], by_name["fur@g0.1"]
    assert full.hair is not None and coarse.hair is not None
    assert full.visibility == {"camera", "bake"}  # camera_granularity = 1: the full groom
    assert coarse.visibility == {"reflection"}  # reflection_granularity = 0.1
    assert full.hair.strands is coarse.hair.strands and len(full.hair.strands) == 6000
    assert len(full.hair.kept) == 6000
    assert 0.05 < len(coarse.hair.kept) / 6000 < 0.15
    assert set(coarse.hair.kept) <= set(full.hair.kept)
    assert full.material.name == "fur" and full.hair.root_color is not None
    # Grown on the ball (radius 0.035 at y = 0.055): every root is on its surface.
    roots = full.hair.strands.points[:, 0]
    r = np.linalg.norm(roots - [0.0, 0.055, 0.0], axis=1)
    np.testing.assert_allclose(r, 0.035, rtol=0.02)
    assert [o.name for o in scene.objects if o.reflector] == ["floor", "wall"]


def test_potato_specular_is_the_potato_scene_with_a_sharp_strong_highlight():
    plain, sharp = load_scene(ASSETS / "potato.toml"), load_scene(ASSETS / "potato_specular.toml")
    assert [o.name for o in sharp.objects] == [o.name for o in plain.objects]
    a, b = plain.materials["potato"], sharp.materials["potato"]
    assert b.specular > a.specular and b.specular == 1.0
    assert b.shininess > a.shininess
    spec = [o.name for o in sharp.objects if o.material.specular > 0]
    assert spec == ["potato"]
    assert {o.name for o in sharp.objects if o.reflector} == {"table", "wall"}
