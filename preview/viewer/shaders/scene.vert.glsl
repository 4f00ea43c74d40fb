// Scene triangles in world space (see preview/viewer/mesh.py for the attributes).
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

void main() {
    v_pos = in_pos;
    v_normal = in_normal;
    v_albedo = in_albedo;
    v_emission = in_emission;
    v_spec = in_spec;
    gl_Position = view_projection * vec4(in_pos, 1.0);
}
