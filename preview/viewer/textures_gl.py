"""Each object's material as the beauty pass's `Material` uniform block (shaders/material.glsl):
the texture's kind and parameters, its seed streams already mixed, and its dents and
scratches, packed from the scene; and the defines naming the block's slots, generated from
`bake.scene.textures`' and `bake.scene.detail`'s own tables, so GLSL reads each parameter by
its Python name and no constant is typed twice.

Every procedural kind runs per fragment (shaders/textures.glsl); `image` is the file's own
pixels as a GL texture (repeat, bilinear: `textures.image`'s lookup). `probe` evaluates
the GLSL at given points (a compute shader), for the tests that hold it to Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bake.scene import detail, noise, textures
from preview.viewer import glsl, noise_gl

# Kind ids: TEX_VERTEX (0) takes the vertex's albedo (no texture: a colour, a groom's ramp).
KINDS = ("vertex", *textures.TEXTURES)
SLOTS = 8  # mat_param's length: the most parameters a kind has
# The seed streams each kind reads, in order (stream k at seeds 4k..4k+3): ("fbm", i) is
# fBm's octave seeds of sub_seed(seed, i) (i None: the seed itself), ("one", i) one mixed
# seed. The sub-seed numbers are textures.py's (copied with the formulas; tested).
STREAMS = {"tiles": [("one", None), ("fbm", 10), ("fbm", 11), ("fbm", 12)],
           "wood": [("fbm", None), ("fbm", 1)],
           "spots": [("fbm", None), ("fbm", 1), ("one", 2), ("one", 3)]}
DENT_SEEDS, SCRATCH_SEEDS = 16, 20  # material.glsl's slots for the detail's streams
PROBE_BINDING = 1  # the probe's storage buffers: inputs at 1..3, results at 4..6


def _params(kind):
    """The kind's numeric parameters, in slot order: (name, components)."""
    out = []
    for name, value in textures.texture_defaults(kind).items():
        if isinstance(value, bool | str):
            continue  # an image's file and srgb are read in Python
        out.append((name, 1 if np.ndim(value) == 0 else len(value)))
    if len(out) > SLOTS:
        raise ValueError(f"texture {kind!r} has more than {SLOTS} numeric parameters")
    return out


def defines() -> dict:
    """The TEX_* and DETAIL_* names the shaders read, with noise.glsl's constants."""
    d = {**noise_gl.defines(), "NOISE_MAX_OCTAVES": noise_gl.MAX_OCTAVES}
    swizzle = {1: ".x", 2: ".xy", 3: ".xyz"}
    for i, kind in enumerate(KINDS):
        d[f"TEX_{kind.upper()}"] = i
        if kind != "vertex":
            for slot, (name, n) in enumerate(_params(kind)):
                d[f"TEX_{kind.upper()}_{name.upper()}"] = f"mat_param[{slot}]{swizzle[n]}"
    d |= {"DETAIL_DENT_OCTAVES": detail._DENT_OCTAVES,
          "DETAIL_SCRATCH_STRETCH": repr(float(detail._SCRATCH_STRETCH)),
          "DETAIL_SCRATCH_WIDTH": repr(float(detail._SCRATCH_WIDTH)),
          "DETAIL_SCRATCH_GAIN": repr(float(detail._SCRATCH_GAIN)),
          "DETAIL_MAX_SLOPE": repr(math.tan(math.radians(detail.MAX_TILT_DEG)))}
    return d


def _streams(seed, streams):
    out = []
    for what, sub in streams:
        s = int(seed) if sub is None else noise.sub_seed(seed, sub)
        out += (noise_gl.octave_seeds(s, noise_gl.MAX_OCTAVES) if what == "fbm"
                else [noise_gl.mixed(s), 0, 0, 0])
    return out


