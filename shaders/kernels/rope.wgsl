// Rotary embedding with xPos decay on interleaved channel pairs (2i, 2i+1), in place:
//   (x0, x1) <- (x0*C - x1*S, x1*C + x0*S),  C = cos(p*theta_i) * s,  S = sin(p*theta_i) * s,
//   s = zeta_i^((p - centre)/512) for queries, zeta_i^(-(p - centre)/512) for keys.
// The table holds per position and pair vec4(cos*s_q, sin*s_q, cos*s_k, sin*s_k), computed once
// on the host in f64 (GPU sin/cos are not accurate for arguments of hundreds of radians).
// Position of stream token i is i (every rotary stream counts from 0). Rows as in rmsnorm.wgsl.

struct Params {
    rows: u32, n: u32, t_total: u32, t_off: u32,
    heads: u32, is_key: u32, groups_x: u32, _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> table: array<vec4<f32>>; // (positions, 32)
@group(0) @binding(2) var<storage, read_write> q: array<f32>;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = gid.x + gid.y * p.groups_x * 256u;
    if (t >= p.rows * p.heads * 32u) {
        return;
    }
    let pair = t % 32u;
    let hr = t / 32u;
    let r = hr / p.heads;
    let h = hr % p.heads;
    let pos = r % p.n;
    let brow = (r / p.n) * p.t_total + p.t_off + pos;
    let idx = (brow * p.heads + h) * 64u + 2u * pair;
    let cs = table[pos * 32u + pair];
    var c = cs.x;
    var s = cs.y;
    if (p.is_key != 0u) {
        c = cs.z;
        s = cs.w;
    }
    let x0 = q[idx];
    let x1 = q[idx + 1u];
    q[idx] = x0 * c - x1 * s;
    q[idx + 1u] = x1 * c + x0 * s;
}
