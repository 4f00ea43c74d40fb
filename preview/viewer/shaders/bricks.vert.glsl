// Brick outlines: merged grid-line segments of one level's bricks, in world units
// (overlays.BrickOutlines), in that level's colour. A slice cuts them in slab.frag.glsl.
#include "slab.glsl"
uniform mat4 view_projection;
uniform vec4 color;
in vec3 in_pos;
out vec4 v_color;
out float v_slab;

void main() {
    v_color = color;
    v_slab = slab_coord(in_pos);
    gl_Position = view_projection * vec4(in_pos, 1.0);
}
