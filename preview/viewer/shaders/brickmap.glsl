// The brickmap read, mirroring bake.cache.kernels (_axis, _read_level, lookup_kernel):
// continuous level from voxel_size(L) = r, two levels blended by frac(L), trilinear taps
// across brick borders (one hash probe per distinct brick), sums divided by weights at
// read time, and an empty level deferring to its parent. The hash tables are the CPU's
// own (BrickLevel.table_keys / table_index, Fibonacci hashing, linear probing), so GPU
// and CPU find the same brick for the same key. 64-bit keys are split into two uints.
//
// The table is a usampler2D of uvec4(key_lo, key_hi, brick, 0), BM_TABLE_WIDTH slots a
// row (a texture, not an SSBO: llvmpipe's SSBO loads in fragment shaders are ~20x slower);
// the atlas (RGBA: C=3 sums, weight) is a sampler3D of bricks laid out
// bm_atlas_bricks.x * .y * .z, 8^3 texels each. bm_max_probe bounds the linear probing
// (the longest probe sequence in any table, measured when uploading).
//
// A map with normal bins (bake.cache.normal_bins) is uploaded as 7 maps over the same root cube
// and depth, the plain map first, then bins +X, -X, +Y, -Y, +Z, -Z, all in the one atlas and
// table; map m's level l is table entry m * (bm_depth + 1) + l. Programs for such a map are
// compiled with BM_BINS defined (GpuBrickmap.defines): bm_lookup_normal then reads the bins
// by a surface normal as bake.cache.brickmap._lookup_bins does (compiled out otherwise: six
// inlined reads made every plain-map frame ~30% slower on llvmpipe).

#define BM_MAX_LEVELS 22
#define BM_MAX_MAPS 7
#ifdef BM_BINS
#define BM_MAX_TABLES 154  // BM_MAX_LEVELS * BM_MAX_MAPS
#else
#define BM_MAX_TABLES BM_MAX_LEVELS  // (keeps plain-map programs within small uniform limits)
#endif
#define BM_TABLE_WIDTH 4096
#define BM_TABLE_SHIFT 12  // log2(BM_TABLE_WIDTH): shifts, not division (per lane on llvmpipe)

uniform usampler2D bm_table;
uniform int bm_max_probe;
uniform sampler3D bm_atlas;
uniform ivec3 bm_atlas_bricks;
uniform vec3 bm_origin;
uniform float bm_size;
uniform int bm_depth;
uniform int bm_toff[BM_MAX_TABLES];
uniform int bm_tbits[BM_MAX_TABLES];

const uint BM_GOLDEN_LO = 0x7F4A7C15u;  // 0x9E3779B97F4A7C15
const uint BM_GOLDEN_HI = 0x9E3779B9u;

int bm_find(int table, int bx, int by, int bz) {
    uint x = uint(bx), y = uint(by), z = uint(bz);
    uint lo = x | (y << 21);             // key = bx | by << 21 | bz << 42
    uint hi = (y >> 11) | (z << 10);
    uint msb, lsb;
    umulExtended(lo, BM_GOLDEN_LO, msb, lsb);
    uint top = msb + lo * BM_GOLDEN_HI + hi * BM_GOLDEN_LO;  // bits 32..63 of key * golden
    int bits = bm_tbits[table];
    uint mask = (1u << uint(bits)) - 1u;
    uint s = top >> uint(32 - bits);
    int off = bm_toff[table];
    for (int probe = 0; probe <= bm_max_probe; ++probe) {
        int i = off + int(s);
        uvec4 e = texelFetch(bm_table, ivec2(i & (BM_TABLE_WIDTH - 1), i >> BM_TABLE_SHIFT), 0);
        if (e.x == lo && e.y == hi) return int(e.z);
        if (e.x == 0xFFFFFFFFu && e.y == 0xFFFFFFFFu) return -1;
        s = (s + 1u) & mask;
    }
    return -1;
}

void bm_axis(float p, float o, float scale, int n, out int i0, out int i1, out float f) {
    float u = (p - o) * scale - 0.5;
    float fl = floor(u);
    f = u - fl;
    i0 = int(fl);
    i1 = i0 + 1;
    i0 = clamp(i0, 0, n - 1);
    i1 = clamp(i1, 0, n - 1);
}

vec4 bm_voxel(int b, int ix, int iy, int iz) {
    int ax = bm_atlas_bricks.x, ay = bm_atlas_bricks.y;  // powers of two (atlas_shape)
    int sx = findLSB(ax), sy = findLSB(ay);
    ivec3 base = ivec3(b & (ax - 1), (b >> sx) & (ay - 1), b >> (sx + sy)) * 8;
    return texelFetch(bm_atlas, base + ivec3(ix & 7, iy & 7, iz & 7), 0);
}

