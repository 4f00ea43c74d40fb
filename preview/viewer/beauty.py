"""The beauty pass: the scene's triangles shaded per fragment as the renderer's camera pass
shades a hit, less its shadows, ambient occlusion and area-light sampling
(shaders/beauty.frag.glsl): textures evaluated at the fragment (textures.glsl, the GLSL copy
of `bake.scene.textures`), dents and scratches bumping the shading normal (detail.glsl, of
`bake.scene.detail`), the shading normal interpolated from the mesh's own (crease) normals
with `bake.render.geometry`'s fallback to the face normal.

Each object is drawn with its own `Material` uniform block (`textures_gl.material_block`)
and, for an image texture, its image; the renderer owns one `BeautySurfaces` per loaded scene
and asks it to draw.
"""

from __future__ import annotations

import numpy as np

from bake.render.geometry import _SMOOTH_COS
from preview.viewer import glsl, mesh, textures_gl
from preview.viewer.noise_gl import NoiseTables

MATERIAL_BINDING = 6  # the Material block's binding point (NoiseTables has noise_gl's)
IMAGE_UNIT = 0  # texture unit of an object's image


def _runs(objs):
    """(object, first vertex, count) of each run of equal values of `objs` (rows in
    `mesh.camera_objects` order: one run per object)."""
    starts = np.flatnonzero(np.r_[True, objs[1:] != objs[:-1]])
    counts = np.diff(np.r_[starts, len(objs)])
    return [(int(objs[s]), int(s), int(c)) for s, c in zip(starts, counts, strict=True)]


class BeautySurfaces:
    """The scene's triangles in the beauty pass: `vbo` holds `mesh.scene_vertices`' rows and
    `objs` each row's object."""

    def __init__(self, ctx, scene, vbo, objs):
        self.ctx, self.scene, self.vbo = ctx, scene, vbo
        self.surface_vbo = ctx.buffer(mesh.surface_vertices(scene).tobytes())
        self.tables = NoiseTables(ctx)
        self.draws = []  # (first vertex, count, Material block buffer, image texture or None)
        for i, first, count in _runs(objs):
            o = scene.objects[i]
            block = textures_gl.material_block(o.material, vertex_colour=o.hair is not None)
            image = None if o.hair is not None else textures_gl.image_texture(ctx, o.material)
            self.draws.append((first, count, ctx.buffer(block), image))
        self.defines = {**textures_gl.defines(), "SMOOTH_COS": repr(_SMOOTH_COS)}
        self._programs = {}  # (encoded, detail) -> (program, vertex array)

    def program(self, encoded=False, detail=True):
        """(program, vertex array); encoded: fragments write display values (glsl.ENCODE);
        detail: textures and bump per fragment (a compile-time switch: a software
        rasteriser runs both sides of a uniform branch)."""
        key = (encoded, detail)
        if key not in self._programs:
            defines = {**self.defines, **(glsl.ENCODE if encoded else {}),
                       "FRAGMENT_DETAIL": int(bool(detail))}
            prog = glsl.program(self.ctx, "beauty.vert.glsl", "beauty.frag.glsl",
                                defines=defines)
            for uniform, value in mesh.light_uniforms(self.scene).items():
                prog[uniform].value = value
            # the rows' unused columns (the corner normal) are skipped
            fmt = " ".join(f if a in prog else f"{f[0]}x4" for f, a in
                           zip(mesh.LAYOUT.split(), mesh.ATTRIBUTES, strict=True))
            used = [a for a in mesh.ATTRIBUTES if a in prog]
            surface_fmt = " ".join(f if a in prog else f"{f[0]}x4" for f, a in
                                   zip(mesh.SURFACE_LAYOUT.split(), mesh.SURFACE_ATTRIBUTES,
                                       strict=True))
            surface_used = [a for a in mesh.SURFACE_ATTRIBUTES if a in prog]
            vao = self.ctx.vertex_array(prog, [
                (self.vbo, fmt, *used), (self.surface_vbo, surface_fmt, *surface_used)])
            self._programs[key] = (prog, vao)
        return self._programs[key]

    def draw(self, view_projection, eye, encoding, fragment_detail=True):
        """Every object with its own material, depth-tested (the caller's state);
        `fragment_detail`: textures and bump per fragment, else at the corners
        (`Settings.fragment_detail`)."""
        prog, vao = self.program(encoding is not None, fragment_detail)
        prog["view_projection"].write(np.asarray(view_projection).T.astype("f4").tobytes())
        prog["eye"].value = tuple(float(x) for x in eye)
        glsl.set_encoding(prog, encoding)
        self.tables.bind(prog)
        prog["Material"].binding = MATERIAL_BINDING
        if "mat_image" in prog:
            prog["mat_image"].value = IMAGE_UNIT
        for first, count, block, image in self.draws:
            block.bind_to_uniform_block(MATERIAL_BINDING)
            if image is not None:
                image.use(IMAGE_UNIT)
            vao.render(self.ctx.TRIANGLES, vertices=count, first=first)

    def release(self):
        for prog, vao in self._programs.values():
            vao.release()
            prog.release()
        for _, _, block, image in self.draws:
            block.release()
            if image is not None:
                image.release()
        self.surface_vbo.release()
        self.tables.release()
