// The slice: a slab along one world axis (slab_axis 0|1|2, -1 = none) between
// slab_range.x and slab_range.y (world units). Voxel points outside it are clipped away in
// their vertex shader; outline fragments outside it are discarded.
uniform int slab_axis;
uniform vec2 slab_range;

bool slab_contains(float x) {
    return slab_axis < 0 || (x >= slab_range.x && x <= slab_range.y);
}

float slab_coord(vec3 p) {
    return slab_axis < 0 ? 0.0 : p[slab_axis];
}

// Outside the clip volume: the primitive is dropped before rasterization.
const vec4 SLAB_CULLED = vec4(2.0, 2.0, 2.0, 1.0);
