// Voxel centres as points: one vertex per stored voxel with weight > 0, packed as
// global_brick << 9 | iz << 6 | iy << 3 | ix (overlays.voxel_entries). The brick's grid
// coordinates and level come from `bricks` (uvec4 per global brick, BM_TABLE_WIDTH a row),
// its sums and weight from the atlas (bm_voxel). Centre = origin + (8 b + i + 0.5) * voxel.
// Colour: 0 radiance (sums / weight), 1 coverage (weight / voxel^2: the surface area in
// the voxel in units of its face, clamped to 1, on a blue-to-yellow ramp), 2 level.
// The colour is encoded here for a display frame (a point has one colour).
#include "brickmap.glsl"
#include "encode.glsl"
#include "slab.glsl"
uniform mat4 view_projection;
uniform usampler2D bricks;
uniform int color_by;
uniform float point_size;
uniform vec4 palette[8];
in uint in_voxel;
out vec4 v_color;

void main() {
    int b = int(in_voxel >> 9u);
    int ix = int(in_voxel & 7u), iy = int((in_voxel >> 3u) & 7u), iz = int((in_voxel >> 6u) & 7u);
    uvec4 br = texelFetch(bricks, ivec2(b & (BM_TABLE_WIDTH - 1), b >> BM_TABLE_SHIFT), 0);
    int lvl = int(br.w);
    float voxel = bm_size / float(8 << lvl);
    vec3 c = bm_origin + (vec3(br.xyz * 8u + uvec3(ix, iy, iz)) + 0.5) * voxel;
    vec4 v = bm_voxel(b, ix, iy, iz);
    if (color_by == 0) {
        v_color = vec4(v.rgb / v.w, 1.0);
    } else if (color_by == 1) {
        float t = clamp(v.w / (voxel * voxel), 0.0, 1.0);
        v_color = vec4(mix(vec3(0.05, 0.1, 0.6), vec3(1.0, 0.9, 0.1), t), 1.0);
    } else {
        v_color = palette[lvl % 8];
    }
    v_color = FRAME_OUT(v_color);
    slab_clip(c);
    gl_PointSize = point_size;
    gl_Position = view_projection * vec4(c, 1.0);
}
