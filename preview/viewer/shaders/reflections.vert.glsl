// Reflector triangles for the reflections mode: position, shading normal and the lobe
// (reflectivity, tan of the cone's half-angle: preview.vct.lobe_tan_half) per vertex.
uniform mat4 view_projection;
in vec3 in_pos;
in vec3 in_normal;
in vec2 in_lobe;
out vec3 v_pos;
out vec3 v_normal;
out vec2 v_lobe;

void main() {
    v_pos = in_pos;
    v_normal = in_normal;
    v_lobe = in_lobe;
    gl_Position = view_projection * vec4(in_pos, 1.0);
}
