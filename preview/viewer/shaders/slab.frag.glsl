// Overlay colour, limited to the slice (brick outlines cut at the slab's faces).
#include "encode.glsl"
#include "slab.glsl"
in vec4 v_color;
in float v_slab;
out vec4 frag;

void main() {
    if (!slab_contains(v_slab)) discard;
    frag = FRAME_OUT(v_color);
}
