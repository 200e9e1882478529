// Learned absolute positions shared by the heads, in place: q[row, h, c] += table[i, c], where i is
// the token's index within its stream (text, style). table: (positions, 64). Rows as in rmsnorm.wgsl.

struct Params {
    rows: u32, n: u32, t_total: u32, t_off: u32,
    heads: u32, groups_x: u32, _p0: u32, _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> table: array<f32>;
@group(0) @binding(2) var<storage, read_write> q: array<f32>;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let t = gid.x + gid.y * p.groups_x * 256u;
    if (t >= p.rows * p.heads * 64u) {
        return;
    }
    let ch = t % 64u;
    let hr = t / 64u;
    let r = hr / p.heads;
    let h = hr % p.heads;
    let pos = r % p.n;
    let brow = (r / p.n) * p.t_total + p.t_off + pos;
    q[(brow * p.heads + h) * 64u + ch] += table[pos * 64u + ch];
}
