// The GLSL copy of bake/scene/noise.py (splitmix64 cell hashes, gradient noise, fBm, Worley),
// held to it by tests/test_viewer_textures.py. Its constants (NOISE_* defines: shifts,
// multipliers, primes, channel mixes) and the NoiseTables block (the gradient tables) come
// from the Python module through preview/viewer/noise_gl.py, never typed here.
//
// 64-bit words are uvec2 (x: low 32 bits, y: high): GL 4.3 core has no 64-bit integers, and
// GL_ARB_gpu_shader_int64, though llvmpipe has it, is an extension not every driver offers.
// The hashes must equal numpy's uint64 ones bit for bit, and uvec2 arithmetic does that
// anywhere.
layout(std140) uniform NoiseTables {
    vec4 noise_g3[256];  // xyz: noise.GRADIENTS_3D
    vec4 noise_g2[256];  // xy: noise.GRADIENTS_2D
};

uvec2 u64_shr(uvec2 a, uint s) {  // a >> s, 0 <= s < 64
    if (s == 0u) return a;
    if (s >= 32u) return uvec2(a.y >> (s - 32u), 0u);
    return uvec2((a.x >> s) | (a.y << (32u - s)), a.y >> s);
}

uvec2 u64_mul(uvec2 a, uvec2 b) {  // a * b mod 2^64
    uint hi, lo;
    umulExtended(a.x, b.x, hi, lo);
    return uvec2(lo, hi + a.x * b.y + a.y * b.x);
}

uvec2 u64_of(int c) {  // an int lattice coordinate, sign-extended (numpy's int64 -> uint64 view)
    return uvec2(uint(c), c < 0 ? 0xFFFFFFFFu : 0u);
}

uvec2 splitmix64(uvec2 h) {
    h = u64_mul(h ^ u64_shr(h, NOISE_S0), NOISE_M0);
    h = u64_mul(h ^ u64_shr(h, NOISE_S1), NOISE_M1);
    return h ^ u64_shr(h, NOISE_S2);
}

// hash_cells of one cell; `s` is the mixed seed (splitmix64 of the seed, from Python).
uvec2 hash_cell2(ivec2 c, uvec2 s) {
    return splitmix64(s ^ u64_mul(u64_of(c.x), NOISE_P0) ^ u64_mul(u64_of(c.y), NOISE_P1));
}

uvec2 hash_cell3(ivec3 c, uvec2 s) {
    return splitmix64(s ^ u64_mul(u64_of(c.x), NOISE_P0) ^ u64_mul(u64_of(c.y), NOISE_P1)
                      ^ u64_mul(u64_of(c.z), NOISE_P2));
}

// to_unit: numpy keeps 53 bits (h >> 11) in a double; a float keeps 24, so the top 24 bits,
// truncated: within 2^-24 of numpy's value and, like it, in [0, 1).
float to_unit(uvec2 h) {
    return float(h.y >> 8u) * (1.0 / 16777216.0);
}

// to_unit(h, channel): `mix` is splitmix64 of the channel (NOISE_CHANNEL_k).
float to_unit(uvec2 h, uvec2 mix) {
    return to_unit(splitmix64(h ^ mix));
}

// Gradient noise, value and gradient (d value / d p), in [-1, 1] like noise2 / noise3_grad.
vec3 gnoise2(vec2 p, uvec2 s) {
    vec2 b = floor(p);
    ivec2 c = ivec2(b);
    vec2 f = p - b;
    vec2 u = f * f * f * (f * (f * 6.0 - 15.0) + 10.0);
    vec2 du = 30.0 * f * f * (f * (f - 2.0) + 1.0);
    float v = 0.0;
    vec2 g = vec2(0.0);
    for (int corner = 0; corner < 4; ++corner) {
        ivec2 o = ivec2(corner & 1, (corner >> 1) & 1);
        vec2 gr = noise_g2[hash_cell2(c + o, s).x & 255u].xy;
        vec2 d = f - vec2(o);
        float n = dot(gr, d);
        vec2 wa = vec2(o.x == 1 ? u.x : 1.0 - u.x, o.y == 1 ? u.y : 1.0 - u.y);
        vec2 dwa = vec2(o.x == 1 ? du.x : -du.x, o.y == 1 ? du.y : -du.y);
        float w = wa.x * wa.y;
        v += w * n;
        g += w * gr + n * vec2(dwa.x * wa.y, wa.x * dwa.y);
    }
    return vec3(v, g) * (2.0 / sqrt(2.0));
}

