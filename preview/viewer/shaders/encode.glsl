// The display encoding of a linear frame value: channel (rgb, r, g, b, luminance, or alpha =
// coverage), exposure, sRGB (IEC 61966-2-1), exactly as preview.images.to_png_bytes_array.
// The present pass applies it to the float frame; a frame of opaque content is drawn
// straight into the 8-bit display frame instead (ENCODE defined, Renderer.display), its
// fragments encoded by this same code, so both routes give the same bytes.
uniform float exposure;
uniform int channel;  // 0 rgb, 1 r, 2 g, 3 b, 4 luminance, 5 alpha (coverage)

vec3 srgb(vec3 x) {
    x = clamp(x, 0.0, 1.0);
    return mix(1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055, 12.92 * x, lessThanEqual(x, vec3(0.0031308)));
}

vec4 encode(vec4 v) {
    vec3 c = v.rgb;
    if (channel == 1) c = vec3(c.r);
    else if (channel == 2) c = vec3(c.g);
    else if (channel == 3) c = vec3(c.b);
    else if (channel == 4) c = vec3(dot(c, vec3(0.2126, 0.7152, 0.0722)));
    else if (channel == 5) c = vec3(v.a);
    if (any(isnan(c))) c = vec3(0.0);
    return vec4(srgb(c * exp2(exposure)), 1.0);
}

#ifdef ENCODE
#define FRAME_OUT(v) encode(v)
#else
#define FRAME_OUT(v) (v)
#endif
