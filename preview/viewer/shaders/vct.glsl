// Voxel cone tracing through the brickmap: preview.vct.cone_trace's march, its own copy
// (tested against it on fixed rays). Include after brickmap.glsl. A cone of tan half-angle
// tan_half from O along unit D: start at vct_start finest voxels, read the plain map with
// radius r = t tan_half (at least half a finest voxel), fade the reflector's own plane out
// (coverage * clamp(t D.Ng / (VCT_PLANE_REACH max(r, v)) - 1, 0, 1), when use_plane; the steps
// it zeroes are not read, and a cone it never opens for sees the environment), composite
// front to back with coverage as opacity, step vct_step * max(2 r, v); stop past
// VCT_OPACITY (rgb / alpha: what it met fills the rest), outside the root cube or past its
// diagonal (the rest sees the constant environment vct_env; an environment image is not
// read here).
#define VCT_PLANE_REACH 2.0  // preview.vct.PLANE_REACH
#define VCT_OPACITY 0.99     // preview.vct.OPACITY
#define VCT_MAX_STEPS 4096   // a bound for the loop: more than a finest-voxel march across
uniform float vct_step;
uniform float vct_start;
uniform vec3 vct_env;

vec3 vct_trace(vec3 O, vec3 D, float tan_half, vec3 Ng, bool use_plane) {
    float v = bm_size / float(8 << bm_depth);
    float t_max = sqrt(3.0) * bm_size;
    vec3 lo = bm_origin, hi = bm_origin + vec3(bm_size);
    vec3 rgb = vec3(0.0);
    float alpha = 0.0;
    float t = vct_start * v;
    tan_half = max(tan_half, 0.0);
    float dng = dot(D, Ng);
    // The fade never opens for dng <= VCT_PLANE_REACH tan_half (preview.vct.fade_opens):
    // the environment, with no step at all. Otherwise the steps it zeroes come first (it
    // grows with t) and are stepped over without a read, in a loop of their own: a
    // software rasteriser runs both sides of a branch, so an `if` around the read would
    // not skip it.
    if (use_plane) {
        if (!(dng > VCT_PLANE_REACH * tan_half)) return vct_env;
        for (int i = 0; i < VCT_MAX_STEPS && t <= t_max; ++i) {  // (leaving: no read either)
            float r = t * tan_half;
            if (t * dng / (VCT_PLANE_REACH * max(r, v)) - 1.0 > 0.0) break;
            t += vct_step * max(2.0 * r, v);
        }
    }
    for (int i = 0; i < VCT_MAX_STEPS; ++i) {
        vec3 P = O + t * D;
        if (any(lessThan(P, lo)) || any(greaterThan(P, hi)) || t > t_max) break;
        float r = t * tan_half;
        vec4 s = bm_lookup(P, max(r, 0.5 * v), -1);
        float cov = clamp(s.a, 0.0, 1.0);
        if (use_plane)
            cov *= clamp(t * dng / (VCT_PLANE_REACH * max(r, v)) - 1.0, 0.0, 1.0);
        float w = (1.0 - alpha) * cov;
        rgb += w * s.rgb;
        alpha += w;
        t += vct_step * max(2.0 * r, v);
        if (alpha > VCT_OPACITY) return rgb / alpha;
    }
    return rgb + (1.0 - alpha) * vct_env;
}
