"""Camera conventions against an independent renderer: pyrender's offscreen EGL depth.

pyrender is an optional extra (`pip install -e '.[oracle]'`): unmaintained, it pins
PyOpenGL 3.1.0 and is never a runtime path. Skipped, saying why, where it cannot be used.
"""

import os

import numpy as np
import pytest
import trimesh

from bake.render.trace import Tracer
from bake.scene.types import Camera
from preview.reflect import camera_rays


def pyrender_depth(mesh, camera, w, h):
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        import pyrender
    except Exception as e:  # ImportError, or numpy-2 / PyOpenGL breakage at import time
        pytest.skip(f"pyrender cannot be imported ({type(e).__name__}: {e}); "
                    "install the 'oracle' extra to run this oracle")
    scene = pyrender.Scene()
    scene.add(pyrender.Mesh.from_trimesh(mesh, smooth=False))
    right, up, back = camera.basis()
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, up, back, camera.position
    scene.add(pyrender.PerspectiveCamera(yfov=np.radians(camera.fov), aspectRatio=w / h),
              pose=pose)
    try:
        r = pyrender.OffscreenRenderer(w, h)
        depth = r.render(scene, flags=pyrender.RenderFlags.DEPTH_ONLY)
        r.delete()
    except Exception as e:
        pytest.skip(f"pyrender could not render offscreen through EGL ({type(e).__name__}: {e})")
    return depth


def test_camera_matches_pyrender_depth():
    w, h = 96, 64
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.6)
    mesh.apply_translation([0.3, 0.2, -0.4])
    box = trimesh.creation.box(extents=[2.0, 0.1, 2.0])
    box.apply_translation([0.0, -0.6, 0.0])
    mesh = trimesh.util.concatenate([mesh, box])
    camera = Camera(position=np.array([0.4, 1.1, 2.5]), look_at=np.array([0.1, 0.0, -0.2]),
                    fov=45.0, width=w, height=h)
    depth = pyrender_depth(mesh, camera, w, h)
    O, D = camera_rays(camera, w, h)
    hits = Tracer(mesh.vertices, mesh.faces).intersect(O, D)
    _, _, back = camera.basis()
    ours = np.where(hits.hit, hits.t * (D @ -back), 0.0).reshape(h, w)
    both = (ours > 0) & (depth > 0)
    # Silhouettes may differ by a pixel. pyrender's depth comes from a multisampled
    # framebuffer, so on the steeply sloped floor it is the depth a fraction of a pixel away
    # from the centre: about 0.7% median here. A flipped row order gives 13%, a fov 2
    # degrees off 1.0% median and 2.2% of silhouette pixels: both fail.
    assert np.mean((ours > 0) != (depth > 0)) < 0.015
    rel = np.abs(ours[both] - depth[both]) / depth[both]
    assert np.median(rel) < 0.0085 and np.percentile(rel, 95) < 0.03, (np.median(rel),
                                                                       np.percentile(rel, 95))
