"""A base colour image embedded in a glTF (a .glb buffer, a data: URI) is the same image
texture as that image beside a .gltf: same pixels read, same traced render; the file it is
written to is named by content, so the cache fingerprint is stable across loads."""

from __future__ import annotations

import base64
import json
import struct

import numpy as np
from PIL import Image

from bake.pipeline.fingerprint import cache_inputs
from bake.scene.load import load_scene
from preview.reflect import Context, render
from tests.test_gltf import write_gltf


def _textured(doc):
    doc["images"] = [{"uri": "tile.png"}]
    doc["textures"] = [{"source": 0}]
    doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = {"index": 0}


def pack_glb(gltf_path, out):
    """The .gltf with its .bin buffers and its image files packed into one .glb: every
    buffer and image becomes a bufferView of the BIN chunk (4-byte aligned)."""
    doc = json.loads(gltf_path.read_text())
    blob, starts = bytearray(), []
    for b in doc["buffers"]:
        starts.append(len(blob))
        blob += (gltf_path.parent / b["uri"]).read_bytes()
        blob += b"\0" * (-len(blob) % 4)
    for v in doc["bufferViews"]:
        v["byteOffset"] = v.get("byteOffset", 0) + starts[v["buffer"]]
        v["buffer"] = 0
    for img in doc["images"]:
        data = (gltf_path.parent / img.pop("uri")).read_bytes()
        doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
        img.update(bufferView=len(doc["bufferViews"]) - 1, mimeType="image/png")
        blob += data + b"\0" * (-len(data) % 4)
    doc["buffers"] = [{"byteLength": len(blob)}]
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + len(blob)
    out.write_bytes(struct.pack("<4sII", b"glTF", 2, total)
                    + struct.pack("<I4s", len(text), b"JSON") + text
                    + struct.pack("<I4s", len(blob), b"BIN\0") + bytes(blob))
    return out


def test_embedded_base_color_is_the_file_texture(tmp_path):
    # a pattern, so a wrong lookup (flipped, offset, the factor instead) shows in the render
    pixels = (np.indices((8, 8)).sum(0) % 2 * 180 + 40).astype(np.uint8)
    Image.fromarray(np.stack([pixels, pixels[::-1], np.full_like(pixels, 90)], -1)).save(
        tmp_path / "tile.png")
    png = (tmp_path / "tile.png").read_bytes()
    files = load_scene(write_gltf(tmp_path, edit=_textured))
    glb = load_scene(pack_glb(tmp_path / "set.gltf", tmp_path / "packed.glb"))

    def inline(doc):
        _textured(doc)
        doc["images"][0]["uri"] = "data:image/png;base64," + base64.b64encode(png).decode()
    (tmp_path / "inline").mkdir()
    data_uri = load_scene(write_gltf(tmp_path / "inline", edit=inline))

    size = (48, 24)
    want = render(Context.build(files), "traced", 4, size=size, seed=3).image
    for scene in (glb, data_uri):
        tex = scene.objects[0].material.texture
        assert tex["kind"] == "image" and tex["srgb"]
        with open(tex["file"], "rb") as f:
            assert f.read() == png
        got = render(Context.build(scene), "traced", 4, size=size, seed=3).image
        np.testing.assert_allclose(got, want, atol=1e-5 * float(want.mean()) + 1e-7)
    # a second load names the same file (by content): the cache fingerprint is stable
    again = load_scene(tmp_path / "packed.glb")
    assert again.objects[0].material.texture == glb.objects[0].material.texture
    assert cache_inputs(again) == cache_inputs(glb)
    untextured = load_scene(write_gltf(tmp_path / "inline"))
    plain = render(Context.build(untextured), "traced", 4, size=size, seed=3).image
    assert np.abs(plain - want).max() > 0.01  # the texture shows: the test can fail
