"""Write the file-loaded test asset assets/meshes/spoon.glb (a kitchen ladle).

Deterministic: the same code writes the same bytes, so the committed file can be
regenerated and diffed. Run: python assets/generate.py
"""

from pathlib import Path

import numpy as np

from bake.scene.generators import combine, lathe, rolled_rim, tube

OUT = Path(__file__).resolve().parent / "meshes" / "spoon.glb"


def ladle():
    """Hemispherical bowl with a wall and rolled rim, plus a long handle hooked at the top."""
    R, wall = 0.035, 0.002
    t = np.linspace(0.0, 0.5 * np.pi, 9)
    outer = np.c_[R * np.sin(t), -R * np.cos(t)]  # bottom pole up to the rim, outside
    ri = R - wall
    inner = np.c_[ri * np.sin(t), -ri * np.cos(t)][::-1]  # rim back down to the pole, inside
    outer[0, 0] = inner[-1, 0] = 0.0
    prof = np.vstack([outer, rolled_rim(outer[-1], inner[0], 6)[1:-1], inner])
    bowl = lathe(prof, segments=24)
    # handle: leaves the rim at +X, rises steeply, ends in a hook that bends back over
    s = np.linspace(0.0, 1.0, 14)
    path = np.c_[R - wall + 0.03 * s, -0.004 + 0.22 * s, np.zeros_like(s)]
    a = np.linspace(0.0, np.pi, 7)[1:]
    hook = path[-1] + np.c_[-0.012 * (1 - np.cos(a)), 0.012 * np.sin(a), np.zeros_like(a)]
    handle = tube(np.vstack([path, hook]), radius=0.004, segments=10)
    return combine([bowl, handle])


def main():
    OUT.parent.mkdir(parents=True, exist_ok=True)
    # normals explicitly: the crease-split normals are part of the asset, not recomputed
    data = ladle().export(file_type="glb", include_normals=True)
    OUT.write_bytes(data)
    print(f"wrote {OUT} ({len(data)} bytes)")


if __name__ == "__main__":
    main()
