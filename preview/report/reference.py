"""The traced reference every row is measured against, rendered once and kept on disk.

A reference at 1024 samples costs far more than the whole sweep, and it depends only on the
scene, the code (both in the digest of `preview.report.digest`), the image size, the sample
count and the seed: the report saves it in its output folder under a name made of these
and reuses it on the next run. A file that cannot be read, or holds another size, is
rendered again. An EXR of it is written beside it for looking at.

Its own noise is part of every error measured against it: independent of a row's error, it
adds its mean square to every row's MSE (at 1024 samples on the kitchen, 640x360, 12% of
cache@16's). So the reference is two independent half renders averaged, and their
difference says exactly how much (`noise_of_halves`; the report then gives the speedup on
errors less it). Extrapolating a cheap probe's variance as 1 / N instead overstated it by
1.45x at 1024 samples (the kitchen's 1024- and 4096-sample references differ by less than
it predicts): traced's stratified lattices converge faster than 1 / N, there as N^-1.09.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from bake.files import atomic_write
from preview.images import write_exr
from preview.reflect import render

DEFAULT_REFERENCE_SAMPLES = 1024


def halves(samples: int) -> tuple[int, int]:
    """The sample counts of the reference's two independent halves (`reference_image`)."""
    return samples // 2, samples - samples // 2


def noise_of_halves(a, b, samples, mask) -> float | None:
    """The mean square, over the pixels `mask`, of the noise of the reference made of two
    independent traced halves a, b (`halves(samples)`): traced is unbiased with a variance
    c / n at n samples, so their difference's mean square is c (1 / n1 + 1 / n2) and their
    sample-weighted mean, the reference, has c / N. None for one sample (no halves)."""
    n1, n2 = halves(samples)
    if n1 == 0:
        return None
    d = a[mask].astype(np.float64) - b[mask].astype(np.float64)
    return float((d * d).mean() / ((1.0 / n1 + 1.0 / n2) * samples))


def reference_image(ctx, size, samples, seed, directory, digest, progress=None):
    """The traced reference: loaded from `directory` when this scene/size/samples/seed was
    rendered before, else rendered and saved there. Returns (dict, image, reflector); the
    dict's ``noise_mse`` is the reference's own noise (`noise_of_halves`; None for one
    sample): it is rendered as two independent halves (seeds `seed` + 1 and `seed` + 2,
    streams no row at `seed` draws from) and their sample-weighted mean, so that what its
    own noise adds to every error measured against it is known, not guessed (a file from
    before, without it, is rendered again)."""

    w, h = size
    key = f"{digest[:16]}-{w}x{h}-s{samples}-seed{seed}"
    path = Path(directory) / f"reference-{key}.npz"
    if path.exists():
        try:
            with np.load(path) as z:
                image, mask = z["image"], z["reflector"]
                seconds, rays = float(z["seconds"]), int(z["rays"])
                noise = float(z["noise_mse"])
            if image.shape == (h, w, 3) and mask.shape == (h, w):
                return ({"samples": samples, "seed": seed, "seconds": seconds, "rays": rays,
                         "noise_mse": None if np.isnan(noise) else noise, "cached": True,
                         "path": str(path), "key": key}, image, mask)
        except (OSError, KeyError, ValueError):
            pass  # unreadable, or from before the halves: render it again
    t0 = time.perf_counter()
    n1, n2 = halves(samples)
    b = render(ctx, "traced", n2, size=size, seed=seed + 2, progress=progress)
    if n1:
        a = render(ctx, "traced", n1, size=size, seed=seed + 1, progress=progress)
        image = ((n1 * a.image.astype(np.float64) + n2 * b.image) / samples).astype(np.float32)
        noise, rays = noise_of_halves(a.image, b.image, samples, b.reflector), a.rays + b.rays
    else:
        image, noise, rays = b.image, None, b.rays
    seconds = time.perf_counter() - t0

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, image=image, reflector=b.reflector, seconds=seconds, rays=rays,
                     noise_mse=np.nan if noise is None else noise)

    atomic_write(path, write)
    write_exr(path.with_suffix(".exr"), image)
    return ({"samples": samples, "seed": seed, "seconds": seconds, "rays": rays,
             "noise_mse": noise, "cached": False, "path": str(path), "key": key}, image,
            b.reflector)
