// World-space primitives with a colour per vertex (probe rays and hit points).
uniform mat4 view_projection;
uniform float point_size;
in vec3 in_pos;
in vec4 in_color;
out vec4 v_color;

void main() {
    v_color = in_color;
    gl_PointSize = point_size;
    gl_Position = view_projection * vec4(in_pos, 1.0);
}
