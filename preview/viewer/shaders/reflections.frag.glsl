// Reflections: reflectivity times the cone-traced radiance (vct.glsl) along the mirror
// direction, added (blend ONE, ONE) over the beauty pass's own shading of the same
// fragment. The mirror direction is that of bake.render.lobes.reflection_lobe: of the
// shading normal faced towards the eye, mirrored through the geometric surface (the
// triangle's, from screen derivatives) when it points under it.
//
// Compiled three ways (preview.viewer.gpu_vct.ReflectionPass):
// - plain: one cone per fragment, the term into rgb (alpha 0: the frame's coverage kept);
// - VCT_BUFFER: the same cone into a buffer of 1/vct_scale the frame's size, with the
//   fragment's distance to the eye in alpha (> 0 marks a reflector texel);
// - VCT_UPSAMPLE: each frame fragment takes the buffer's four nearest texels, weighted
//   bilinearly and by how close their distance is to its own (a joint bilateral upsample,
//   so the term does not bleed across silhouettes); with no texel of its own surface near
//   (a reflector thinner than a buffer texel) it traces its own cone with VCT_FALLBACK
//   (the still frame), else takes the bilinear mean of the reflector texels among the four
//   whatever their distance (the moving frame: the trace, compiled in, costs llvmpipe a
//   share of it even where no fragment of a vector takes it), 0 with none.
#include "brickmap.glsl"
#include "vct.glsl"
uniform vec3 eye;
in vec3 v_pos;
in vec3 v_normal;
in vec2 v_lobe;
out vec4 frag;
#ifdef VCT_UPSAMPLE
uniform sampler2D vct_buffer;
uniform int vct_scale;
uniform vec2 vct_origin;  // the viewport's corner in the frame (side-by-side's panel)
// texels whose distance differs by more than this fraction of the fragment's weigh nothing
#define VCT_DEPTH_TOLERANCE 0.02
#endif

void main() {
    // (the geometric normal first, in uniform control flow: screen derivatives need it)
    vec3 wo = normalize(eye - v_pos);
    vec3 ng = normalize(cross(dFdx(v_pos), dFdy(v_pos)));
    if (dot(ng, wo) < 0.0) ng = -ng;
    vec3 n = normalize(v_normal);
    if (dot(n, wo) < 0.0) n = -n;
    vec3 R = reflect(-wo, n);
    if (dot(R, ng) <= 0.0) R = reflect(R, ng);
    R = normalize(R);
    float dist = length(eye - v_pos);
#if defined(VCT_BUFFER)
    frag = vec4(v_lobe.x * vct_trace(v_pos, R, v_lobe.y, ng, true), dist);
#elif defined(VCT_UPSAMPLE)
    vec2 u = (gl_FragCoord.xy - vct_origin) / float(vct_scale) - 0.5;
    ivec2 i0 = ivec2(floor(u));
    vec2 f = u - vec2(i0);
    ivec2 hi = textureSize(vct_buffer, 0) - 1;
    vec3 sum = vec3(0.0), any_sum = vec3(0.0);
    float wsum = 0.0, any_wsum = 0.0;
    for (int k = 0; k < 4; ++k) {
        ivec2 o = ivec2(k & 1, k >> 1);
        vec4 s = texelFetch(vct_buffer, clamp(i0 + o, ivec2(0), hi), 0);
        float bil = s.a > 0.0 ? (o.x == 1 ? f.x : 1.0 - f.x) * (o.y == 1 ? f.y : 1.0 - f.y)
                                  + 1e-3 : 0.0;
        float near = 1.0 - abs(s.a - dist) / (VCT_DEPTH_TOLERANCE * dist);
        float w = bil * max(near, 0.0);
        sum += w * s.rgb;
        wsum += w;
        any_sum += bil * s.rgb;
        any_wsum += bil;
    }
    if (wsum > 0.0)
        frag = vec4(sum / wsum, 0.0);
    else
#ifdef VCT_FALLBACK
        frag = vec4(v_lobe.x * vct_trace(v_pos, R, v_lobe.y, ng, true), 0.0);
#else
        frag = vec4(any_wsum > 0.0 ? any_sum / any_wsum : vec3(0.0), 0.0);
#endif
#else
    frag = vec4(v_lobe.x * vct_trace(v_pos, R, v_lobe.y, ng, true), 0.0);
#endif
}
