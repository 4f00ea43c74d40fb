// Filter spheres: a unit sphere mesh instanced per hit (centre, radius).
uniform mat4 view_projection;
uniform vec4 color;
in vec3 in_pos;
in vec4 in_sphere;
out vec4 v_color;

void main() {
    v_color = color;
    gl_Position = view_projection * vec4(in_sphere.xyz + in_sphere.w * in_pos, 1.0);
}
