"""The panel's edits: the selected object's material, the lights, and "save".

Each editor is a structure that draws its own widgets (`controls(app, imgui)`, as the modes
do) over plain methods that the widgets call and the tests call without a window: `set`
writes the edit into the scene's text (`preview.scene_edits`, so comments and layout stay
the artist's) and hands that text to the hot reload (`hot_reload.HotReload.edit`), which
applies it by the lookdev loop's one rule (a reflected object's colour re-shades it alone, a
light rebakes); `Save.save` writes the text to the scene file, which the watcher then reloads
(nothing changed: a re-render). An edit the file cannot hold (a groom's strands, an object of
an included USD file) is refused with its one-line error in the panel.

A slider applies its value when it is let go (`is_item_deactivated_after_edit`), not on
every step of a drag: a light's edit is a rebake. Until then the editor shows the dragged
value (`pending`), not the scene's.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from bake.errors import SceneError
from preview.scene_edits import (
    edit_light,
    edit_object_material,
    light_entries,
    object_material,
    save_scene,
)

# (key, widget, range): what the material editor offers, in panel order
MATERIAL_FIELDS = (("color", "colour", None), ("diffuse", "slider", (0.0, 1.0)),
                   ("specular", "slider", (0.0, 1.0)), ("shininess", "slider", (1.0, 200.0)),
                   ("emission", "colour", None), ("reflectivity", "slider", (0.0, 1.0)),
                   ("cone", "slider", (0.0, 45.0)), ("roughness", "slider", (0.0, 1.0)))
LIGHT_FIELDS = (("intensity", "slider", (0.0, 50.0)), ("color", "colour", None),
                ("position", "drag", None))


def tidy(value):
    """A panel value as the file should hold it: 4 significant digits, not float32 noise."""
    if np.ndim(value) > 0:
        return [tidy(v) for v in value]
    return float(f"{float(value):.4g}")


def _widget(imgui, label, kind, value, bounds):
    """One field's widget: (the value shown, whether the edit is finished)."""
    if kind == "slider":
        _, value = imgui.slider_float(label, float(value), *bounds)
    elif kind == "colour":
        _, value = imgui.color_edit3(label, [float(x) for x in value])
    else:
        _, value = imgui.drag_float3(label, [float(x) for x in value], 0.01)
    return value, imgui.is_item_deactivated_after_edit()


@lru_cache(maxsize=64)
def _material_of(text, obj):
    """(material name, None) or (None, why not): parsed once per text, not every frame."""
    try:
        return object_material(text, obj), None
    except SceneError as e:
        return None, str(e)


class Editor:
    """What the material and light editors share: the selection, the dragged values."""

    title = ""
    fields = ()

    def __init__(self):
        self.selected = 0
        self.pending = {}  # key -> value shown while dragged (reset on a new selection)
        self.seen = None  # (hot.loads, selection) the pending values belong to

    def set(self, hot, target, values):
        """Write `values` into the scene text for `target` and reload with it; a refusal's
        one line goes to the panel's status. Returns whether the edit was taken."""
        try:
            text = self.edited(hot.text, target, {k: tidy(v) for k, v in values.items()},
                               hot.session.scene_path)
        except SceneError as e:
            hot.status = f"cannot edit: {e}"
            return False
        hot.edit(text)
        return True

    def edited(self, text, target, values, path):
        raise NotImplementedError

    def current(self, app, target) -> dict:
        """The target's values in the scene now shown."""
        raise NotImplementedError

    def targets(self, app) -> list[str]:
        raise NotImplementedError

    def controls(self, app, imgui):
        hot = app.hot
        if hot is None or hot.text is None or not imgui.collapsing_header(self.title):
            return
        names = self.targets(app)
        if not names:
            imgui.text("(none in this file)")
            return
        self.selected = min(self.selected, len(names) - 1)
        changed, self.selected = imgui.combo(f"{self.title} of", self.selected, names)
        target = names[self.selected]
        if changed or self.seen != (hot.loads, target):
            self.pending, self.seen = {}, (hot.loads, target)
        values = self.current(app, target)
        if values is None:
            return
        for key, kind, bounds in self.fields:
            if key not in values:
                continue
            shown, done = _widget(imgui, f"{key}##{self.title}", kind,
                                  self.pending.get(key, values[key]), bounds)
            if shown != self.pending.get(key, values[key]):
                self.pending[key] = shown
            if done:
                self.set(hot, target, {key: self.pending.get(key, shown)})


class MaterialEditor(Editor):
    """The material of an object of the file (its [materials] table: every object that
    shares it changes too, as the file says)."""

    title = "material"
    fields = MATERIAL_FIELDS

    def targets(self, app):
        return [o.name for o in app.scene.objects if o.hair is None]

    def edited(self, text, target, values, path):
        return edit_object_material(text, target, values, path)

    def current(self, app, target):
        name, why = _material_of(app.hot.text, target)
        if name is None:  # shown, not editable: where to edit it instead
            app.imgui_mod.text_wrapped(why)
            return None
        m = app.scene.materials.get(name)
        if m is None:
            return None
        values = {k: getattr(m, k) for k, _, _ in self.fields}
        if m.texture is not None:  # the texture replaces the colour
            values.pop("color")
            app.imgui_mod.text(f"texture: {m.texture['kind']} (material {name!r})")
        else:
            app.imgui_mod.text(f"material {name!r}")
        if not m.reflectivity > 0:
            for k in ("cone", "roughness"):
                values.pop(k)
        return {k: (list(v) if hasattr(v, "__len__") else v) for k, v in values.items()}


class LightEditor(Editor):
    """A [[lights]] entry of the file (an edit rebakes: every baked point sees the light)."""

    title = "light"
    fields = LIGHT_FIELDS

    def targets(self, app):
        return light_entries(app.hot.text)

    def edited(self, text, target, values, path):
        return edit_light(text, target, values, path)

    def current(self, app, target):
        i = light_entries(app.hot.text).index(target)
        if i >= len(app.scene.lights):
            return None
        light = app.scene.lights[i]
        values = {"intensity": light.intensity, "color": list(light.color)}
        if light.position is not None:
            values["position"] = list(light.position)
        return values


class Save:
    """Write the panel's edits into the scene file (its comments and layout kept)."""

    title = "save"

    @staticmethod
    def unsaved(hot):
        return hot.text is not None and hot.text != hot.file_text()

    @staticmethod
    def save(hot):
        save_scene(hot.session.scene_path, hot.text)
        hot.status = f"saved {hot.session.scene_path.name}"

    def controls(self, app, imgui):
        hot = app.hot
        if hot is None or not self.unsaved(hot):
            return
        if imgui.button(f"save edits to {hot.session.scene_path.name}"):
            self.save(hot)


def editors():
    """The panel's editing structures, in panel order (each window has its own)."""
    return MaterialEditor(), LightEditor(), Save()
