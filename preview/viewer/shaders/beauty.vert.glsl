// The beauty pass's triangles: scene_vertices' rows (position, corner albedo, emission,
// specular) and surface_vertices' beside them (uv, vertex and face normals), in world space
// (preview/viewer/mesh.py).
uniform mat4 view_projection;
in vec3 in_pos;
in vec3 in_albedo;
in vec3 in_emission;
in vec2 in_spec;
in vec2 in_uv;
in vec3 in_vnormal;
in vec3 in_face_normal;
out vec3 v_pos;
out vec3 v_albedo;
out vec3 v_emission;
out vec2 v_spec;
out vec2 v_uv;
out vec3 v_vnormal;
flat out vec3 v_face_normal;

void main() {
    v_pos = in_pos;
    v_albedo = in_albedo;
    v_emission = in_emission;
    v_spec = in_spec;
    v_uv = in_uv;
    v_vnormal = in_vnormal;
    v_face_normal = in_face_normal;
    gl_Position = view_projection * vec4(in_pos, 1.0);
}
