// Feature (de)normalisation per column, in place on (rows, cols):
//   mode 0 (denormalise): x = x * std[c] + mean[c];  mode 1 (normalise): x = (x - mean[c]) / std[c].

struct Params { len: u32, cols: u32, mode: u32, groups_x: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> mean: array<f32>;
@group(0) @binding(2) var<storage, read> std_: array<f32>;
@group(0) @binding(3) var<storage, read_write> x: array<f32>;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * p.groups_x * 256u;
    if (i >= p.len) {
        return;
    }
    let c = i % p.cols;
    if (p.mode == 0u) {
        x[i] = x[i] * std_[c] + mean[c];
    } else {
        x[i] = (x[i] - mean[c]) / std_[c];
    }
}
