"""glTF scenes: a file written here with trimesh loads as the TOML scene it stands for.

The glTF scene is a glossy floor (a dielectric below the reflector roughness) and a metal
ball under a parent node, a point light (candela) and a camera (yfov, aspect ratio); the
TOML twin spells out what README's mapping table says they become. Same vertices, normals,
UVs, materials, light and camera, and the traced renders agree to rounding.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from PIL import Image

from bake.cli import main as bake_main
from bake.scene import gltf
from bake.scene.generators import plane, sphere
from bake.scene.load import load_scene, scene_from_dict
from preview.reflect import Context, render

S2 = math.sqrt(0.5)


def write_gltf(folder, name="set.gltf", edit=None):
    """The set as a .gltf (JSON + .bin buffers); `edit(doc)` changes its JSON first."""
    floor = plane(width=3.0, depth=3.0, subdivisions=4)
    ball = sphere(radius=0.4, subdivisions=12)
    floor.visual.material = trimesh.visual.material.PBRMaterial(
        name="tile", baseColorFactor=[255, 255, 255, 255], metallicFactor=0.0,
        roughnessFactor=0.3)
    ball.visual.material = trimesh.visual.material.PBRMaterial(
        name="gold", baseColorFactor=[255, 255, 255, 255], metallicFactor=1.0,
        roughnessFactor=0.6)
    scene = trimesh.Scene()
    scene.add_geometry(floor, node_name="floor", geom_name="floor")
    files = scene.export(file_type="gltf", include_normals=True)
    doc = json.loads(files.pop("model.gltf"))
    # the ball by hand, under a parent node, so the node hierarchy is exercised
    ball_files = trimesh.Scene({"ball": ball}).export(file_type="gltf", include_normals=True)
    ball_doc = json.loads(ball_files.pop("model.gltf"))
    _merge(doc, files, ball_doc, ball_files)
    # exact factors (trimesh stores 8-bit colours) and a tinted metal
    doc["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"] = [0.3, 0.35, 0.4, 1.0]
    doc["materials"][1]["pbrMetallicRoughness"]["baseColorFactor"] = [0.9, 0.7, 0.2, 1.0]
    doc["materials"][1]["emissiveFactor"] = [0.1, 0.0, 0.0]
    nodes = doc["nodes"]
    ball_node = len(nodes) - 1
    nodes[ball_node]["translation"] = [0.0, 0.2, 0.0]
    nodes.append({"name": "stand", "translation": [0.2, 0.3, -0.1], "children": [ball_node]})
    nodes.append({"name": "bulb", "translation": [0.5, 2.0, 1.0],
                  "extensions": {"KHR_lights_punctual": {"light": 0}}})
    # camera at (0, 1.5, 3) looking down 45 degrees about X
    nodes.append({"name": "cam", "translation": [0.0, 1.5, 3.0],
                  "rotation": [-math.sin(math.pi / 8), 0.0, 0.0, math.cos(math.pi / 8)],
                  "camera": 0})
    doc["scenes"][0]["nodes"] = [0, len(nodes) - 3, len(nodes) - 2, len(nodes) - 1]
    doc["extensionsUsed"] = ["KHR_lights_punctual"]
    doc["extensions"] = {"KHR_lights_punctual": {"lights": [
        {"type": "point", "color": [1.0, 0.9, 0.8], "intensity": 2.0 * gltf.LUMENS_PER_WATT}]}}
    doc["cameras"] = [{"type": "perspective", "perspective": {
        "yfov": math.radians(40.0), "aspectRatio": 2.0, "znear": 0.01}}]
    if edit is not None:
        edit(doc)
    for k, v in files.items():
        (folder / k).write_bytes(v)
    (folder / name).write_text(json.dumps(doc))
    return folder / name


def _merge(doc, files, other, other_files):
    """Append `other`'s one mesh (its accessors, views, buffers, material) to `doc`."""
    nb, nv, na, nm = (len(doc[k]) for k in ("buffers", "bufferViews", "accessors", "materials"))
    for i, b in enumerate(other["buffers"]):
        uri = f"ball_{i}.bin"
        files[uri] = other_files[b["uri"]]
        doc["buffers"].append({**b, "uri": uri})
    doc["bufferViews"] += [{**v, "buffer": v["buffer"] + nb} for v in other["bufferViews"]]
    doc["accessors"] += [{**a, "bufferView": a["bufferView"] + nv} for a in other["accessors"]]
    doc["materials"] += other["materials"]
    mesh = other["meshes"][0]
    for p in mesh["primitives"]:
        p["attributes"] = {k: v + na for k, v in p["attributes"].items()}
        p["indices"] += na
        p["material"] += nm
    doc["meshes"].append(mesh)
    doc["nodes"].append({"name": "ball", "mesh": len(doc["meshes"]) - 1})


def twin(rate):
    """The TOML scene the glTF file stands for, per README's mapping table."""
    gold_f0 = 0.04 + (0.6 - 0.04) * 1.0  # mean base colour 0.6, metallic 1
    return {
        "scene": {"rate": rate, "ao_samples": 4},
        "camera": {"position": [0.0, 1.5, 3.0], "look_at": [0.0, 0.0, 1.5], "fov": 40.0,
                   "resolution": [720, 360]},
        "environment": {"color": [0.0, 0.0, 0.0]},
        "lights": [{"type": "point", "position": [0.5, 2.0, 1.0], "intensity": 2.0,
                    "color": [1.0, 0.9, 0.8]}],
        "materials": {
            "tile": {"color": [0.3, 0.35, 0.4], "diffuse": 1.0, "specular": 0.04,
                     "shininess": 2 / 0.09 ** 2 - 2, "reflectivity": 0.04, "lobe": "ggx",
                     "roughness": 0.09},
            "gold": {"color": [0.9, 0.7, 0.2], "diffuse": 0.0, "specular": gold_f0,
                     "shininess": 2 / 0.36 ** 2 - 2, "reflectivity": gold_f0, "lobe": "ggx",
                     "roughness": 0.36, "emission": [0.1, 0.0, 0.0]},
        },
        "objects": [
            {"name": "floor", "generator": "plane", "material": "tile",
             "params": {"width": 3.0, "depth": 3.0, "subdivisions": 4}},
            {"name": "ball", "generator": "sphere", "material": "gold",
             "params": {"radius": 0.4, "subdivisions": 12},
             "transform": {"translate": [0.2, 0.5, -0.1]}},
        ],
    }


