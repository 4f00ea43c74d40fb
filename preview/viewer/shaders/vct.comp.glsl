// preview.viewer.gpu_brickmap-style batch of cone traces (tests): per ray O (xyz) and
// tan_half (w), D (xyz) and use_plane (w), Ng (xyz); out: rgb.
layout(local_size_x = 64) in;
#include "brickmap.glsl"
#include "vct.glsl"
uniform int count;
layout(std430, binding = 1) readonly buffer Origins { vec4 origins[]; };
layout(std430, binding = 2) readonly buffer Dirs { vec4 dirs[]; };
layout(std430, binding = 3) readonly buffer Normals { vec4 normals[]; };
layout(std430, binding = 4) writeonly buffer Out { vec4 result[]; };

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= uint(count)) return;
    vec4 o = origins[i], d = dirs[i];
    result[i] = vec4(vct_trace(o.xyz, d.xyz, o.w, normals[i].xyz, d.w > 0.5), 1.0);
}
