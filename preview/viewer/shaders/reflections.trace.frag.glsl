// The cone buffer's trace, one texel per fragment of a full-screen triangle
// (preview.viewer.gpu_vct.ReflectionPass): the cone of the reflector fragment that
// reflections.frag.glsl's VCT_GBUFFER wrote at this texel (position and tan half-angle;
// mirror direction and reflectivity; geometric normal and distance to the eye; all 0 where
// no reflector is: those texels' cones never open, vct.glsl, and their term is 0). Out: the
// term, the distance in alpha (> 0 marks a reflector texel).
#include "brickmap.glsl"
#include "vct.glsl"
uniform sampler2D g_pos;
uniform sampler2D g_dir;
uniform sampler2D g_ng;
out vec4 frag;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 a = texelFetch(g_pos, p, 0), b = texelFetch(g_dir, p, 0), c = texelFetch(g_ng, p, 0);
    frag = vec4(b.w * vct_trace(a.xyz, b.xyz, a.w, c.xyz, true), c.w);
}
