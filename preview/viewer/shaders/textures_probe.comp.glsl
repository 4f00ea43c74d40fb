// The beauty pass's material at arbitrary points (the GPU side of the GLSL-vs-Python tests
// of textures.glsl and detail.glsl): albedo and bumped normal, one material (its block);
// and the cell hashes of floor(P), floor(uv) with the texture's first stream as seed, and
// to_unit of the 3D one on channels 0..3 (the integer part, compared exactly).
layout(local_size_x = 64) in;
#include "noise.glsl"
#include "material.glsl"
#include "textures.glsl"
#include "detail.glsl"
layout(std430, binding = 1) readonly buffer UVs { vec4 uvs[]; };      // xy
layout(std430, binding = 2) readonly buffer Points { vec4 points[]; };  // xyz, world
layout(std430, binding = 3) readonly buffer Normals { vec4 normals[]; };  // xyz, unit
layout(std430, binding = 4) writeonly buffer Result { vec4 result[]; };  // albedo[count], normal[count]
layout(std430, binding = 5) writeonly buffer Hashes { uvec4 hashes[]; };  // 3D, 2D
layout(std430, binding = 6) writeonly buffer Units { vec4 units[]; };
uniform int count;

void main() {
    int i = int(gl_GlobalInvocationID.x);
    if (i >= count) return;
    result[i] = vec4(material_albedo(uvs[i].xy, points[i].xyz, vec3(-1.0)), 0.0);
    result[count + i] = vec4(perturb_normal(points[i].xyz, normalize(normals[i].xyz)), 0.0);
    uvec2 h3 = hash_cell3(ivec3(floor(points[i].xyz)), mat_stream(0));
    hashes[i] = uvec4(h3, hash_cell2(ivec2(floor(uvs[i].xy)), mat_stream(0)));
    units[i] = vec4(to_unit(h3), to_unit(h3, NOISE_CHANNEL_1), to_unit(h3, NOISE_CHANNEL_2),
                    to_unit(h3, NOISE_CHANNEL_3));
}
