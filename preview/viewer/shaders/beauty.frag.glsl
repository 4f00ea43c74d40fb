// Beauty: the bake.render.shade model without shadows or reflections: emission, Lambert +
// normalized Blinn-Phong per light, and albedo * environment (unoccluded) for the sky. Per
// fragment, as the renderer's camera pass has it at a hit: the shading normal interpolated
// from the vertex normals (the face normal where it strays past SMOOTH_COS:
// bake.render.geometry), bumped by the object's dents and scratches (detail.glsl), faced
// towards the eye by the face normal; the albedo is the texture at the fragment's uv and P
// (textures.glsl), or the vertex's for an untextured object.
#include "encode.glsl"
#include "noise.glsl"
#include "material.glsl"
#include "textures.glsl"
#include "detail.glsl"
#define MAX_LIGHTS 8
#define PI 3.141592653589793
uniform vec3 eye;
// FRAGMENT_DETAIL (defined by preview/viewer/beauty.py): textures and dents/scratches per
// fragment; 0: the material at the triangles' corners and the smooth normal, a cheaper frame
// (a define, not a uniform: llvmpipe runs both sides of a uniform branch)
uniform int n_lights;
uniform vec3 light_pos[MAX_LIGHTS];
uniform vec3 light_dir[MAX_LIGHTS];     // the way light travels; area: its emitting normal
uniform vec3 light_color[MAX_LIGHTS];   // colour * intensity (area: * area)
uniform vec4 light_params[MAX_LIGHTS];  // kind (0 point, 1 spot, 2 directional, 3 area), cos inner, cos outer
uniform vec3 env_color;
in vec3 v_pos;
in vec3 v_albedo;
in vec3 v_emission;
in vec2 v_spec;
in vec2 v_uv;
in vec3 v_vnormal;
flat in vec3 v_face_normal;
out vec4 frag;

void main() {
    vec3 wo = normalize(eye - v_pos);
    vec3 ng = v_face_normal;
    float len = length(v_vnormal);
    vec3 n = len > 0.0 ? v_vnormal / len : ng;
    if (!(dot(n, ng) >= SMOOTH_COS)) n = ng;
#if FRAGMENT_DETAIL
    n = perturb_normal(v_pos, n);
    vec3 albedo = material_albedo(v_uv, v_pos, v_albedo);
#else
    vec3 albedo = v_albedo;
#endif
    if (dot(ng, wo) < 0.0) n = -n;  // the side facing the eye, as bake.render.shade's face_forward
    vec3 L = v_emission + albedo * env_color;
    for (int i = 0; i < n_lights; ++i) {
        int kind = int(light_params[i].x);
        vec3 l;
        vec3 E;
        if (kind == 2) {
            l = -light_dir[i];
            E = light_color[i];
        } else {
            vec3 d = light_pos[i] - v_pos;
            float dist2 = max(dot(d, d), 1e-30);
            l = d * inversesqrt(dist2);
            E = light_color[i] / dist2;
            if (kind == 1) {
                float c = dot(-l, light_dir[i]);
                float t = clamp((c - light_params[i].z)
                                / max(light_params[i].y - light_params[i].z, 1e-9), 0.0, 1.0);
                E *= t * t * (3.0 - 2.0 * t);
            } else if (kind == 3) {
                E *= max(dot(-l, light_dir[i]), 0.0);
            }
        }
        E *= max(dot(n, l), 0.0);
        vec3 h = normalize(l + wo);
        float spec = v_spec.x * (v_spec.y + 8.0) / (8.0 * PI) * pow(max(dot(n, h), 0.0), v_spec.y);
        L += (albedo / PI + spec) * E;
    }
    frag = FRAME_OUT(vec4(L, 1.0));
}
