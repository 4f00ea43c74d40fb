"""Image files: EXR for linear float radiance, PNG (sRGB-encoded) for looking at."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bake.files import atomic_write


def srgb_encode(linear):
    """Linear [0,1] -> sRGB-encoded [0,1] (IEC 61966-2-1)."""
    x = np.clip(np.nan_to_num(linear, nan=0.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def to_png_bytes_array(linear, exposure=0.0):
    return np.round(srgb_encode(linear * 2.0**exposure) * 255).astype(np.uint8)


def write_png(path, linear, exposure=0.0):
    write_png_bytes(path, to_png_bytes_array(np.asarray(linear, np.float64), exposure))


def write_png_bytes(path, data):
    """An 8-bit (h, w, 3) array as a PNG, as it is (already encoded)."""
    from PIL import Image

    atomic_write(path, lambda tmp: Image.fromarray(data).save(tmp, format="PNG"))


def write_exr(path, linear):
    import OpenEXR

    rgb = np.ascontiguousarray(np.asarray(linear, np.float32)[..., :3])

    def write(tmp):
        with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                          {"RGB": rgb}) as f:
            f.write(tmp)

    atomic_write(path, write)


def read_exr(path):
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        channels = f.channels()
        if "RGB" in channels:
            return np.asarray(channels["RGB"].pixels, np.float32)
        return np.stack([np.asarray(channels[c].pixels, np.float32) for c in "RGB"], axis=-1)


def write_image(path, linear):
    """Write by extension: .exr (linear float) or .png (sRGB). Other extensions: ValueError."""
    suffix = Path(path).suffix.lower()
    if suffix == ".exr":
        write_exr(path, linear)
    elif suffix == ".png":
        write_png(path, linear)
    else:
        raise ValueError(f"{path}: image must end in .exr or .png")
