"""Shared fixtures: small scenes built from trimesh primitives written to a temp folder."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import trimesh

from bake.scene.load import scene_from_dict

BASE = {
    "scene": {"rate": 0.05, "ao_samples": 4, "seed": 1},
    "camera": {"position": [0.0, 1.5, 4.0], "look_at": [0.0, 0.3, 0.0], "fov": 40.0,
               "resolution": [64, 36]},
    "environment": {"color": [0.3, 0.35, 0.4]},
    "lights": [{"type": "area", "position": [-0.5, 3.0, -0.5], "u": [1.0, 0.0, 0.0],
                "v": [0.0, 0.0, 1.0], "intensity": 4.0, "samples": 4},
               {"type": "directional", "direction": [-0.3, -1.0, -0.5], "intensity": 1.0}],
    "materials": {
        "floor": {"color": [0.2, 0.2, 0.2], "reflectivity": 0.8, "cone": 15.0},
        "ball": {"color": [0.9, 0.3, 0.1], "specular": 0.3},
        "wall": {"texture": {"kind": "checker", "scale": 4.0}},
    },
}


@pytest.fixture
def mesh_dir(tmp_path):
    trimesh.creation.box(extents=[4.0, 0.1, 4.0]).export(tmp_path / "floor.obj")
    trimesh.creation.icosphere(subdivisions=3, radius=0.5).export(tmp_path / "ball.obj")
    return tmp_path


def ball_on_floor(mesh_dir, **overrides):
    """A glossy floor reflecting a ball: the smallest scene with a soft reflection."""
    d = copy.deepcopy(BASE)
    d["objects"] = [
        {"name": "floor", "mesh": "floor.obj", "material": "floor",
         "transform": {"translate": [0.0, -0.05, 0.0]}},
        {"name": "ball", "mesh": "ball.obj", "material": "ball",
         "transform": {"translate": [0.0, 0.5, 0.0]}},
    ]
    for k, v in overrides.items():
        d[k] = v
    return d


@pytest.fixture
def ball_scene_dict(mesh_dir):
    return ball_on_floor(mesh_dir)


@pytest.fixture
def ball_scene(mesh_dir):
    return scene_from_dict(ball_on_floor(mesh_dir), mesh_dir / "scene.toml")


def transformed(d, scale=1.0, offset=(0.0, 0.0, 0.0)):
    """The same scene scaled about the origin and moved: every position-like key."""
    d = copy.deepcopy(d)
    off = np.asarray(offset, float)

    def pos(p):
        return list(np.asarray(p, float) * scale + off)

    cam = d["camera"]
    cam["position"], cam["look_at"] = pos(cam["position"]), pos(cam["look_at"])
    for light in d["lights"]:
        if light["type"] in ("point", "spot"):  # radiant intensity: irradiance falls as 1/d^2
            light["intensity"] = light.get("intensity", 1.0) * scale**2
        if "position" in light:
            light["position"] = pos(light["position"])
        if "look_at" in light:
            light["look_at"] = pos(light["look_at"])
        for k in ("u", "v"):
            if k in light:
                light[k] = list(np.asarray(light[k], float) * scale)
    d["scene"]["rate"] = d["scene"]["rate"] * scale
    for o in d["objects"]:
        t = o.setdefault("transform", {})
        t["translate"] = pos(t.get("translate", [0.0, 0.0, 0.0]))
        t["scale"] = t.get("scale", 1.0) * scale
    return d


@pytest.fixture(scope="module")
def gl():
    """An offscreen EGL OpenGL context (the viewer's tests), or a skip saying why not."""
    from preview.viewer.offscreen import ViewerError, create_context

    try:
        return create_context()
    except ViewerError as e:
        pytest.skip(f"no EGL OpenGL 4.3 context: {e}")


BALL_SIZE = (64, 36)


@pytest.fixture(scope="module")
def ball(tmp_path_factory):
    """A ball on a glossy floor (contacts, silhouettes and misses) at BALL_SIZE: its context,
    a bake and the traced reference at 256 samples (spatial reuse and smoothing are measured
    against it)."""
    from bake.pipeline.bakery import bake_scene
    from preview.reflect import Context, render

    mesh_dir = tmp_path_factory.mktemp("ball")
    trimesh.creation.box(extents=[4.0, 0.1, 4.0]).export(mesh_dir / "floor.obj")
    trimesh.creation.icosphere(subdivisions=3, radius=0.5).export(mesh_dir / "ball.obj")
    d = ball_on_floor(mesh_dir)
    d["camera"]["resolution"] = list(BALL_SIZE)
    scene = scene_from_dict(d, mesh_dir / "ball.toml")
    ctx = Context.build(scene)
    bm = bake_scene(scene, rate=0.02, geometry=ctx.visible).brickmap
    ref = render(ctx, "traced", 256, size=BALL_SIZE, seed=99)
    return ctx, bm, ref
