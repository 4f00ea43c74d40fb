// Cache mode while the camera moves: scene triangles (unshared, drawn without an index, so
// vertex k of triangle t is gl_VertexID = 3 t + k) with their display-lattice header
// fetched once a vertex instead of once a fragment (preview/viewer/lattice.py).
#define LAT_SHIFT 12
#define LAT_MASK 4095
uniform mat4 view_projection;
uniform usampler2D lat_header;  // per triangle: (first lattice point, steps n)
in vec3 in_pos;
flat out int v_first;
flat out int v_n;
out vec2 v_bary;  // weights of corners 1 and 2

void main() {
    int t = gl_VertexID / 3, k = gl_VertexID - 3 * t;
    uvec2 h = texelFetch(lat_header, ivec2(t & LAT_MASK, t >> LAT_SHIFT), 0).xy;
    v_first = int(h.x);
    v_n = int(h.y);
    v_bary = vec2(k == 1 ? 1.0 : 0.0, k == 2 ? 1.0 : 0.0);
    gl_Position = view_projection * vec4(in_pos, 1.0);
}
