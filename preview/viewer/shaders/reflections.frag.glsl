// Reflections: reflectivity times the cone-traced radiance (vct.glsl) along the mirror
// direction, added (blend ONE, ONE) over the beauty pass's own shading of the same
// fragment. The mirror direction is that of bake.render.lobes.reflection_lobe: of the
// shading normal faced towards the eye, mirrored through the geometric surface (the
// triangle's, from screen derivatives) when it points under it.
#include "brickmap.glsl"
#include "vct.glsl"
uniform vec3 eye;
in vec3 v_pos;
in vec3 v_normal;
in vec2 v_lobe;
out vec4 frag;

void main() {
    vec3 wo = normalize(eye - v_pos);
    vec3 ng = normalize(cross(dFdx(v_pos), dFdy(v_pos)));
    if (dot(ng, wo) < 0.0) ng = -ng;
    vec3 n = normalize(v_normal);
    if (dot(n, wo) < 0.0) n = -n;
    vec3 R = reflect(-wo, n);
    if (dot(R, ng) <= 0.0) R = reflect(R, ng);
    R = normalize(R);
    frag = vec4(v_lobe.x * vct_trace(v_pos, R, v_lobe.y, ng, true), 0.0);
}
