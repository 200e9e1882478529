// Tiled matrix product with bias and a fused activation epilogue:
//   C[map_c(r), c_col_off + j] (+)= act(sum_k A[map_a(r), k] * W[j, k] + bias[j])
// A: (M, K) rows of length lda; W: (N, K) row-major (a Linear's weight, out x in); bias: (N).
// Row maps let one Linear read or write a stream's rows inside a joint buffer of several streams:
//   map(r) = (r / group) * stride + off + r % group.
// Workgroup 16x16 threads; each thread owns a 4x4 block of a 64x64 output tile; K is walked in
// slices of 16 staged through workgroup memory (2 x 4 KiB).

struct Params {
    m: u32, n: u32, k: u32, act: u32,          // act: 0 none, 1 GELU (tanh), 2 SiLU
    has_bias: u32, accumulate: u32, lda: u32, ldc: u32,
    a_group: u32, a_stride: u32, a_off: u32, c_col_off: u32,
    c_group: u32, c_stride: u32, c_off: u32, _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<f32>;

const TILE: u32 = 64u;
const KT: u32 = 16u;

var<workgroup> a_tile: array<f32, 1024>; // [KT][TILE]
var<workgroup> w_tile: array<f32, 1024>; // [KT][TILE]

fn tanh_stable(x: f32) -> f32 {
    let t = exp(-2.0 * abs(x));
    return sign(x) * (1.0 - t) / (1.0 + t);
}

fn activate(x: f32) -> f32 {
    if (p.act == 1u) {
        return 0.5 * x * (1.0 + tanh_stable(0.7978845608028654 * (x + 0.044715 * x * x * x)));
    } else if (p.act == 2u) {
        return x / (1.0 + exp(-x));
    }
    return x;
}

fn map_row(r: u32, group: u32, stride: u32, off: u32) -> u32 {
    return (r / group) * stride + off + r % group;
}

@compute @workgroup_size(16, 16, 1)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let m0 = wg.y * TILE;
    let n0 = wg.x * TILE;
    let tx = lid.x;
    let ty = lid.y;
    let flat = ty * 16u + tx;

    var acc: array<array<f32, 4>, 4>;
    for (var i = 0u; i < 4u; i++) {
        for (var j = 0u; j < 4u; j++) {
            acc[i][j] = 0.0;
        }
    }

    for (var k0 = 0u; k0 < p.k; k0 += KT) {
        for (var e = 0u; e < 4u; e++) {
            let idx = flat + 256u * e;
            let row = idx / KT;
            let kk = idx % KT;
            let gk = k0 + kk;
            let gm = m0 + row;
            var av = 0.0;
            if (gm < p.m && gk < p.k) {
                av = a[map_row(gm, p.a_group, p.a_stride, p.a_off) * p.lda + gk];
            }
            a_tile[kk * TILE + row] = av;
            let gn = n0 + row;
            var wv = 0.0;
            if (gn < p.n && gk < p.k) {
                wv = w[gn * p.k + gk];
            }
            w_tile[kk * TILE + row] = wv;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < KT; kk++) {
            var av: array<f32, 4>;
            var wv: array<f32, 4>;
            for (var i = 0u; i < 4u; i++) {
                av[i] = a_tile[kk * TILE + ty + 16u * i];
                wv[i] = w_tile[kk * TILE + tx + 16u * i];
            }
            for (var i = 0u; i < 4u; i++) {
                for (var j = 0u; j < 4u; j++) {
                    acc[i][j] = fma(av[i], wv[j], acc[i][j]);
                }
            }
        }
        workgroupBarrier();
    }

    for (var i = 0u; i < 4u; i++) {
        let gm = m0 + ty + 16u * i;
        if (gm >= p.m) {
            continue;
        }
        let crow = map_row(gm, p.c_group, p.c_stride, p.c_off);
        for (var j = 0u; j < 4u; j++) {
            let gn = n0 + tx + 16u * j;
            if (gn >= p.n) {
                continue;
            }
            var v = acc[i][j];
            if (p.has_bias != 0u) {
                v += bias[gn];
            }
            v = activate(v);
            let ci = crow * p.ldc + p.c_col_off + gn;
            if (p.accumulate != 0u) {
                c[ci] = c[ci] + v;
            } else {
                c[ci] = v;
            }
        }
    }
}
