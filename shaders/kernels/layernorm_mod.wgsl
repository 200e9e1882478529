// LayerNorm without affine (eps from params, 1e-6 in the model) fused with the adaLN modulate:
//   y[r, :] = (x[r, :] - mean) / sqrt(var + eps) * (1 + scale[b, :]) + shift[b, :],  b = r / tokens.
// x, y: (rows, cols); shift and scale are column ranges of a modulation buffer with rows of
// mod_stride floats (one row per batch item). One workgroup of 64 threads per row (model widths are
// 64 to 512: 1 to 8 columns per thread; a wider group idles and pays for more barrier rounds, which
// CPU adapters such as lavapipe execute slowly); the mean and the variance of the centred row are
// reduced in workgroup memory (two passes, no cancellation).

struct Params {
    rows: u32, cols: u32, tokens: u32, mod_stride: u32,
    shift_off: u32, scale_off: u32, eps: f32, groups_x: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> modulation: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

const WG: u32 = 64u;
var<workgroup> red: array<f32, 64>;

fn reduce_sum(lid: u32, v: f32) -> f32 {
    red[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) {
            red[lid] += red[lid + s];
        }
        workgroupBarrier();
    }
    let total = red[0];
    workgroupBarrier();
    return total;
}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let row = wg.x + wg.y * p.groups_x;
    if (row >= p.rows) {
        return; // uniform per workgroup
    }
    let base = row * p.cols;
    var s = 0.0;
    for (var j = lid; j < p.cols; j += WG) {
        s += x[base + j];
    }
    let mean = reduce_sum(lid, s) / f32(p.cols);
    var q = 0.0;
    for (var j = lid; j < p.cols; j += WG) {
        let d = x[base + j] - mean;
        q += d * d;
    }
    let variance = reduce_sum(lid, q) / f32(p.cols);
    let inv = inverseSqrt(variance + p.eps);
    let mrow = (row / p.tokens) * p.mod_stride;
    for (var j = lid; j < p.cols; j += WG) {
        let n = (x[base + j] - mean) * inv;
        y[base + j] = n * (1.0 + modulation[mrow + p.scale_off + j]) + modulation[mrow + p.shift_off + j];
    }
}
