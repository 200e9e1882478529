// Classifier-free guidance combine fused with the Euler update of the flow sampler.
// v: (passes, len) velocities of the stacked CFG passes; x: (len) the state x_sigma;
// x_in: (passes, len) the model input of the next step: every pass sees the new state, times the
// frame mask (len / cols frames; 0 for invalid or padding frames, whose input must be zero).
//   mode 0 (one pass):   v = v0
//   mode 1 (eq. 7):      v = v0 + lc (v1 - v0)
//   mode 2 (eq. 8):      v = v0 + ls (v1 - v0) + lc (v2 - v1)
//   x <- x - dt * v   (dt = 1/N, from noise at sigma = 1 to data at sigma = 0)

struct Params {
    len: u32, passes: u32, mode: u32, groups_x: u32,
    lambda_s: f32, lambda_c: f32, dt: f32, cols: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> v: array<f32>;
@group(0) @binding(2) var<storage, read> frame_mask: array<f32>;
@group(0) @binding(3) var<storage, read_write> x: array<f32>;
@group(0) @binding(4) var<storage, read_write> x_in: array<f32>;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * p.groups_x * 256u;
    if (i >= p.len) {
        return;
    }
    let v0 = v[i];
    var g = v0;
    if (p.mode == 1u) {
        g = v0 + (v[p.len + i] - v0) * p.lambda_c;
    } else if (p.mode == 2u) {
        let v1 = v[p.len + i];
        let v2 = v[2u * p.len + i];
        g = (v0 + (v1 - v0) * p.lambda_s) + (v2 - v1) * p.lambda_c;
    }
    let nx = x[i] - g * p.dt;
    x[i] = nx;
    let xm = nx * frame_mask[i / p.cols];
    for (var k = 0u; k < p.passes; k++) {
        x_in[k * p.len + i] = xm;
    }
}
