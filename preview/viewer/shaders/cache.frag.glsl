// Cache: every surface coloured by the brickmap read at its own position. rgb = radiance,
// alpha = coverage (the present pass can show it as the 'coverage' channel).
#include "encode.glsl"
#include "brickmap.glsl"
uniform float radius;  // filter radius (world units); used when level < 0
uniform int level;     // fixed level, or -1
in vec3 v_pos;
in vec3 v_normal;
in vec3 v_albedo;
in vec3 v_emission;
in vec2 v_spec;
out vec4 frag;

void main() {
    // A radius read uses the normal bins where the map has them, as reflection reads do.
    frag = FRAME_OUT(level >= 0 ? bm_lookup(v_pos, radius, level)
                                : bm_lookup_normal(v_pos, v_normal, radius));
}
