"""What the cache benchmarks share: a scene, its cache (a file, or a bake) and an image size
on the command line, the loaded context, and a traced reference kept between runs."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from bake.args import image_size
from bake.cache.cachefile import load_brickmap
from bake.pipeline.bakery import bake_scene
from bake.scene.load import load_scene
from preview.reflect import Context
from preview.report.digest import scene_hash
from preview.report.reference import reference_image

ROOT = Path(__file__).resolve().parents[2]


def cache_bench_parser(prog: str, doc: str) -> argparse.ArgumentParser:
    """A parser with the scene (default: the kitchen), `--cache FILE` and `--size WxH`."""
    p = argparse.ArgumentParser(prog=prog, description=doc,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", nargs="?", type=Path, default=ROOT / "assets" / "kitchen.toml")
    p.add_argument("--cache", type=Path, help="the scene's cache (default: a bake)")
    p.add_argument("--size", type=image_size, default=(320, 180))
    return p


def load_cache_bench(a):
    """(scene, context, brickmap) of parsed arguments: the cache file, else one bake."""
    scene = load_scene(a.scene)
    ctx = Context.build(scene)
    brickmap = load_brickmap(a.cache) if a.cache else bake_scene(scene).brickmap
    return scene, ctx, brickmap


def add_reference_options(p: argparse.ArgumentParser, samples: int, out: str):
    """`--reference-samples` (default `samples`) and `--out` (default `out`): the traced
    reference a benchmark measures errors against, and where it is kept between runs."""
    p.add_argument("--reference-samples", type=int, default=samples)
    p.add_argument("--out", type=Path, default=Path(out),
                   help="where the reference is kept between runs")


def load_reference(a, scene, ctx):
    """(image, reflector mask, its own noise's mean square or None) of the traced reference
    the parsed options ask for: read from `--out` when rendered before (as the report keeps
    its own), else rendered there (`preview.report.reference.reference_image`)."""
    a.out.mkdir(parents=True, exist_ok=True)
    info, image, mask = reference_image(ctx, a.size, a.reference_samples, 0, a.out,
                                        scene_hash(scene))
    return image, mask, info["noise_mse"]


def cache_file(cache, scene: Path, folder: Path, name: str) -> Path:
    """`cache` if given, else a bake of `scene` by this tree into `folder`/`name` (in a
    process of its own): the file that benchmarks running renders in fresh processes (and
    other trees) all read."""
    if cache is not None:
        return Path(cache)
    out = Path(folder) / name
    subprocess.run([sys.executable, "-m", "bake.cli", str(scene), "-o", str(out)], cwd=ROOT,
                   check=True, capture_output=True)
    return out
