// Brick outlines: the 12 edges of a unit cube, instanced per brick (grid coords, level).
uniform mat4 view_projection;
uniform vec3 bm_origin;
uniform float bm_size;
uniform vec4 palette[8];
in vec3 in_corner;
in vec4 in_brick;  // bx, by, bz, level
out vec4 v_color;

void main() {
    float edge = bm_size / exp2(in_brick.w);
    vec3 p = bm_origin + (in_brick.xyz + in_corner) * edge;
    v_color = palette[int(in_brick.w) % 8];
    gl_Position = view_projection * vec4(p, 1.0);
}
