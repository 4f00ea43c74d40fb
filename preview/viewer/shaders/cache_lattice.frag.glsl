// Cache mode while the camera moves: the brickmap read stored at the vertices of the
// triangle's display lattice (preview/viewer/lattice.py), interpolated linearly in the
// lattice cell holding the fragment. rgb = radiance, alpha = coverage, as cache.frag.glsl.
// Texel k of the LAT_WIDTH = 2^LAT_SHIFT wide texture is (k & LAT_MASK, k >> LAT_SHIFT):
// shifts, because llvmpipe runs integer division one lane at a time.
#define LAT_SHIFT 12
#define LAT_MASK 4095
#include "encode.glsl"
uniform sampler2D lat_values;  // per lattice point: (rgb, coverage)
flat in int v_first;
flat in int v_n;
in vec2 v_bary;
out vec4 frag;

vec4 lat_value(int i, int j) {
    int k = v_first + j * (v_n + 1) - ((j * (j - 1)) >> 1) + i;  // row j: n + 1 - j points
    return texelFetch(lat_values, ivec2(k & LAT_MASK, k >> LAT_SHIFT), 0);
}

void main() {
    int n = v_n;
    vec2 x = clamp(v_bary, 0.0, 1.0) * float(n);
    int i = min(int(x.x), n - 1);
    int j = min(int(x.y), n - 1 - i);
    vec2 f = x - vec2(i, j);
    // The cell's two triangles share corners (i+1, j) and (i, j+1); the third is (i, j) or,
    // in the upper triangle, (i+1, j+1). Selected without a branch: llvmpipe would run both.
    bool up = f.x + f.y > 1.0 && i + j < n - 1;
    int u = up ? 1 : 0;
    vec4 v = (up ? f.x + f.y - 1.0 : 1.0 - f.x - f.y) * lat_value(i + u, j + u)
           + (up ? 1.0 - f.y : f.x) * lat_value(i + 1, j)
           + (up ? 1.0 - f.x : f.y) * lat_value(i, j + 1);
    frag = FRAME_OUT(v);
}
