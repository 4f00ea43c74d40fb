// Brickmap reads at arbitrary points (the GPU side of the CPU-vs-GLSL test and of tools).
layout(local_size_x = 64) in;
#include "brickmap.glsl"
layout(std430, binding = 1) readonly buffer Points { vec4 points[]; };  // xyz, r
layout(std430, binding = 2) writeonly buffer Result { vec4 result[]; };  // rgb, coverage
layout(std430, binding = 3) readonly buffer Normals { vec4 normals[]; };  // xyz (use_normals)
uniform int count;
uniform int fixed_level;
uniform int use_normals;

void main() {
    int i = int(gl_GlobalInvocationID.x);
    if (i >= count) return;
    vec4 p = points[i];
    result[i] = use_normals != 0 ? bm_lookup_normal(p.xyz, normals[i].xyz, p.w)
                                 : bm_lookup(p.xyz, p.w, fixed_level);
}
