// RMSNorm over the 64 channels of each head, with a learnable weight shared by the heads, in place:
//   q[row, h, :] = q[row, h, :] / sqrt(mean(q[row, h, :]^2) + eps) * weight
// The rows are one stream's tokens inside a joint (B, T, heads*64) buffer:
//   row r of the stream (r < B*n) sits at (r / n) * t_total + t_off + r % n.
// Workgroup (64, 4): 64 channels x 4 head-rows, reduced in workgroup memory.

struct Params {
    rows: u32, n: u32, t_total: u32, t_off: u32,
    heads: u32, eps: f32, groups_x: u32, _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> weight: array<f32>;
@group(0) @binding(2) var<storage, read_write> q: array<f32>;

var<workgroup> red: array<f32, 256>;

@compute @workgroup_size(64, 4, 1)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let hr = (wg.x + wg.y * p.groups_x) * 4u + lid.y; // head-row index
    let live = hr < p.rows * p.heads;
    let r = hr / p.heads;
    let h = hr % p.heads;
    let brow = (r / p.n) * p.t_total + p.t_off + r % p.n;
    let idx = (brow * p.heads + h) * 64u + lid.x;
    var v = 0.0;
    if (live) {
        v = q[idx];
    }
    let slot = lid.y * 64u + lid.x;
    red[slot] = v * v;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s >>= 1u) {
        if (lid.x < s) {
            red[slot] += red[slot + s];
        }
        workgroupBarrier();
    }
    let ms = red[lid.y * 64u] / 64.0;
    if (live) {
        q[idx] = v * inverseSqrt(ms + p.eps) * weight[lid.x];
    }
}