// One level of map `map`: rgb = sum t S, returns (sum t W, coverage) in wsum_cov.
vec3 bm_read_level(vec3 P, int map, int lvl, out vec2 wsum_cov) {
    int table = map * (bm_depth + 1) + lvl;
    int n = 8 << lvl;
    float scale = float(n) / bm_size;
    int x0, x1, y0, y1, z0, z1;
    float fx, fy, fz;
    bm_axis(P.x, bm_origin.x, scale, n, x0, x1, fx);
    bm_axis(P.y, bm_origin.y, scale, n, y0, y1, fy);
    bm_axis(P.z, bm_origin.z, scale, n, z0, z1, fz);
    int bx = x0 >> 3, by = y0 >> 3, bz = z0 >> 3;
    int dx = (x1 >> 3) - bx, dy = (y1 >> 3) - by, dz = (z1 >> 3) - bz;
    int bk[8];
    for (int sz = 0; sz <= dz; ++sz)
        for (int sy = 0; sy <= dy; ++sy)
            for (int sx = 0; sx <= dx; ++sx)
                bk[sz * 4 + sy * 2 + sx] = bm_find(table, bx + sx, by + sy, bz + sz);
    vec3 acc = vec3(0.0);
    float wsum = 0.0, cov = 0.0;
    for (int cz = 0; cz < 2; ++cz) {
        int iz = cz == 0 ? z0 : z1;
        float tz = cz == 0 ? 1.0 - fz : fz;
        for (int cy = 0; cy < 2; ++cy) {
            int iy = cy == 0 ? y0 : y1;
            float ty = cy == 0 ? 1.0 - fy : fy;
            for (int cx = 0; cx < 2; ++cx) {
                int ix = cx == 0 ? x0 : x1;
                float tx = cx == 0 ? 1.0 - fx : fx;
                int b = bk[(cz & dz) * 4 + (cy & dy) * 2 + (cx & dx)];
                float t = tz * ty * tx;
                if (b < 0 || t == 0.0) continue;
                vec4 v = bm_voxel(b, ix, iy, iz);
                if (v.w > 0.0) {
                    cov += t;
                    wsum += t * v.w;
                    acc += t * v.rgb;
                }
            }
        }
    }
    wsum_cov = vec2(wsum, cov);
    return acc;
}

// Filtered read of one map: (rgb, coverage). fixed_level >= 0 reads only that level.
vec4 bm_lookup_map(int map, vec3 P, float r, int fixed_level) {
    vec3 hi = bm_origin + vec3(bm_size);
    if (!(all(greaterThanEqual(P, bm_origin)) && all(lessThanEqual(P, hi)))) return vec4(0.0);
    int l0;
    float fr;
    if (fixed_level >= 0) {
        l0 = fixed_level;
        fr = 0.0;
    } else {
        float L = float(bm_depth);
        if (r > 0.0) L = clamp(log2(bm_size / (8.0 * r)), 0.0, float(bm_depth));
        l0 = int(floor(L));
        fr = L - float(l0);
        if (l0 >= bm_depth) { l0 = bm_depth; fr = 0.0; }
    }
    vec4 result = vec4(0.0);
    for (int step = 0; step < 2; ++step) {
        float blend = step == 0 ? 1.0 - fr : fr;
        if (blend <= 0.0) continue;
        for (int lvl = l0 + step; lvl >= 0; --lvl) {
            vec2 wc;
            vec3 acc = bm_read_level(P, map, lvl, wc);
            if (wc.x > 0.0) {
                result += blend * vec4(acc / wc.x, wc.y);
                break;
            }
        }
    }
    return result;
}

// The plain map's filtered read (bake.cache.brickmap.lookup without normals, lookup_level).
vec4 bm_lookup(vec3 P, float r, int fixed_level) {
    return bm_lookup_map(0, P, r, fixed_level);
}

// bake.cache.brickmap.lookup with normals: the bins weighted by v_k(N) * coverage_k, where
// w_k(N) = max(0, N . a_k)^2 / sum (1/6 each for a zero or NaN normal) and v_k its
// normal_bins.read_weights (less the floor, renormalized); the plain read for a map without
// bins.
vec4 bm_lookup_normal(vec3 P, vec3 N, float r) {
#ifndef BM_BINS
    return bm_lookup_map(0, P, r, -1);
#else
    // As bin_weights in float64: any NaN or inf component reads every bin equally, and the
    // normal is scaled to its largest component first so squares do not underflow.
    float big = max(max(abs(N.x), abs(N.y)), abs(N.z));
    bool finite = !any(isnan(N)) && !any(isinf(N));
    vec3 M = finite && big > 0.0 ? N / big : vec3(0.0);
    vec3 pos = max(M, vec3(0.0)), neg = max(-M, vec3(0.0));
    float w[6] = float[6](pos.x * pos.x, neg.x * neg.x, pos.y * pos.y, neg.y * neg.y,
                          pos.z * pos.z, neg.z * neg.z);
    float total = w[0] + w[1] + w[2] + w[3] + w[4] + w[5];
    bool good = finite && total > 0.0;
    // normal_bins.read_weights: less BM_READ_FLOOR, clamped, renormalized
    float kept = 0.0;
    for (int k = 0; k < 6; ++k) {
        w[k] = max((good ? w[k] / total : 1.0 / 6.0) - BM_READ_FLOOR, 0.0);
        kept += w[k];
    }
    vec3 num = vec3(0.0);
    float den = 0.0;
    for (int k = 0; k < 6; ++k) {
        float wk = w[k] / kept;
        if (wk <= 0.0) continue;
        vec4 v = bm_lookup_map(1 + k, P, r, -1);
        num += wk * v.a * v.rgb;
        den += wk * v.a;
    }
    return den > 0.0 ? vec4(num / den, min(den, 1.0)) : vec4(0.0);
#endif
}
