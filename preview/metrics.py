"""Image error on a mask: RMSE of linear radiance and FLIP on the sRGB-encoded image.

Both compare a test image with a reference over the pixels of a boolean mask (the reflector
pixels: everything else is identical between the methods, so counting it would only dilute
the error).

- ``rmse``: sqrt of the mean over masked pixels *and* their three channels of the squared
  difference of linear radiance.
- ``flip``: NVIDIA's FLIP (``flip-evaluator``, LDR mode) on the sRGB-encoded images
  (``preview.images.srgb_encode``: clipped to [0, 1], exposure 0). FLIP filters spatially,
  so a difference next to the mask would leak into it; to keep the error *of the masked
  pixels only*, the test image takes the reference's values outside the mask before the
  comparison, and the mean is taken over the masked pixels of FLIP's error map.
"""

from __future__ import annotations

import numpy as np

from preview.images import srgb_encode


def _check(reference, test, mask):
    reference = np.asarray(reference, np.float64)
    test = np.asarray(test, np.float64)
    if reference.shape != test.shape or reference.ndim != 3 or reference.shape[2] < 3:
        raise ValueError(f"images must both be (H, W, 3): {reference.shape} vs {test.shape}")
    reference, test = reference[..., :3], test[..., :3]
    if mask is None:
        mask = np.ones(reference.shape[:2], bool)
    mask = np.asarray(mask, bool)
    if mask.shape != reference.shape[:2]:
        raise ValueError(f"mask {mask.shape} does not match the images {reference.shape[:2]}")
    if not mask.any():
        raise ValueError("the mask is empty: no pixels to compare")
    return reference, test, mask


def rmse(reference, test, mask=None) -> float:
    """Root-mean-square difference of linear radiance over masked pixels and channels."""
    reference, test, mask = _check(reference, test, mask)
    d = test[mask] - reference[mask]
    return float(np.sqrt(np.mean(d * d)))


def flip_map(reference, test, mask=None) -> np.ndarray:
    """FLIP's per-pixel error (H, W) in [0, 1] of the sRGB images; test outside the mask is
    replaced by the reference, so only masked pixels' differences count."""
    import flip_evaluator

    reference, test, mask = _check(reference, test, mask)
    ref = srgb_encode(reference).astype(np.float32)
    tst = np.where(mask[..., None], srgb_encode(test), ref).astype(np.float32)
    err, _mean, _params = flip_evaluator.evaluate(
        np.ascontiguousarray(ref), np.ascontiguousarray(tst), "LDR",
        inputsRGB=True, applyMagma=False, computeMeanError=False)
    return np.asarray(err, np.float64).reshape(reference.shape[:2])


def flip(reference, test, mask=None) -> float:
    """Mean FLIP error over the masked pixels (0 = identical; at most 1)."""
    _r, _t, mask = _check(reference, test, mask)
    return float(flip_map(reference, test, mask)[mask].mean())


def errors(reference, test, mask=None) -> dict:
    """Both metrics: {'rmse': ..., 'flip': ...}."""
    return {"rmse": rmse(reference, test, mask), "flip": flip(reference, test, mask)}
