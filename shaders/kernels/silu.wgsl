// SiLU, y = x * sigmoid(x) (the input of every modulation Linear: SiLU(c)).

struct Params { len: u32, groups_x: u32, _p0: u32, _p1: u32 }

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * p.groups_x * 256u;
    if (i >= p.len) {
        return;
    }
    let v = x[i];
    y[i] = v / (1.0 + exp(-v));
}
