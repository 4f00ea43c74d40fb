"""The traced reference every row is measured against, rendered once and kept on disk.

A reference at 1024 samples costs far more than the whole sweep, and it depends only on the
scene, the code (both in the digest of `preview.report.digest`), the image size, the sample
count and the seed: the report saves it in its output folder under a name made of these
and reuses it on the next run. A file that cannot be read, or holds another size, is
rendered again. An EXR of it is written beside it for looking at.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from bake.files import atomic_write
from preview.images import write_exr
from preview.reflect import render

DEFAULT_REFERENCE_SAMPLES = 1024


def reference_image(ctx, size, samples, seed, directory, digest, progress=None):
    """The traced reference: loaded from `directory` when this scene/size/samples/seed was
    rendered before, else rendered and saved there. Returns (dict, image, reflector)."""

    w, h = size
    key = f"{digest[:16]}-{w}x{h}-s{samples}-seed{seed}"
    path = Path(directory) / f"reference-{key}.npz"
    if path.exists():
        try:
            with np.load(path) as z:
                image, mask = z["image"], z["reflector"]
                seconds, rays = float(z["seconds"]), int(z["rays"])
            if image.shape == (h, w, 3) and mask.shape == (h, w):
                return ({"samples": samples, "seed": seed, "seconds": seconds, "rays": rays,
                         "cached": True, "path": str(path), "key": key}, image, mask)
        except (OSError, KeyError, ValueError):
            pass  # unreadable: render it again
    t0 = time.perf_counter()
    r = render(ctx, "traced", samples, size=size, seed=seed, progress=progress)
    seconds = time.perf_counter() - t0

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, image=r.image, reflector=r.reflector, seconds=seconds, rays=r.rays)

    atomic_write(path, write)
    write_exr(path.with_suffix(".exr"), r.image)
    return ({"samples": samples, "seed": seed, "seconds": seconds, "rays": r.rays,
             "cached": False, "path": str(path), "key": key}, r.image, r.reflector)
