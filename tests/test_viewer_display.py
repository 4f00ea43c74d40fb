"""The display frame drawn directly (opaque modes: fragments encoded per fragment, no float
frame, no present pass) against the float frame + present route, on the potato scene: the
same bytes, for every opaque mode, channel and exposure. Failure images go to
VIEWER_FAILURES (see test_viewer)."""

from __future__ import annotations

import numpy as np
import pytest
from test_viewer import POTATO, _settings, dump

SIZE = (200, 112)


@pytest.fixture(scope="module")
def renderer(gl):
    from bake.pipeline.bakery import bake_scene
    from bake.scene.load import load_scene
    from preview.viewer.renderer import Renderer

    scene = load_scene(POTATO)
    return Renderer(gl, scene, bake_scene(scene, rate=0.01).brickmap)


def _via_present(renderer, settings):
    fbo = renderer.ctx.framebuffer([renderer.ctx.texture(SIZE, 4)])
    renderer.draw(settings, SIZE)
    renderer.ctx.viewport = (0, 0, *SIZE)
    renderer.present(fbo, settings)
    img = np.frombuffer(fbo.read(components=3), np.uint8).reshape(SIZE[1], SIZE[0], 3)[::-1]
    fbo.release()
    return img


CASES = {
    "beauty": dict(mode="beauty"),
    "beauty, exposure +1.5": dict(mode="beauty", exposure=1.5),
    "cache exact": dict(mode="cache"),
    "cache exact, level 2, luminance": dict(mode="cache", level=2, channel="luminance"),
    "cache lattice, green, exposure -1": dict(mode="cache", cache_read="lattice", channel="g",
                                              exposure=-1.0),
    "bricks over cache": dict(mode="bricks"),
    "bricks level 1 over beauty, red": dict(mode="bricks", level=1, over="beauty", channel="r"),
    "bricks voxels in a slice": dict(mode="bricks", voxel_color="level", level=2,
                                     slice=(1, 0.3, 0.2)),
}


@pytest.mark.parametrize("name", list(CASES))
def test_direct_display_frame_equals_float_frame_presented(renderer, name):
    s = _settings(**CASES[name])
    assert renderer.direct(s)
    direct = renderer.shot(s, SIZE)
    presented = _via_present(renderer, s)
    diff = np.abs(direct.astype(int) - presented.astype(int))
    # Rounding may differ in the last bit where the clear colour is encoded on the CPU.
    if diff.max() > 1 or np.mean(diff > 0) > 1e-3:
        where = dump(f"display_{name.replace(' ', '_')}", image=direct, reference=presented,
                     difference=(diff * 60).clip(0, 255).astype(np.uint8))
        pytest.fail(f"{name}: direct display frame differs from float + present in "
                    f"{np.mean(diff > 0):.2%} of pixels (max {diff.max()}); see {where}")
    assert direct.std() > 3  # something was drawn


def test_translucent_or_coverage_frames_go_through_the_float_frame(renderer):
    for kw in (dict(mode="spheres"), dict(mode="side-by-side"), dict(mode="cache", hud=True),
               dict(mode="cache", channel="coverage")):
        assert not renderer.direct(_settings(**kw)), kw
