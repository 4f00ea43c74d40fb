// One object's material for the beauty pass: its texture's kind and parameters and its
// dents and scratches, a uniform block per object (preview/viewer/textures_gl.py packs it
// from the scene; the TEX_* and DETAIL_* defines name its slots). Include after noise.glsl.
layout(std140) uniform Material {
    ivec4 mat_kind;      // x: TEX_<KIND> (TEX_VERTEX: the vertex colour), y: dents, z: scratches
    vec4 mat_surface;    // x: diffuse (albedo = texture * diffuse)
    vec4 mat_param[8];   // the texture's parameters, one a slot (TEX_<KIND>_<NAME>)
    vec4 mat_detail[3];  // dents (amplitude, scale), scratches (depth, density), direction
    uvec4 mat_seed[16];  // mixed seeds, two a slot: stream k of the texture is at 4k..4k+3,
                         // the dents' octaves at 16..19, scratch layer l at 20 + 4l
};
uniform sampler2D mat_image;  // TEX_IMAGE: the image (linear RGB, repeat, bilinear)

uvec2 mat_stream(int i) {
    uvec4 s = mat_seed[i / 2];
    return (i & 1) == 0 ? s.xy : s.zw;
}

uvec2[NOISE_MAX_OCTAVES] mat_octaves(int first) {
    return uvec2[NOISE_MAX_OCTAVES](mat_stream(first), mat_stream(first + 1),
                                    mat_stream(first + 2), mat_stream(first + 3));
}