vec4 gnoise3(vec3 p, uvec2 s) {
    vec3 b = floor(p);
    ivec3 c = ivec3(b);
    vec3 f = p - b;
    vec3 u = f * f * f * (f * (f * 6.0 - 15.0) + 10.0);
    vec3 du = 30.0 * f * f * (f * (f - 2.0) + 1.0);
    float v = 0.0;
    vec3 g = vec3(0.0);
    for (int corner = 0; corner < 8; ++corner) {
        ivec3 o = ivec3(corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
        vec3 gr = noise_g3[hash_cell3(c + o, s).x & 255u].xyz;
        vec3 d = f - vec3(o);
        float n = dot(gr, d);
        vec3 wa = vec3(o.x == 1 ? u.x : 1.0 - u.x, o.y == 1 ? u.y : 1.0 - u.y,
                       o.z == 1 ? u.z : 1.0 - u.z);
        vec3 dwa = vec3(o.x == 1 ? du.x : -du.x, o.y == 1 ? du.y : -du.y,
                        o.z == 1 ? du.z : -du.z);
        float w = wa.x * wa.y * wa.z;
        v += w * n;
        g += w * gr + n * vec3(dwa.x * wa.y * wa.z, wa.x * dwa.y * wa.z, wa.x * wa.y * dwa.z);
    }
    return vec4(v, g) * (2.0 / sqrt(3.0));
}

// fBm (lacunarity 2, gain 0.5: the textures' and the dents' use) over `octaves` <= 4
// octaves, octave o with the mixed seed seeds[o] (sub_seed(seed, o), mixed, from Python).
float fbm2(vec2 p, int octaves, uvec2 seeds[NOISE_MAX_OCTAVES]) {
    float acc = 0.0, amp = 1.0, freq = 1.0, total = 0.0;
    for (int o = 0; o < octaves; ++o) {
        acc += amp * gnoise2(p * freq, seeds[o]).x;
        total += amp;
        amp *= 0.5;
        freq *= 2.0;
    }
    return acc / total;
}

vec4 fbm3_grad(vec3 p, int octaves, uvec2 seeds[NOISE_MAX_OCTAVES]) {  // value, gradient
    vec4 acc = vec4(0.0);
    float amp = 1.0, freq = 1.0, total = 0.0;
    for (int o = 0; o < octaves; ++o) {
        vec4 n = gnoise3(p * freq, seeds[o]);
        acc += vec4(amp * n.x, (amp * freq) * n.yzw);
        total += amp;
        amp *= 0.5;
        freq *= 2.0;
    }
    return acc / total;
}

vec3 stretch(vec3 p, vec3 axis, float factor) {  // noise.stretch
    return p + ((1.0 / factor) - 1.0) * dot(p, axis) * axis;
}

// worley3: (F1, F2, the nearest feature's cell random); jitter 1 (the textures' use).
vec3 worley3(vec3 p, uvec2 s) {
    vec3 b = floor(p);
    ivec3 c = ivec3(b);
    vec3 f = p - b;
    float best = 1e30, second = 1e30;
    uvec2 best_h = uvec2(0u);
    for (int k = 0; k < 27; ++k) {  // offsets in numpy's meshgrid 'ij' order
        ivec3 o = ivec3(k / 9, (k / 3) % 3, k % 3) - 1;
        uvec2 h = hash_cell3(c + o, s);
        float dist2 = 0.0;
        for (int a = 0; a < 3; ++a) {
            float jit = float(u64_shr(h, uint(21 * a)).x & 0x1FFFFFu) * (1.0 / 2097152.0);
            float delta = (float(o[a]) + 0.5) + (jit - 0.5) - f[a];
            dist2 += delta * delta;
        }
        if (dist2 < best) {
            second = best;
            best = dist2;
            best_h = h;
        } else if (dist2 < second) {
            second = dist2;
        }
    }
    return vec3(sqrt(best), sqrt(second), to_unit(best_h, NOISE_CHANNEL_1));
}