@pytest.fixture
def set_gltf(tmp_path):
    return write_gltf(tmp_path)


def test_gltf_matches_its_toml_twin(set_gltf):
    g = load_scene(set_gltf)
    t = scene_from_dict(twin(g.rate), set_gltf.parent / "twin.toml")
    assert [o.name for o in g.objects] == ["floor", "ball"]
    for a, b in zip(g.objects, t.objects, strict=True):
        np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-6)
        np.testing.assert_allclose(a.normals, b.normals, atol=1e-6)  # the file's own
        np.testing.assert_allclose(a.uv, b.uv, atol=1e-6)
        np.testing.assert_array_equal(a.faces, b.faces)
        assert (a.reflected, a.reflector) == (b.reflected, b.reflector) == (True, True)
        assert a.material.lobe == b.material.lobe == "ggx"
        for k in ("color", "emission", "diffuse", "specular", "shininess", "reflectivity",
                  "roughness"):
            np.testing.assert_allclose(getattr(a.material, k), getattr(b.material, k),
                                       rtol=1e-6, err_msg=k)
    (lg,), (lt,) = g.lights, t.lights
    assert lg.type == lt.type == "point"
    np.testing.assert_allclose(lg.position, lt.position, atol=1e-9)
    assert lg.intensity == pytest.approx(lt.intensity)
    np.testing.assert_allclose(lg.color, lt.color)
    cg, ct = g.camera, t.camera
    np.testing.assert_allclose(cg.position, ct.position, atol=1e-9)
    for a, b in zip(cg.basis(), ct.basis(), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)
    assert (cg.fov, cg.width, cg.height) == pytest.approx((ct.fov, ct.width, ct.height))

    size = (48, 24)
    img_g = render(Context.build(g), "traced", 4, size=size, seed=3).image
    img_t = render(Context.build(t), "traced", 4, size=size, seed=3).image
    assert img_g.max() > 0.01  # something is lit
    rmse = float(np.sqrt(np.mean((img_g - img_t) ** 2)))
    assert rmse < 1e-5 * float(img_t.mean()) + 1e-7, rmse


def test_rough_dielectric_is_not_a_reflector_and_spot_units(tmp_path):
    def edit(doc):
        doc["materials"][0]["pbrMetallicRoughness"]["roughnessFactor"] = 0.8
        doc["extensions"]["KHR_lights_punctual"]["lights"] = [{
            "type": "spot", "intensity": 683.0,
            "spot": {"innerConeAngle": math.radians(10), "outerConeAngle": math.radians(25)}}]
    s = load_scene(write_gltf(tmp_path, edit=edit))
    floor = s.objects[0]
    assert not floor.reflector and floor.material.reflectivity == 0
    assert floor.material.roughness == pytest.approx(0.64)
    (light,) = s.lights
    assert light.intensity == pytest.approx(1.0)  # 683 cd = 1 W/sr
    assert (light.cone, light.penumbra) == pytest.approx((10.0, 15.0))
    np.testing.assert_allclose(light.direction, [0, 0, -1], atol=1e-12)  # the node's -Z


def test_base_color_texture_is_an_image_texture(tmp_path):
    Image.new("RGB", (4, 4), (200, 100, 50)).save(tmp_path / "tile.png")

    def edit(doc):
        doc["images"] = [{"uri": "tile.png"}]
        doc["textures"] = [{"source": 0}]
        doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = {"index": 0}
    s = load_scene(write_gltf(tmp_path, edit=edit))
    tex = s.objects[0].material.texture
    assert tex["kind"] == "image" and tex["file"] == str(tmp_path / "tile.png") and tex["srgb"]


def test_glb_loads_the_same_geometry(tmp_path, set_gltf):
    glb = tmp_path / "set.glb"
    glb.write_bytes(trimesh.load(set_gltf, force="scene").export(file_type="glb"))
    g, b = load_scene(set_gltf), load_scene(glb)
    by_name = sorted(b.objects, key=lambda o: o.name)
    for a, c in zip(sorted(g.objects, key=lambda o: o.name), by_name, strict=True):
        np.testing.assert_allclose(a.vertices, c.vertices, atol=1e-6)


def _one_line_refusal(path, capsys):
    assert bake_main([str(path), "-o", str(path.parent / "x.rcache")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert not (path.parent / "x.rcache").exists()
    return err


def test_broken_file_is_one_scene_error(tmp_path, capsys):
    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    assert "broken.glb" in _one_line_refusal(bad, capsys)
    text = tmp_path / "broken.gltf"
    text.write_text("{not json")
    assert "not a glTF file" in _one_line_refusal(text, capsys)


def test_missing_texture_is_one_scene_error(tmp_path, capsys):
    def edit(doc):
        doc["images"] = [{"uri": "gone.png"}]
        doc["textures"] = [{"source": 0}]
        doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = {"index": 0}
    err = _one_line_refusal(write_gltf(tmp_path, edit=edit), capsys)
    assert "gone.png does not exist" in err and "images[0].uri" in err
