// Scene triangles in world space (see preview/viewer/mesh.py for the attributes).
// Triangles are unshared and drawn without an index, so vertex k of triangle t is
// gl_VertexID = 3 t + k: v_tri and v_bary (the weights of corners 1 and 2) place a fragment
// in its triangle's display lattice (cache_lattice.frag.glsl).
uniform mat4 view_projection;
in vec3 in_pos;
in vec3 in_normal;
in vec3 in_albedo;
in vec3 in_emission;
in vec2 in_spec;
out vec3 v_pos;
out vec3 v_normal;
out vec3 v_albedo;
out vec3 v_emission;
out vec2 v_spec;
flat out int v_tri;
out vec2 v_bary;

void main() {
    v_pos = in_pos;
    v_normal = in_normal;
    v_albedo = in_albedo;
    v_emission = in_emission;
    v_spec = in_spec;
    v_tri = gl_VertexID / 3;
    int k = gl_VertexID % 3;
    v_bary = vec2(k == 1 ? 1.0 : 0.0, k == 2 ? 1.0 : 0.0);
    gl_Position = view_projection * vec4(in_pos, 1.0);
}
