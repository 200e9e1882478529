// Joint attention of all streams with a key-padding mask and an online (flash-style) softmax:
//   O[b, i, h, :] = sum_j softmax_j(Q[b,i,h,:] . K[b,j,h,:] * scale + mask(i, j)) V[b, j, h, :]
// mask(i, j) = 0 iff (valid[b, i] && valid[b, j]) || i == j, else -inf (padded rows stay finite).
// Q, K, V, O: (B, T, heads*64); valid: (B, T), 1.0 = valid. Queries q_off .. q_off + q_count.
// Workgroup of 64 threads = 64 queries of one (b, h); keys stream through workgroup memory in
// tiles of 16. The running max is subtracted before exp, so logits of any size are safe.

struct Params {
    t_total: u32, heads: u32, q_off: u32, q_count: u32,
    scale: f32, _p0: u32, _p1: u32, _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> q: array<f32>;
@group(0) @binding(2) var<storage, read> k: array<f32>;
@group(0) @binding(3) var<storage, read> v: array<f32>;
@group(0) @binding(4) var<storage, read> valid: array<f32>;
@group(0) @binding(5) var<storage, read_write> o: array<f32>;

const KT: u32 = 16u;
var<workgroup> k_tile: array<f32, 1024>; // [KT][64]
var<workgroup> v_tile: array<f32, 1024>;
var<workgroup> kvalid: array<f32, 16>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let h = wg.y;
    let b = wg.z;
    let qi = wg.x * 64u + lid;
    let live = qi < p.q_count;
    let i = p.q_off + qi;
    let stride = p.heads * 64u;
    let bbase = b * p.t_total;

    var qv: array<f32, 64>;
    var acc: array<f32, 64>;
    var qvalid = false;
    if (live) {
        let qb = (bbase + i) * stride + h * 64u;
        for (var c = 0u; c < 64u; c++) {
            qv[c] = q[qb + c] * p.scale;
            acc[c] = 0.0;
        }
        qvalid = valid[bbase + i] > 0.5;
    }
    var m = -3.0e38;
    var l = 0.0;

    for (var j0 = 0u; j0 < p.t_total; j0 += KT) {
        for (var e = 0u; e < 16u; e++) {
            let idx = lid + 64u * e;          // 0 .. 1023
            let jj = idx / 64u;
            let c = idx % 64u;
            let j = j0 + jj;
            var kx = 0.0;
            var vx = 0.0;
            if (j < p.t_total) {
                let kb = (bbase + j) * stride + h * 64u + c;
                kx = k[kb];
                vx = v[kb];
            }
            k_tile[idx] = kx;
            v_tile[idx] = vx;
        }
        if (lid < KT) {
            let j = j0 + lid;
            var vv = 0.0;
            if (j < p.t_total) {
                vv = valid[bbase + j];
            }
            kvalid[lid] = vv;
        }
        workgroupBarrier();

        if (live) {
            var s: array<f32, 16>;
            var ok: array<bool, 16>;
            var tmax = -3.0e38;
            var any = false;
            for (var jj = 0u; jj < KT; jj++) {
                let j = j0 + jj;
                let allowed = j < p.t_total && ((qvalid && kvalid[jj] > 0.5) || j == i);
                ok[jj] = allowed;
                var d = 0.0;
                if (allowed) {
                    for (var c = 0u; c < 64u; c++) {
                        d = fma(qv[c], k_tile[jj * 64u + c], d);
                    }
                    tmax = max(tmax, d);
                    any = true;
                }
                s[jj] = d;
            }
            if (any) {
                let m_new = max(m, tmax);
                let corr = exp(m - m_new);
                l = l * corr;
                for (var c = 0u; c < 64u; c++) {
                    acc[c] = acc[c] * corr;
                }
                for (var jj = 0u; jj < KT; jj++) {
                    if (ok[jj]) {
                        let e = exp(s[jj] - m_new);
                        l += e;
                        for (var c = 0u; c < 64u; c++) {
                            acc[c] = fma(e, v_tile[jj * 64u + c], acc[c]);
                        }
                    }
                }
                m = m_new;
            }
        }
        workgroupBarrier();
    }

    if (live) {
        let ob = (bbase + i) * stride + h * 64u;
        let inv = 1.0 / l;
        for (var c = 0u; c < 64u; c++) {
            o[ob + c] = acc[c] * inv;
        }
    }
}
