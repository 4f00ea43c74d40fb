"""Edits written back into a scene file (preview/scene_edits.py): the artist's comments,
blank lines and key order survive, the edited values read back through the scene loader,
and an edit that the file cannot hold (a groom's generated strands, an object of an included
file) is refused in one line naming where the value lives."""

from __future__ import annotations

import difflib
from pathlib import Path

import numpy as np
import pytest

from bake.digest import digest
from bake.errors import SceneError, user_error_message
from bake.scene.load import load_scene
from preview.scene_edits import (
    edit_light,
    edit_material,
    edit_object_material,
    light_entries,
    object_material,
    save_scene,
)

ASSETS = Path(__file__).resolve().parents[1] / "assets"
POTATO = ASSETS / "potato.toml"


def _changed_lines(before, after):
    """The lines removed and added between two texts (difflib, not the module's own view)."""
    diff = list(difflib.ndiff(before.splitlines(), after.splitlines()))
    return ([d[2:] for d in diff if d.startswith("- ")],
            [d[2:] for d in diff if d.startswith("+ ")])


def test_material_edit_keeps_comments_and_layout_and_reads_back(tmp_path):
    text = POTATO.read_text()
    edited = edit_object_material(text, "potato", {
        "specular": 0.35, "color": np.array([0.2, 0.7, 0.3]), "texture": None})
    removed, added = _changed_lines(text, edited)
    # exactly the potato's lines: the texture dropped, the specular replaced, a colour added
    assert removed == ['texture = { kind = "spots", scale = 0.008, density = 0.35, seed = 3 }',
                       "specular = 0.15"]
    assert sorted(added) == ["color = [0.2, 0.7, 0.3]", "specular = 0.35"]
    # every comment of the original is still there, in order
    comments = [line for line in text.splitlines() if "#" in line]
    assert [line for line in edited.splitlines() if "#" in line] == comments
    path = tmp_path / "potato.toml"
    save_scene(path, edited)
    scene = load_scene(path)
    m = scene.materials["potato"]
    assert m.texture is None and m.specular == 0.35 and np.allclose(m.color, [0.2, 0.7, 0.3])
    # what was not edited reads back as before
    orig = load_scene(POTATO)
    assert digest(scene.materials["table"]) == digest(orig.materials["table"])
    assert digest(scene.lights) == digest(orig.lights)
    assert [o.name for o in scene.objects] == [o.name for o in orig.objects]
    assert not [p.name for p in tmp_path.iterdir() if p.name != "potato.toml"]  # no temp left


def test_light_edit_keeps_the_trailing_comment_of_a_replaced_value(tmp_path):
    text = POTATO.read_text()
    assert light_entries(text) == ["softbox", "key"]
    edited = edit_light(text, "softbox", {"v": [0.0, 0.0, 0.3], "intensity": 9.5})
    removed, added = _changed_lines(text, edited)
    assert removed == ["v = [0.0, 0.0, 0.25]      # u x v points down: the softbox faces the "
                       "table", "intensity = 14.0"]
    assert added == ["v = [0.0, 0.0, 0.3]      # u x v points down: the softbox faces the "
                     "table", "intensity = 9.5"]
    edited = edit_light(edited, 1, {"color": [1.0, 0.9, 0.8]})
    path = tmp_path / "potato.toml"
    save_scene(path, edited)
    lights = load_scene(path).lights
    assert lights[0].intensity == 9.5 and np.allclose(lights[0].v, [0.0, 0.0, 0.3])
    assert lights[1].name == "key" and np.allclose(lights[1].color, [1.0, 0.9, 0.8])
    with pytest.raises(SceneError, match="no \\[\\[lights\\]\\] entry 'fill'.*softbox, key"):
        edit_light(text, "fill", {"intensity": 1.0})


def test_an_object_of_a_groom_or_an_included_file_is_refused_in_one_line():
    fur = (ASSETS / "fur.toml").read_text()
    assert object_material(fur, "floor") == "floor"
    groom = next(o.name for o in load_scene(ASSETS / "fur.toml").objects if o.hair is not None)
    with pytest.raises(SceneError) as e:
        edit_object_material(fur, groom, {"diffuse": 0.5})
    msg = user_error_message(e.value)
    assert "groom generator" in msg and "\n" not in msg
    included = ('[scene]\nusd = "set.usda"  # the set\nrate = 0.01\n\n[[prims]]\n'
                'path = "/set/*"\ncone = 8.0\n')
    with pytest.raises(SceneError) as e:
        edit_object_material(included, "/set/counter", {"color": [1.0, 0.0, 0.0]})
    msg = user_error_message(e.value)
    assert "included file 'set.usda'" in msg and "[[prims]]" in msg and "\n" not in msg
    with pytest.raises(SceneError, match="no \\[\\[objects\\]\\] entry named 'teapot'"):
        edit_object_material(POTATO.read_text(), "teapot", {"diffuse": 0.5})
    with pytest.raises(SceneError, match="not a \\[materials.chrome\\] table"):
        edit_material(POTATO.read_text(), "chrome", {"diffuse": 0.5})
