"""`preview watch SCENE`: the lookdev loop. Edit, save, see the reflections change.

The scene file and every file it names (meshes, image textures, strand files, the
environment image) are watched (watchfiles: editors that save by writing a new file and
renaming it over the old one, vim or `sed -i`, count as a save). On each save the scene is
reloaded and the edit classified by what the cache holds, part by part
(`bake.pipeline.fingerprint.cache_inputs`: the parts a bake read):

- nothing the cache holds changed (a reflector's lobe, cone, reflectivity, trace_below, the
  camera; under the default material rung also a reflected object's specular and shininess,
  which the read evaluates at each hit): **re-render** only, `rebaked: []`. The session bakes
  uniformly (as the viewer does), so no need estimate depends on the lobes or the camera; on
  the radiance rung an auto radiance camera made for the old view is kept (the cache is still
  right to read; `preview render` notes the same);
- only ``material NAME`` parts changed (colour, texture, diffuse, emission, dents,
  scratches): **re-shade those objects alone**. Their micropolygons are the ones the bake
  kept (`bake_scene(keep_points=True)`), each object shades from its own seeded stream
  (`bakery.object_seed`), and the brickmap's sums are linear, so the objects' old radiance is
  subtracted and the new added in place (`bake.cache.brickmap.replace_points`): the result
  equals a fresh bake of the edited scene up to float summation order;
- anything else (geometry, a transform, lights, the environment, the rate): a full bake.

A scene that no longer parses keeps the last good image and cache on disk, prints its one-line
error, and the next good save resumes. With ``--json`` exactly one JSON object per save is
printed on one line, flushed, after that save's image is written: ``change``, ``rebaked``
(object names, ``"all"`` or ``[]``), ``seconds_bake``, ``seconds_render``, ``image``,
``cache`` (and ``error`` for a broken save). The first object is the initial bake. The watcher
is armed before the initial bake, and a save that arrives during an update is handled after
it (saves that arrive together are one update).
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import watchfiles

from bake.args import image_size, positive_int
from bake.cache.cachefile import save_brickmap
from bake.errors import BakeError, SceneError, user_error_message
from bake.pipeline.bakery import BakeResult, bake_scene, reshade_objects
from bake.pipeline.fingerprint import cache_inputs
from bake.progress import Progress
from bake.scene.load import load_scene, scene_from_dict, tomllib
from bake.scene.types import HIT_LIGHTING, Scene
from preview.caches import with_hit_lighting
from preview.images import write_image
from preview.reflect import Context, Render, render


def referenced_files(scene_path) -> list[Path]:
    """The scene file and the files it names (those that exist), resolved."""
    path = Path(scene_path).resolve()
    out = [path]
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return out  # a broken file names nothing yet; the next good save will
    base = path.parent
    names = [o.get("mesh") for o in data.get("objects", []) if isinstance(o, dict)]
    names += [g.get("file") for g in data.get("grooms", []) if isinstance(g, dict)]
    for m in (data.get("materials") or {}).values():
        tex = m.get("texture") if isinstance(m, dict) else None
        if isinstance(tex, dict) and tex.get("kind") == "image":
            names.append(tex.get("file"))
    env = data.get("environment")
    names.append(env.get("image") if isinstance(env, dict) else None)
    sc = data.get("scene")  # a TOML over a USD stage or glTF file: that file (not its layers)
    names += [sc.get(k) for k in ("usd", "gltf")] if isinstance(sc, dict) else []
    out += [(base / n).resolve() for n in names if isinstance(n, str) and (base / n).is_file()]
    return out


# The first frame after an edit: half the width and height at one sample, shown (written to
# the PNG, printed on the progress line) before the full render. Potato 640x360 on 2 cores:
# its camera pass is kept from the start (`Context.camera_pass`), so a reflector edit shows it
# after the reload and a 320x180 reflection pass (preview.bench.lookdev prints the figure).
COARSE_DIVISOR, COARSE_SAMPLES = 2, 1


@dataclass
class Change:
    """What a reload found and redid before rendering (`LookdevSession.reload`)."""

    change: str  # "initial", "render", "material", "rebake" or "error"
    rebaked: list | str  # object names re-shaded, "all", or []
    seconds_bake: float
    error: str | None = None


@dataclass
class Update(Change):
    """One save's outcome, as `--json` prints it."""

    seconds_render: float = 0.0
    image: str = ""
    cache: str | None = None

    def to_dict(self) -> dict:
        d = {"change": self.change, "rebaked": self.rebaked, "seconds_bake": self.seconds_bake,
             "seconds_render": self.seconds_render, "image": self.image, "cache": self.cache}
        if self.error is not None:
            d["error"] = self.error
        return d


