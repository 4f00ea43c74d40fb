// Linear frame -> display (encode.glsl), into the window's or a shot's 8-bit target.
#include "encode.glsl"
uniform sampler2D frame;
uniform ivec2 offset;   // where the frame starts in the target (window letterboxing)
out vec4 frag;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy) - offset;
    ivec2 size = textureSize(frame, 0);
    if (any(lessThan(p, ivec2(0))) || any(greaterThanEqual(p, size))) { frag = vec4(0.0, 0.0, 0.0, 1.0); return; }
    frag = encode(texelFetch(frame, p, 0));
}
