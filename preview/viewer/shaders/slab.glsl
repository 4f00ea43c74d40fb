// The slice: a slab along one world axis (slab_axis 0|1|2, -1 = none) between
// slab_range.x and slab_range.y (world units). Outlines and voxel points are clipped to it by
// two user clip planes (the renderer enables GL_CLIP_DISTANCE0 and 1): a line is cut exactly
// at the slab's faces and a point outside it is dropped, with no per-fragment test.
uniform int slab_axis;
uniform vec2 slab_range;
out float gl_ClipDistance[2];

void slab_clip(vec3 p) {
    gl_ClipDistance[0] = slab_axis < 0 ? 1.0 : p[slab_axis] - slab_range.x;
    gl_ClipDistance[1] = slab_axis < 0 ? 1.0 : slab_range.y - p[slab_axis];
}