@dataclass
class Frame:
    """A frame handed to `on_frame` while a save is answered: the coarse one, then the
    final one (`final`), and the wall seconds since the update began."""

    render: Render
    final: bool
    seconds: float


def coarse_size(size) -> tuple:
    w, h = size
    return max(1, w // COARSE_DIVISOR), max(1, h // COARSE_DIVISOR)


def blow_up(image, size):
    """A low-resolution image blown up (nearest) to `size` (w, h), to be shown in its place."""
    w, h = size
    ys = np.minimum(np.arange(h) * image.shape[0] // h, image.shape[0] - 1)
    xs = np.minimum(np.arange(w) * image.shape[1] // w, image.shape[1] - 1)
    return image[ys][:, xs]


@dataclass
class LookdevSession:
    """The state `watch` and the viewer keep between saves: the scene, its geometry, the
    bake (with its micropolygons) and the inputs the bake read. `reload` applies the change
    rule (the module docstring); `watch` renders after it (`update`), the viewer redraws."""

    scene_path: Path
    out_dir: Path | None = None
    cache_path: Path | None = None
    size: tuple | None = None
    samples: int = 16
    method: str = "cache"
    seed: int = 0
    hit_lighting: str | None = None
    progress: Progress = field(default_factory=lambda: Progress(enabled=False))
    rate: float | None = None  # the bake's rate override (`preview view --rate`)
    scene: Scene | None = None
    ctx: Context | None = None
    bake: BakeResult | None = None
    inputs: dict = field(default_factory=dict)

    @property
    def image_path(self) -> Path:
        return self.out_dir / f"{self.scene_path.stem}.png"

    def load(self, text=None) -> Scene:
        """The scene file, or `text` in its place (the viewer's unsaved panel edits)."""
        if text is None:
            return with_hit_lighting(load_scene(self.scene_path), self.hit_lighting)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise SceneError(f"not valid TOML: {e}", self.scene_path) from None
        return with_hit_lighting(scene_from_dict(data, self.scene_path), self.hit_lighting)

    def _full_bake(self, scene: Scene) -> float:
        self.ctx = Context.build(scene)
        if self.method != "cache":
            self.bake, self.inputs = None, cache_inputs(scene, self.rate)
            return 0.0
        # Uniform, as the viewer bakes: a need estimate is made for one camera and set of
        # lobes, and a lookdev session changes both (a lobe narrowed below what an estimate
        # diced for would read a cache coarser than a fresh bake's).
        self.bake = bake_scene(scene, rate=self.rate, geometry=self.ctx.visible, need=None,
                               keep_points=True, progress=self.progress)
        self.inputs = dict(self.bake.brickmap.meta["inputs"])
        return float(self.bake.seconds["total"])

    def _same_geometry(self, scene):
        """A Context of `scene` over the current geometry, keeping the camera passes made so
        far (`Context.camera_pass` serves only those the edit left valid)."""
        return Context(scene, self.ctx.visible, self.ctx.reflected, self.ctx.camera_passes,
                       self.ctx.reflected_full)

    def start(self, scene=None, brickmap=None) -> Change:
        """The initial state: a bake of `scene` (default: the file's), or `brickmap` (a cache
        read from disk, its micropolygons not kept: a material edit then rebakes)."""
        self.scene = scene or self.load()
        if brickmap is None:
            return Change("initial", "all", self._full_bake(self.scene))
        self.ctx = Context.build(self.scene)
        self.bake = BakeResult(brickmap=brickmap, points=0)
        self.inputs = dict(brickmap.meta.get("inputs") or {})
        return Change("initial", [], 0.0)

    def reload(self, text=None) -> Change:
        """Reload the scene (the file, or `text`) and redo what its edit needs (the module
        docstring); a scene that does not load keeps the last good state."""
        try:
            scene = self.load(text)
        except (BakeError, OSError) as e:  # SceneError included: keep the last good state
            return Change("error", [], 0.0, user_error_message(e))
        need = self.bake is not None and self.bake.need is not None
        now = cache_inputs(scene, self.rate, need)
        changed = {k for k in set(now) | set(self.inputs) if now.get(k) != self.inputs.get(k)}
        changed.discard("view")  # an estimate made for the old view: still right to read
        self.scene = scene
        if not changed:
            self.ctx = self._same_geometry(scene)
            return Change("render", [], 0.0)
        names = sorted(k.split(" ", 1)[1] for k in changed if k.startswith("material "))
        if self.bake is not None and self.bake.baked is not None and len(names) == len(changed):
            self.ctx = self._same_geometry(scene)
            seconds = reshade_objects(scene, self.ctx.visible, self.bake, names)
            self.inputs = dict(now)
            self.bake.brickmap.meta["inputs"] = dict(now)
            return Change("material", names, seconds)
        return Change("rebake", "all", self._full_bake(scene))

    # `watch`: render, write ----------------------------------------------------------------
    def render(self, samples=None, size=None) -> Render:
        return render(self.ctx, self.method, samples or self.samples, size=size or self.size,
                      seed=self.seed, brickmap=self.bake.brickmap if self.bake else None)

    def _render_and_write(self, change: Change, on_frame=None, started=None) -> Update:
        """The coarse frame (PNG only: the EXR is the final radiance), then the final one."""
        started = time.perf_counter() if started is None else started
        full = self.size or (self.scene.camera.width, self.scene.camera.height)
        coarse = self.render(COARSE_SAMPLES, coarse_size(full))
        write_image(self.image_path, blow_up(coarse.image, full))
        if on_frame:
            on_frame(Frame(coarse, False, time.perf_counter() - started))
        r = self.render()
        write_image(self.image_path, r.image)
        write_image(self.image_path.with_suffix(".exr"), r.image)
        if on_frame:
            on_frame(Frame(r, True, time.perf_counter() - started))
        cache = None
        if self.bake is not None and self.cache_path is not None and change.seconds_bake > 0:
            save_brickmap(self.cache_path, self.bake.brickmap)
        if self.bake is not None and self.cache_path is not None:
            cache = str(self.cache_path)
        return Update(change.change, change.rebaked, change.seconds_bake, None, r.seconds,
                      str(self.image_path), cache)

    def initial(self, on_frame=None) -> Update:
        return self._render_and_write(self.start(), on_frame)

    def update(self, on_frame=None) -> Update:
        """Reload the file, redo what its edit needs, then the coarse and the final frame
        (each to `on_frame(Frame)` as it is written)."""
        started = time.perf_counter()
        change = self.reload()
        if change.error is not None:
            return Update("error", [], 0.0, change.error, 0.0, str(self.image_path),
                          str(self.cache_path) if self.bake else None)
        return self._render_and_write(change, on_frame, started)


def _watch_thread(paths, events: queue.Queue, stop: threading.Event):
    """Push one item per batch of changes to the watched files (armed before it returns)."""
    files = {str(p) for p in paths}
    armed = threading.Event()

    def run():
        dirs = sorted({str(Path(p).parent) for p in files})
        gen = watchfiles.watch(*dirs, stop_event=stop, yield_on_timeout=True, rust_timeout=200,
                               watch_filter=lambda _change, path: str(Path(path)) in files,
                               debounce=300, step=50)
        for changes in gen:
            armed.set()  # the first (timeout) yield comes once the watcher is running
            if changes:
                events.put(changes)

    t = threading.Thread(target=run, daemon=True, name="watch")
    t.start()
    armed.wait(10.0)
    return t


class SceneWatcher:
    """The scene file and the files it names, watched (armed when made); `saved` waits for
    the next batch of saves (those that arrived together count once), `follow` watches the
    files a reloaded scene newly names. `watch` and the viewer both use it."""

    def __init__(self, scene_path):
        self.scene_path = Path(scene_path)
        self.events, self._stop = queue.Queue(), threading.Event()
        self.watched = referenced_files(self.scene_path)
        _watch_thread(self.watched, self.events, self._stop)

    def saved(self, timeout=0.5) -> bool:
        try:
            self.events.get(timeout=timeout)
        except queue.Empty:
            return False
        while not self.events.empty():
            self.events.get_nowait()
        return True

    def follow(self):
        now = referenced_files(self.scene_path)
        if set(now) - set(self.watched):  # the scene names a new file: watch it too
            self._stop.set()
            self._stop = threading.Event()
            self.watched = now
            _watch_thread(self.watched, self.events, self._stop)

    def stop(self):
        self._stop.set()


def run_watch(session: LookdevSession, *, as_json=False, max_updates=None,
              out=sys.stdout, err=sys.stderr) -> int:
    """The watch loop: an initial bake and render, then one update per save. Each coarse
    frame goes to the progress line only (never a JSON object)."""
    watcher = SceneWatcher(session.scene_path)

    def on_frame(f: Frame):
        if not f.final:
            h, w = f.render.image.shape[:2]
            session.progress.note(f"coarse frame {w}x{h}, {COARSE_SAMPLES} sample after "
                                  f"{f.seconds:.2f} s; refining")

    done = 0
    try:
        _emit(session.initial(on_frame), as_json, out, err)
        done += 1
        while max_updates is None or done < max_updates:
            if not watcher.saved():
                continue
            _emit(session.update(on_frame), as_json, out, err)
            done += 1
            watcher.follow()
    except KeyboardInterrupt:
        pass
    finally:
        watcher.stop()
    return 0


def _emit(u: Update, as_json, out, err):
    if u.error is not None:
        print(f"preview watch: error: {u.error} (keeping the last good image)", file=err,
              flush=True)
    if as_json:
        print(json.dumps(u.to_dict()), file=out, flush=True)
    elif u.error is None:
        what = ("re-rendered" if u.change == "render" else
                f"re-shaded {', '.join(u.rebaked)}" if u.change == "material" else "baked")
        print(f"{u.image}: {what} in {u.seconds_bake:.2f} s, rendered in "
              f"{u.seconds_render:.2f} s", file=out, flush=True)


def cmd_watch(args):
    scene_path = Path(args.scene)
    if not scene_path.is_file():
        raise SceneError("no such file", scene_path)
    out_dir = Path(args.output)
    cache = Path(args.cache) if args.cache else out_dir / f"{scene_path.stem}.rcache"
    session = LookdevSession(scene_path, out_dir, cache, size=args.size, samples=args.samples,
                             method=args.method, seed=args.seed,
                             hit_lighting=args.hit_lighting,
                             progress=Progress(enabled=False if args.json else None))
    run_watch(session, as_json=args.json, max_updates=args.max_updates)


def register(sub):
    p = sub.add_parser("watch", help="re-render on every save, redoing only what the edit needs")
    p.add_argument("scene")
    p.add_argument("-o", "--output", default="watch", help="output folder (default ./watch)")
    p.add_argument("--cache", default=None, help="cache file written after each bake "
                                                 "(default DIR/SCENE.rcache)")
    p.add_argument("--size", type=image_size, default=None)
    p.add_argument("--samples", type=positive_int, default=16)
    p.add_argument("--method", choices=("cache", "traced"), default="cache")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hit-lighting", choices=HIT_LIGHTING, default=None)
    p.add_argument("--max-updates", type=positive_int, default=None,
                   help="stop after this many updates, the initial one included")
    p.add_argument("--json", action="store_true", help="one JSON object per save, no progress")
    p.set_defaults(func=cmd_watch)
