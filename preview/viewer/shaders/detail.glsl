// The GLSL copy of bake/scene/detail.py's bump: dents (the analytic gradient of the fBm
// height field the dicer displaces by) and scratches (V-grooves along a direction) tilt the
// shading normal, clamped to DETAIL_MAX_SLOPE. The DETAIL_* constants are detail.py's own;
// the two scratch layers' (frequency, amplitude) are copied with the formula. Include after
// material.glsl; tests/test_viewer_textures.py holds it to perturb_normal.

vec3 dent_gradient(vec3 P) {
    float amplitude = mat_detail[0].x, scale = mat_detail[0].y;
    return fbm3_grad(P / scale, DETAIL_DENT_OCTAVES, mat_octaves(16)).yzw * (amplitude / scale);
}

vec3 tangent_direction(vec3 N, vec3 direction) {
    vec3 d = direction / max(length(direction), 1e-30);
    vec3 t = d - dot(N, d) * N;
    if (length(t) < 1e-6) {  // parallel: the world axis least aligned with N (numpy's argmin)
        vec3 a = abs(N);
        vec3 axis = a.x <= a.y && a.x <= a.z ? vec3(1, 0, 0)
                  : a.y <= a.z ? vec3(0, 1, 0) : vec3(0, 0, 1);
        t = cross(N, axis);
    }
    return normalize(t);
}

vec3 scratch_gradient(vec3 P, vec3 N) {
    float depth = mat_detail[1].x, density = mat_detail[1].y;
    vec3 t = tangent_direction(N, mat_detail[2].xyz);
    vec3 grad = vec3(0.0);
    for (int layer = 0; layer < 2; ++layer) {
        float freq = layer == 0 ? 1.0 : 2.7, amp = layer == 0 ? 1.0 : 0.5;
        vec3 q = stretch(P * (density * freq), t, DETAIL_SCRATCH_STRETCH);
        vec4 n = gnoise3(q, mat_stream(20 + 4 * layer));
        float s = max(1.0 - abs(n.x) / DETAIL_SCRATCH_WIDTH, 0.0);
        float dh_dn = 2.0 * s * sign(n.x) / DETAIL_SCRATCH_WIDTH;
        grad += (amp * dh_dn) * stretch(n.yzw, t, DETAIL_SCRATCH_STRETCH);
    }
    return grad * (depth * DETAIL_SCRATCH_GAIN);
}

// perturb_normal: N' = normalize(N - the tangential gradient), N unit and outward.
vec3 perturb_normal(vec3 P, vec3 N) {
    if (mat_kind.y == 0 && mat_kind.z == 0) return N;
    vec3 g = vec3(0.0);
    if (mat_kind.y != 0) g += dent_gradient(P);
    if (mat_kind.z != 0) g += scratch_gradient(P, N);
    g -= dot(g, N) * N;
    float slope = length(g);
    g *= min(1.0, DETAIL_MAX_SLOPE / max(slope, 1e-30));
    if (any(isnan(g)) || any(isinf(g))) g = vec3(0.0);
    return normalize(N - g);
}
