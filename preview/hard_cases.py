"""Hard cases: the seed paper's three known errors, measured before and after their fixes.

1. Close-together surfaces (`assets/slab.toml`): a 5 mm wall, red in front, green behind,
   reflected in a glossy floor. *Leak* = green / (red + green) of the cached reflection over
   the floor pixels whose traced reflection is pure red, for the plain lookup
   (``normal_bins = 0``) and the normal-binned one (``6``); with the bytes of each map and
   the lookups per second of each read on the same points and radii.
2. View-dependent shading (`assets/potato_specular.toml`): RMSE of the cached image against
   a traced reference, on the table's and on the wall's pixels where the radiance camera
   changes the image, for (a) ``hand``: an explicit radiance camera at the scene camera
   mirrored in the table top (what a lighter would set up for the table), (b) ``scene``,
   (c) ``auto`` (`bake.pipeline.radiance_camera`), all three on the seed's ``radiance``
   hit-lighting rung, which bakes the view-dependent term; and (d) ``material``, the rung that
   evaluates it at each hit instead (`bake.render.hit_lighting`), on the same pixels.
3. Sharp mirrors (`assets/potato.toml`): RMSE of cache and of tracing at equal samples
   against a traced reference as the cone half-angle shrinks; the default ``trace_below`` is
   the angle under which tracing wins (the curves cross).
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np

from bake.cache.brickmap import lookup
from bake.pipeline.bakery import bake_scene
from bake.render.lobes import camera_rays
from bake.scene.load import load_scene
from bake.scene.types import RadianceCamera
from preview.reflect import Context, render

ASSETS = Path(__file__).resolve().parent.parent / "assets"


def _load(name):

    return load_scene(ASSETS / name)


def object_ids(ctx, size):
    """(h, w) index of the object each pixel's primary ray hits, -1 for none."""

    w, h = size
    O, D = camera_rays(ctx.scene.camera, w, h)
    hits = ctx.visible.tracer.intersect(O, D)
    ids = np.full(w * h, -1, np.int64)
    ids[hits.hit] = ctx.visible.tri_obj[hits.prim[hits.hit]]
    return ids.reshape(h, w)


def _rmse(a, b, mask):
    if not mask.any():
        return float("nan")
    return float(np.sqrt(np.mean((a[mask].astype(np.float64) - b[mask]) ** 2)))


def _lookups_per_second(bm, P, r, N, repeats=3):

    lookup(bm, P[:64], r[:64], N=None if N is None else N[:64])  # compiled before timing
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        lookup(bm, P, r, N=N)
        best = min(best, time.perf_counter() - t)
    return len(P) / best


def leak_case(size=(160, 90), samples=16, seed=0):
    """The thin wall's leak with the plain lookup and with normal bins."""

    scene = _load("slab.toml")
    ctx = Context.build(scene)
    traced = render(ctx, "traced", samples, size=size, seed=seed).image
    front = (traced[..., 0] > 1e-3) & (traced[..., 1] <= 1e-6)
    # The points and radii a reflection pass reads: micropolygon-like points on both faces.
    rng = np.random.default_rng(seed)
    n = 200_000
    P = np.c_[rng.uniform(-0.15, 0.15, n), rng.uniform(0.005, 0.085, n),
              np.where(rng.random(n) < 0.5, 0.0025, -0.0025)]
    N = np.zeros((n, 3))
    N[:, 2] = np.sign(P[:, 2])
    r = rng.uniform(0.002, 0.012, n)
    out = {"samples": samples, "size": list(size), "front_pixels": int(front.sum())}
    for bins in (0, 6):
        scene.normal_bins = bins
        bake = bake_scene(scene, geometry=ctx.visible)
        bm = bake.brickmap
        img = render(ctx, "cache", samples, brickmap=bm, size=size, seed=seed).image
        red, green = img[..., 0][front].sum(), img[..., 1][front].sum()
        out[f"bins{bins}"] = {
            "leak": float(green / max(red + green, 1e-30)),
            "rmse": _rmse(img, traced, front),
            "bytes": int(bm.nbytes),
            "lookups_per_s": _lookups_per_second(bm, P, r, N if bins else None),
            "bake_seconds": float(bake.seconds["total"])}
    return out


def mirrored_camera(scene, plane_y=0.0):
    """The scene camera mirrored in the horizontal plane y = plane_y (the table top)."""
    p = np.array(scene.camera.position, np.float64)
    p[1] = 2 * plane_y - p[1]
    return p


def view_case(size=(160, 90), samples=16, reference_samples=256, seed=0, rate=None):
    """Cached error of a strongly view-dependent potato for three radiance cameras."""

    scene = _load("potato_specular.toml")
    if rate:
        scene.rate = rate
    ctx = Context.build(scene)
    ref = render(ctx, "traced", reference_samples, size=size, seed=seed + 1).image
    ids = object_ids(ctx, size)
    names = [o.name for o in scene.objects]
    cams = {"hand": RadianceCamera("explicit", mirrored_camera(scene)),
            "scene": RadianceCamera("scene"), "auto": RadianceCamera("auto"),
            "material": None}
    images, bakes = {}, {}
    for mode, rc in cams.items():
        sc = copy.copy(scene)
        sc.hit_lighting = "material" if rc is None else "radiance"
        sc.radiance_camera = rc or scene.radiance_camera
        sc.near_field = 0.0  # every hit read: the near field's shading is the same for all
        b = bake_scene(sc, geometry=ctx.visible)
        bakes[mode] = float(b.seconds["total"])
        images[mode] = render(Context(sc, ctx.visible, ctx.reflected), "cache", samples,
                              brickmap=b.brickmap, size=size, seed=seed).image
    # Pixels the radiance camera changes: the view-dependent term's reflection.
    first = images["scene"]
    sensitive = np.zeros(first.shape[:2], bool)
    for mode, img in images.items():
        if cams[mode] is not None:  # (the radiance cameras define the pixels)
            sensitive |= np.abs(img - first).max(axis=2) > 1e-4
    out = {"samples": samples, "reference_samples": reference_samples, "size": list(size),
           "bake_seconds": bakes, "rmse": {}}
    for refl in ("table", "wall"):
        mask = (ids == names.index(refl)) & sensitive
        out["rmse"][refl] = {m: _rmse(img, ref, mask) for m, img in images.items()}
        out["rmse"][refl]["pixels"] = int(mask.sum())
    return out


