// The GLSL copy of bake/scene/textures.py's procedural kinds, per fragment (held to it by
// tests/test_viewer_textures.py; the formulas' shaping numbers are the Python ones, copied
// with the formulas; parameters, seeds and noise constants come from Python). Include after
// material.glsl. uv in the mesh's UV units, P world space (as bake.render.shade passes it).

float sstep(float e0, float e1, float x) {  // textures._smoothstep (GLSL's is undefined at e0 = e1)
    float t = clamp((x - e0) / (e1 - e0), 0.0, 1.0);
    return t * t * (3.0 - 2.0 * t);
}

vec3 tex_checker(vec2 uv) {
    ivec2 c = ivec2(floor(uv * TEX_CHECKER_SCALE));
    return ((c.x + c.y) & 1) == 1 ? TEX_CHECKER_COLOR_B : TEX_CHECKER_COLOR_A;
}

vec3 tex_tiles(vec2 uv) {
    float ts = TEX_TILES_TILE_SIZE;
    vec2 q = uv / ts;
    vec2 cell = floor(q);
    vec2 f = q - cell;
    vec2 m = min(f, 1.0 - f);
    float edge = min(m.x, m.y) * ts;
    float half_ = 0.5 * TEX_TILES_GROUT_WIDTH;
    uvec2 h = hash_cell2(ivec2(cell), mat_stream(0));
    vec4 r = vec4(to_unit(h), to_unit(h, NOISE_CHANNEL_1), to_unit(h, NOISE_CHANNEL_2),
                  to_unit(h, NOISE_CHANNEL_3)) * 2.0 - 1.0;
    float cv = TEX_TILES_COLOR_VARIATION;
    vec3 tint = (1.0 + cv * r.x) * (1.0 + 0.35 * cv * r.yzw);
    float speck = fbm2(q * 40.0, 3, mat_octaves(4));
    float cloud = fbm2(q * 4.0, 3, mat_octaves(8));
    vec3 tile = TEX_TILES_COLOR * tint * (1.0 + 0.45 * speck + 0.25 * cloud);
    tile *= 0.75 + 0.25 * sstep(half_, half_ + 0.06 * ts, edge);
    float grit = fbm2(uv / max(half_, 1e-9), 2, mat_octaves(12));
    vec3 grout = TEX_TILES_GROUT_COLOR * (1.0 + 0.4 * grit);
    return max(mix(grout, tile, sstep(half_ * 0.85, half_ * 1.15, edge)), 0.0);
}

vec3 tex_wood(vec3 P) {
    vec3 a = TEX_WOOD_AXIS / max(length(TEX_WOOD_AXIS), 1e-30);
    float rs = TEX_WOOD_RING_SCALE;
    float r = length(P - dot(P, a) * a);
    float warp = fbm3_grad(stretch(P / (rs * 12.0), a, 4.0), 3, mat_octaves(0)).x;
    float ring = mod(r / rs + 1.5 * warp, 1.0);
    float late = sstep(0.55, 0.95, ring) * (1.0 - sstep(0.95, 1.0, ring));
    float grain = fbm3_grad(stretch(P / (rs * 0.08), a, 20.0), 3, mat_octaves(4)).x;
    return max(mix(TEX_WOOD_COLOR_A, TEX_WOOD_COLOR_B, late) * (1.0 + 0.5 * grain), 0.0);
}

vec3 tex_spots(vec3 P) {
    vec3 q = P / TEX_SPOTS_SCALE;
    float mottle = fbm3_grad(q * 0.4, 4, mat_octaves(0)).x;
    float fine = fbm3_grad(q * 8.0, 2, mat_octaves(4)).x;
    vec3 w = worley3(q, mat_stream(8));
    float eye = (w.z < TEX_SPOTS_DENSITY ? 1.0 : 0.0) * (1.0 - sstep(0.08, 0.22, w.x));
    float dots = sstep(0.4, 0.55, gnoise3(q * 5.0, mat_stream(12)).x);
    vec3 base = TEX_SPOTS_COLOR * (1.0 + 1.0 * mottle + 0.8 * fine - 0.35 * dots);
    return max(mix(base, TEX_SPOTS_SPOT_COLOR, eye), 0.0);
}

// The albedo at a fragment: the texture times diffuse, or the vertex's (a plain colour, a
// groom's ramp: bake.render.shade.material_arrays at the corners, exact for constants).
vec3 material_albedo(vec2 uv, vec3 P, vec3 vertex_albedo) {
    int kind = mat_kind.x;
    vec3 c;
    if (kind == TEX_CONSTANT) c = TEX_CONSTANT_COLOR;
    else if (kind == TEX_CHECKER) c = tex_checker(uv);
    else if (kind == TEX_TILES) c = tex_tiles(uv);
    else if (kind == TEX_WOOD) c = tex_wood(P);
    else if (kind == TEX_SPOTS) c = tex_spots(P);
    else if (kind == TEX_IMAGE) c = texture(mat_image, uv * TEX_IMAGE_SCALE).rgb;
    else return vertex_albedo;
    return c * mat_surface.x;
}
