// Brick outlines: merged grid-line segments of one level's bricks, in world units
// (overlays.BrickOutlines), in that level's colour, encoded here once a vertex for a display
// frame (the colour is constant). A slice clips them (slab.glsl).
#include "encode.glsl"
#include "slab.glsl"
uniform mat4 view_projection;
uniform vec4 color;
in vec3 in_pos;
out vec4 v_color;

void main() {
    v_color = FRAME_OUT(color);
    slab_clip(in_pos);
    gl_Position = view_projection * vec4(in_pos, 1.0);
}
