// Depth pre-pass: the cache read then runs once per pixel, not once per layer.
in vec3 v_pos;
void main() {
}
