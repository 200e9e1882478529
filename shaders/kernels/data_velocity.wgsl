// Velocity from a data (x0) head, in place: y[i] = (x[i % x_len] - y[i]) / max(sigma[b * s_stride], s_min),
// b = i / item. y: the head output x0_hat of all stacked rows; x: the noisy target x_sigma (one
// copy shared by all CFG passes when x_len < len); sigma: per batch row (s_stride 1) or one value
// for every row (s_stride 0, refreshed per Euler step).

struct Params {
    len: u32, x_len: u32, item: u32, s_stride: u32,
    s_min: f32, groups_x: u32, _p0: u32, _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> sigma: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * p.groups_x * 256u;
    if (i >= p.len) {
        return;
    }
    let s = max(sigma[(i / p.item) * p.s_stride], p.s_min);
    y[i] = (x[i % p.x_len] - y[i]) / s;
}
