// Linear frame -> display: exposure, channel, sRGB encoding (IEC 61966-2-1), exactly as
// preview.images.to_png_bytes_array does it, so a shot's pixels are that function's.
uniform sampler2D frame;
uniform ivec2 offset;   // where the frame starts in the target (window letterboxing)
uniform float exposure;
uniform int channel;    // 0 rgb, 1 r, 2 g, 3 b, 4 luminance, 5 alpha (coverage)
out vec4 frag;

vec3 srgb(vec3 x) {
    x = clamp(x, 0.0, 1.0);
    return mix(1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055, 12.92 * x, lessThanEqual(x, vec3(0.0031308)));
}

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy) - offset;
    ivec2 size = textureSize(frame, 0);
    if (any(lessThan(p, ivec2(0))) || any(greaterThanEqual(p, size))) { frag = vec4(0.0, 0.0, 0.0, 1.0); return; }
    vec4 v = texelFetch(frame, p, 0);
    vec3 c = v.rgb;
    if (channel == 1) c = vec3(c.r);
    else if (channel == 2) c = vec3(c.g);
    else if (channel == 3) c = vec3(c.b);
    else if (channel == 4) c = vec3(dot(c, vec3(0.2126, 0.7152, 0.0722)));
    else if (channel == 5) c = vec3(v.a);
    if (any(isnan(c))) c = vec3(0.0);
    frag = vec4(srgb(c * exp2(exposure)), 1.0);
}
