// Gated residual, in place: x[r, :] += g[b, :] * y[r, :], b = r / tokens, where g is a column range
// of a modulation buffer (rows of mod_stride floats, one per batch item); has_gate = 0 gives x += y.
// x, y: (rows, cols).

struct Params {
    rows: u32, cols: u32, tokens: u32, mod_stride: u32,
    gate_off: u32, has_gate: u32, groups_x: u32, _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> y: array<f32>;
@group(0) @binding(2) var<storage, read> modulation: array<f32>;
@group(0) @binding(3) var<storage, read_write> x: array<f32>;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * p.groups_x * 256u;
    if (i >= p.rows * p.cols) {
        return;
    }
    let r = i / p.cols;
    let c = i % p.cols;
    var g = 1.0;
    if (p.has_gate != 0u) {
        g = modulation[(r / p.tokens) * p.mod_stride + p.gate_off + c];
    }
    x[i] = fma(g, y[i], x[i]);
}