def mirror_curve(cones=(0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0), size=(160, 90), samples=16,
                 reference_samples=256, seed=0):
    """Cache and traced RMSE at equal samples against the cone half-angle (degrees)."""

    scene = _load("potato.toml")
    ctx = Context.build(scene)
    bm = bake_scene(scene, geometry=ctx.visible).brickmap
    plain = copy.deepcopy(scene)  # the cache everywhere: trace_below = 0
    for o in plain.objects:
        o.material.trace_below = 0.0
    pctx = Context(plain, ctx.visible, ctx.reflected)
    rows = []
    for cone in cones:
        ref = render(ctx, "traced", reference_samples, cone_deg=cone, size=size, seed=seed + 1)
        mask = ref.reflector
        cached = render(pctx, "cache", samples, brickmap=bm, cone_deg=cone, size=size,
                        seed=seed)
        default = render(ctx, "cache", samples, brickmap=bm, cone_deg=cone, size=size,
                         seed=seed)
        traced = render(ctx, "traced", samples, cone_deg=cone, size=size, seed=seed)
        rows.append({"cone": cone, "cache": _rmse(cached.image, ref.image, mask),
                     "traced": _rmse(traced.image, ref.image, mask),
                     "cache_default": _rmse(default.image, ref.image, mask),
                     "cache_seconds": cached.seconds, "traced_seconds": traced.seconds})
    return {"samples": samples, "reference_samples": reference_samples, "size": list(size),
            "rows": rows, "threshold": crossing(rows)}


def crossing(rows):
    """The cone angle under which tracing beats the cache at equal samples (log-interpolated
    between the two bracketing angles); 0 if the cache wins everywhere."""
    best = 0.0
    for a, b in zip(rows[:-1], rows[1:], strict=True):
        da, db = a["cache"] - a["traced"], b["cache"] - b["traced"]
        if da > 0 >= db:
            t = da / (da - db)
            best = float(np.exp(np.log(a["cone"]) + t * (np.log(b["cone"]) - np.log(a["cone"]))))
    if rows and rows[-1]["cache"] > rows[-1]["traced"]:
        best = float(rows[-1]["cone"])
    return best


def run_hard_cases(size=(160, 90), samples=16, reference_samples=256, progress=None):
    note = progress or (lambda text: None)
    out = {}
    note("hard case: close-together surfaces")
    out["leak"] = leak_case(size, samples)
    note("hard case: view-dependent shading")
    out["view"] = view_case(size, samples, reference_samples)
    note("hard case: sharp mirrors")
    out["mirror"] = mirror_curve(size=size, samples=samples,
                                 reference_samples=reference_samples)
    return out


def _f(x):
    return "-" if x is None or x != x else f"{x:.4g}"


def markdown(hc) -> str:
    """The report's "Hard cases" section."""
    lk, vw, mr = hc["leak"], hc["view"], hc["mirror"]
    b0, b6 = lk["bins0"], lk["bins6"]
    lines = ["## Hard cases", "",
             "The seed paper's known errors, measured before and after their fixes "
             "(`preview.hard_cases`).", "",
             "| case | measure | before | after |", "|---|---|---|---|",
             f"| close-together surfaces (thin wall) | leak (green / (red+green)) | "
             f"{_f(b0['leak'])} | {_f(b6['leak'])} |",
             f"| | bytes | {b0['bytes']} | {b6['bytes']} |",
             f"| | lookups/s | {_f(b0['lookups_per_s'])} | {_f(b6['lookups_per_s'])} |"]
    for refl in ("table", "wall"):
        e = vw["rmse"][refl]
        lines.append(f"| view-dependent potato, {refl} | RMSE (scene camera -> auto; "
                     f"hand: {_f(e['hand'])}) | {_f(e['scene'])} | {_f(e['auto'])} |")
        lines.append(f"| | RMSE (auto -> material rung) | {_f(e['auto'])} | "
                     f"{_f(e['material'])} |")
    small = mr["rows"][0]
    lines.append(f"| sharp mirror, cone {small['cone']} deg | RMSE (cache -> default "
                 f"trace_below) | {_f(small['cache'])} |"
                 f" {_f(small.get('cache_default', small['traced']))} |")
    lines += ["", f"Sharp mirrors: RMSE at {mr['samples']} samples against the cone half-angle "
              f"(reference {mr['reference_samples']} traced samples); tracing wins below "
              f"**{_f(mr['threshold'])} deg**.", "",
              "| cone (deg) | cache | traced | cache, default trace_below |",
              "|---|---|---|---|"]
    lines += [f"| {r['cone']} | {_f(r['cache'])} | {_f(r['traced'])} |"
              f" {_f(r.get('cache_default'))} |" for r in mr["rows"]]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # python -m preview.hard_cases: print the section
    import json
    import sys

    res = run_hard_cases(progress=lambda t: print(t, file=sys.stderr))
    print(json.dumps(res, indent=1))
    print(markdown(res))
