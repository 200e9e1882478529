// The studio viewport (crates/studio/src/viewport): a floor with a grid and a soft projected
// shadow of the figure's bones, and lit capsules (bones, heads, markers), opaque or translucent.
// Written for WebGPU and WebGL2 alike: uniforms and vertex buffers only, f32 only.

struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    light: vec4<f32>,
    // x, z: floor centre; y: half size (m); w: number of shadow segments.
    floor: vec4<f32>,
    // x: 1 when the target format is sRGB (colours below are written in display space).
    misc: vec4<f32>,
    // Per segment: (a.xyz, radius), (b.xyz, strength).
    shadow: array<vec4<f32>, 96>,
};

@group(0) @binding(0) var<uniform> g: Globals;

const BACKGROUND: vec3<f32> = vec3<f32>(0.874, 0.890, 0.902);

fn to_target(c: vec3<f32>) -> vec3<f32> {
    if (g.misc.x > 0.5) {
        return pow(c, vec3<f32>(2.2));
    }
    return c;
}

// ---------------------------------------------------------------- capsules

struct CapsuleIn {
    // Unit-sphere direction in the capsule's frame (z along a→b) and which end (0: a, 1: b).
    @location(0) dir_end: vec4<f32>,
    @location(1) a_radius: vec4<f32>,
    @location(2) b_pad: vec4<f32>,
    @location(3) color: vec4<f32>,
};

struct CapsuleOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) world: vec3<f32>,
    @location(2) color: vec4<f32>,
};

@vertex
fn vs_capsule(v: CapsuleIn) -> CapsuleOut {
    let a = v.a_radius.xyz;
    let b = v.b_pad.xyz;
    let axis = b - a;
    let len = length(axis);
    var z = vec3<f32>(0.0, 1.0, 0.0);
    if (len > 1e-5) {
        z = axis / len;
    }
    var helper = vec3<f32>(1.0, 0.0, 0.0);
    if (abs(z.x) > 0.9) {
        helper = vec3<f32>(0.0, 1.0, 0.0);
    }
    let x = normalize(cross(helper, z));
    let y = cross(z, x);
    let n = x * v.dir_end.x + y * v.dir_end.y + z * v.dir_end.z;
    let world = mix(a, b, v.dir_end.w) + v.a_radius.w * n;
    var out: CapsuleOut;
    out.clip = g.view_proj * vec4<f32>(world, 1.0);
    out.normal = n;
    out.world = world;
    out.color = v.color;
    return out;
}

@fragment
fn fs_capsule(in: CapsuleOut) -> @location(0) vec4<f32> {
    let n = normalize(in.normal);
    let l = g.light.xyz;
    let view = normalize(g.eye.xyz - in.world);
    let h = normalize(l + view);
    let diffuse = max(dot(n, l), 0.0);
    let ambient = mix(0.32, 0.55, n.y * 0.5 + 0.5);
    let spec = pow(max(dot(n, h), 0.0), 32.0) * 0.22;
    let rim = pow(1.0 - max(dot(n, view), 0.0), 3.0) * 0.12;
    let c = in.color.rgb * (ambient + 0.62 * diffuse) + vec3<f32>(spec + rim);
    return vec4<f32>(to_target(clamp(c, vec3<f32>(0.0), vec3<f32>(1.0))), in.color.a);
}

// ---------------------------------------------------------------- floor

struct FloorOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
};

@vertex
fn vs_floor(@builtin(vertex_index) i: u32) -> FloorOut {
    // Two triangles covering the floor square around the floor centre.
    var corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(-1.0, 1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(1.0, -1.0));
    let c = corners[i];
    let world = vec3<f32>(g.floor.x + c.x * g.floor.y, 0.0, g.floor.z + c.y * g.floor.y);
    var out: FloorOut;
    out.clip = g.view_proj * vec4<f32>(world, 1.0);
    out.world = world;
    return out;
}

// 1 on a grid line of spacing `size`, anti-aliased over about `width` pixels.
fn grid_line(p: vec2<f32>, size: f32, width: f32) -> f32 {
    let q = p / size;
    let w = max(fwidth(q), vec2<f32>(1e-4));
    let d = abs(fract(q - 0.5) - 0.5) / w;
    return 1.0 - min(min(d.x, d.y) / width, 1.0);
}

@fragment
fn fs_floor(in: FloorOut) -> @location(0) vec4<f32> {
    let p = in.world.xz;
    let major = grid_line(p, 1.0, 1.3);
    let minor = grid_line(p, 0.25, 0.9);
    var c = vec3<f32>(0.80, 0.815, 0.825);
    c = mix(c, vec3<f32>(0.70, 0.72, 0.735), minor * 0.6);
    c = mix(c, vec3<f32>(0.55, 0.58, 0.60), major);
    // Soft shadow: each bone projected straight down, blurred more the higher it is.
    var lit = 1.0;
    let n = u32(g.floor.w);
    for (var i = 0u; i < n; i = i + 1u) {
        let a = g.shadow[2u * i];
        let b = g.shadow[2u * i + 1u];
        let ab = b.xz - a.xz;
        let t = clamp(dot(p - a.xz, ab) / max(dot(ab, ab), 1e-6), 0.0, 1.0);
        let height = max(mix(a.y, b.y, t), 0.0);
        let d = length(p - (a.xz + t * ab));
        let sigma = a.w + 0.03 + 0.10 * height;
        let s = b.w * exp(-(d * d) / (2.0 * sigma * sigma)) / (1.0 + 0.5 * height);
        lit = lit * (1.0 - 0.55 * s);
    }
    c = c * max(lit, 0.45);
    // Fade into the background towards the floor's edge.
    let r = length(p - g.floor.xz) / g.floor.y;
    c = mix(c, BACKGROUND, smoothstep(0.55, 1.0, r));
    return vec4<f32>(to_target(c), 1.0);
}
