"""The blocks twin's renderer's shaders (GLSL 330) and its lighting, for :mod:`factorasm.twins.blocks.rgbd`.

The vertex shader distorts every vertex with OpenCV's camera model (the projection is described
in :mod:`factorasm.twins.blocks.rgbd`); the fragment shader writes linear RGB radiance and the
instance label to one target, the camera-frame normal and depth to another.

Shading (linear RGB): hemispherical ambient light plus two point lights on the ceiling that
stand for the room's overhead area light; Lambert diffuse plus a normalised Blinn-Phong lobe
``(s + 8) / 8 (n . h)^s`` (Blinn 1977), strong for glossy ABS, weak for skin and wood; the table
albedo carries a fixed procedural wood-grain texture (a deterministic hash, not a random draw).
Colours are given as sRGB in [0, 1] and converted to linear (IEC 61966-2-1) before lighting.
"""

MATERIALS = {
    "abs": (0.06, 60.0, 0.0), "skin": (0.05, 12.0, 0.0), "table": (0.04, 20.0, 1.0), "basket": (0.03, 30.0, 0.0),
}
"""Per material: the Blinn-Phong lobe's strength and exponent, and whether the wood texture applies."""

VERTEX_SHADER = """
#version 330
uniform mat4 u_view;          // T_camera_world
uniform vec4 u_intrinsics;    // fx, fy, cx, cy
uniform vec4 u_radial;        // k1, k2, k3, r^2 beyond which the radial factor is held
uniform vec2 u_tangential;    // p1, p2
uniform vec2 u_size;          // width, height (px)
uniform vec2 u_clip;          // near, far (m)
in vec3 in_position;
in vec3 in_normal;
in mat4 in_model;
in vec3 in_albedo;
in vec4 in_material;          // specular strength, exponent, stored label, textured
out vec3 v_world;
out vec3 v_normal;
out float v_depth;
flat out vec3 v_albedo;
flat out vec4 v_material;

vec2 distort(vec2 p) {
    float r2 = dot(p, p);
    float s = r2 > u_radial.w ? sqrt(u_radial.w / r2) : 1.0;
    vec2 q = p * s;
    float q2 = r2 * s * s;
    float radial = 1.0 + q2 * (u_radial.x + q2 * (u_radial.y + q2 * u_radial.z));
    vec2 tangential = vec2(2.0 * u_tangential.x * q.x * q.y + u_tangential.y * (q2 + 2.0 * q.x * q.x),
                           u_tangential.x * (q2 + 2.0 * q.y * q.y) + 2.0 * u_tangential.y * q.x * q.y);
    return (q * radial + tangential) / s;
}

void main() {
    vec4 world = in_model * vec4(in_position, 1.0);
    vec3 c = (u_view * world).xyz;
    vec2 pixel = u_intrinsics.xy * distort(c.xy / max(c.z, 1e-6)) + u_intrinsics.zw;
    vec2 ndc = 2.0 * (pixel + 0.5) / u_size - 1.0;   // row v of the image is row v of the framebuffer
    float n = u_clip.x, f = u_clip.y;
    gl_Position = vec4(ndc * c.z, (f + n) / (f - n) * c.z - 2.0 * f * n / (f - n), c.z);
    v_world = world.xyz;
    mat3 m = mat3(in_model);      // orthogonal columns: its inverse transpose is m diag(1 / |m_i|^2)
    v_normal = m * (in_normal / vec3(dot(m[0], m[0]), dot(m[1], m[1]), dot(m[2], m[2])));
    v_depth = c.z;
    v_albedo = in_albedo;
    v_material = in_material;
}
"""

FRAGMENT_SHADER = """
#version 330
uniform vec3 u_eye;               // camera centre (world)
uniform mat3 u_view_rotation;     // R_camera_world
uniform vec3 u_light_position[2];
uniform vec3 u_light_intensity[2];
uniform vec3 u_sky;
uniform vec3 u_ground;
uniform bool u_labels_only;       // instance counting: write the label, skip the shading
in vec3 v_world;
in vec3 v_normal;
in float v_depth;
flat in vec3 v_albedo;
flat in vec4 v_material;
layout(location = 0) out vec4 out_colour;
layout(location = 1) out vec4 out_geometry;

float hash(vec2 p) {              // Hoskins' sine-free hash, in [0, 1)
    vec3 q = fract(vec3(p.xyx) * 0.1031);
    q += dot(q, q.yzx + 33.33);
    return fract((q.x + q.y) * q.z);
}

float value_noise(vec2 p) {
    vec2 i = floor(p), f = fract(p), u = f * f * (3.0 - 2.0 * f);
    return mix(mix(hash(i), hash(i + vec2(1.0, 0.0)), u.x), mix(hash(i + vec2(0.0, 1.0)), hash(i + vec2(1.0)), u.x), u.y);
}

float wood(vec2 xy) {             // albedo factor, mean about 1: grain along x, blotches, speckle
    return 0.91 + 0.10 * value_noise(xy * vec2(12.0, 260.0)) + 0.06 * value_noise(xy * 7.0)
         + 0.04 * value_noise(xy * 450.0);
}

void main() {
    if (u_labels_only) {
        out_colour = vec4(0.0, 0.0, 0.0, v_material.z);
        out_geometry = vec4(0.0);
        return;
    }
    vec3 n = normalize(v_normal);
    vec3 to_eye = normalize(u_eye - v_world);
    if (dot(n, to_eye) < 0.0) n = -n;                // two-sided (the basket's walls)
    vec3 albedo = v_material.w > 0.5 ? v_albedo * wood(v_world.xy) : v_albedo;
    vec3 radiance = albedo * mix(u_ground, u_sky, 0.5 + 0.5 * n.z);
    for (int i = 0; i < 2; ++i) {
        vec3 l = u_light_position[i] - v_world;
        float d2 = dot(l, l);
        l *= inversesqrt(d2);
        float cosine = max(dot(n, l), 0.0);
        float lobe = v_material.x * (v_material.y + 8.0) / 8.0 * pow(max(dot(n, normalize(l + to_eye)), 0.0), v_material.y);
        radiance += u_light_intensity[i] / d2 * cosine * (albedo + lobe);
    }
    out_colour = vec4(radiance, v_material.z);
    out_geometry = vec4(u_view_rotation * n, v_depth);
}
"""

LIGHTS = ((0.25, 0.15, 1.6), (-0.25, 0.15, 1.6))
"""Ceiling lights (world, m) standing for the overhead area light."""
LIGHT_INTENSITY = 1.07
"""Per light: a white upward surface under the camera gets irradiance 0.4 from each (exposure units)."""
SKY, GROUND = (0.22, 0.22, 0.23), (0.06, 0.055, 0.05)
"""Hemispherical ambient for normals up and down (exposure units)."""