def material_block(material, vertex_colour=False) -> bytes:
    """The Material block of a `bake.scene.types.Material` (vertex_colour: use the vertex
    albedo whatever the texture, as for a groom's colour ramp)."""
    tex = material.texture
    kind = "vertex" if tex is None or vertex_colour else tex["kind"]
    ints = np.zeros(4, np.int32)
    floats = np.zeros((1 + SLOTS + 3, 4), np.float32)
    seeds = np.zeros(64, np.uint32)
    ints[0] = KINDS.index(kind)
    floats[0, 0] = material.diffuse
    if kind != "vertex":
        full = textures.texture_defaults(kind) | {k: v for k, v in tex.items() if k != "kind"}
        for slot, (name, n) in enumerate(_params(kind)):
            floats[1 + slot, :n] = np.ravel(full[name])
        streams = _streams(full.get("seed", 0), STREAMS.get(kind, []))
        seeds[: 2 * len(streams)] = np.ravel([noise_gl.words(s) for s in streams])
    if material.dents is not None:
        dents = {**detail.DENT_DEFAULTS, **material.dents}
        ints[1] = 1
        floats[1 + SLOTS, :2] = dents["amplitude"], dents["scale"]
        s = _streams(dents["seed"], [("fbm", None)])
        seeds[2 * DENT_SEEDS: 2 * DENT_SEEDS + 8] = np.ravel([noise_gl.words(x) for x in s])
    if material.scratches is not None:
        sc = {**detail.SCRATCH_DEFAULTS, **material.scratches}
        ints[2] = 1
        floats[2 + SLOTS, :2] = sc["depth"], sc["density"]
        floats[3 + SLOTS, :3] = sc["direction"]
        s = _streams(sc["seed"], [("one", 0), ("one", 1)])
        seeds[2 * SCRATCH_SEEDS: 2 * SCRATCH_SEEDS + 16] = np.ravel(
            [noise_gl.words(x) for x in s])
    return ints.tobytes() + floats.tobytes() + seeds.tobytes()


def image_texture(ctx, material):
    """The image of an `image` texture as a GL texture (None for other kinds): linear RGB
    float, rows bottom first (v = 0 is the image's bottom row), repeat, bilinear."""
    tex = material.texture
    if tex is None or tex["kind"] != "image":
        return None
    full = textures.texture_defaults("image") | tex
    img = textures.load_image(full["file"], full["srgb"])  # the loader made the path whole
    t = ctx.texture((img.shape[1], img.shape[0]), 3,
                    np.ascontiguousarray(img[::-1], np.float32).tobytes(), dtype="f4")
    t.repeat_x = t.repeat_y = True
    return t


@dataclass
class Probe:
    """What textures_probe.comp.glsl computed at n points (float32 unless said)."""

    albedo: np.ndarray  # (n, 3) material_albedo (-1 for the vertex colour)
    normal: np.ndarray  # (n, 3) perturb_normal
    hash3: np.ndarray  # (n,) uint64 hash of floor(P), seeded by the texture's first stream
    hash2: np.ndarray  # (n,) uint64 hash of floor(uv), likewise
    unit: np.ndarray  # (n, 4) to_unit(hash3) on channels 0..3


def probe(ctx, material, uv, P, N) -> Probe:
    """The GLSL at n points (uv (n,2), P and unit N (n,3)) for one material's block."""
    n = len(P)
    bufs = np.zeros((3, max(n, 1), 4), np.float32)
    bufs[0, :n, :2], bufs[1, :n, :3], bufs[2, :n, :3] = uv, P, N
    prog = glsl.program(ctx, compute="textures_probe.comp.glsl", defines=defines())
    tables = noise_gl.NoiseTables(ctx)
    tables.bind(prog)
    block = ctx.buffer(material_block(material))
    prog["Material"].binding = 0
    block.bind_to_uniform_block(0)
    image = image_texture(ctx, material)
    if image is not None:
        image.use(0)
        prog["mat_image"].value = 0
    prog["count"].value = n
    inputs = [ctx.buffer(b.tobytes()) for b in bufs]
    outputs = [ctx.buffer(reserve=k * bufs[0].nbytes) for k in (2, 1, 1)]
    for i, b in enumerate(inputs + outputs):
        b.bind_to_storage_buffer(PROBE_BINDING + i)
    prog.run(group_x=max(1, math.ceil(n / 64)))
    res = np.frombuffer(outputs[0].read(), np.float32).reshape(2, -1, 4)[:, :n, :3].copy()
    words = np.frombuffer(outputs[1].read(), np.uint32).reshape(-1, 2, 2)[:n].astype(np.uint64)
    hashes = words[..., 0] | (words[..., 1] << np.uint64(32))
    unit = np.frombuffer(outputs[2].read(), np.float32).reshape(-1, 4)[:n].copy()
    for b in (*inputs, *outputs, block, *(() if image is None else (image,))):
        b.release()
    tables.release()
    prog.release()
    return Probe(res[0], res[1], hashes[:, 0], hashes[:, 1], unit)
