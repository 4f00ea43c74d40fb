// An image placed pixel for pixel (no filtering): side-by-side panels and text labels.
uniform sampler2D image;
uniform ivec2 offset;  // lower-left corner in the target, pixels
out vec4 frag;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy) - offset;
    ivec2 size = textureSize(image, 0);
    if (any(lessThan(p, ivec2(0))) || any(greaterThanEqual(p, size))) discard;
    frag = texelFetch(image, p, 0);
}
