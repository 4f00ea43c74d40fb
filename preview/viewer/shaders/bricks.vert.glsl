// Brick outlines: the 12 edges of a unit cube, instanced per brick (grid coords, level).
// With a slice, bricks that miss the slab are culled and the rest cut at its faces
// (slab.frag.glsl).
#include "slab.glsl"
uniform mat4 view_projection;
uniform vec3 bm_origin;
uniform float bm_size;
uniform vec4 palette[8];
in vec3 in_corner;
in vec4 in_brick;  // bx, by, bz, level
out vec4 v_color;
out float v_slab;

void main() {
    float edge = bm_size / exp2(in_brick.w);
    vec3 lo = bm_origin + in_brick.xyz * edge;
    vec3 p = lo + in_corner * edge;
    v_color = palette[int(in_brick.w) % 8];
    v_slab = slab_coord(p);
    gl_Position = view_projection * vec4(p, 1.0);
    if (slab_axis >= 0 && (lo[slab_axis] > slab_range.y || lo[slab_axis] + edge < slab_range.x))
        gl_Position = SLAB_CULLED;
}
