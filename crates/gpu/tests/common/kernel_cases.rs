//! The kernel tests as async functions of a device, shared by the native tests
//! (`tests/kernels.rs`, lavapipe) and the browser tests (`tests/web_kernels.rs`, WebGPU).
#![allow(clippy::too_many_arguments)]

use super::*;
use gpu::{rope_table, Activation, Gpu, GpuError, MatmulArgs, RowMap};

fn gelu_ref(x: f64) -> f64 {
    0.5 * x * (1.0 + (0.7978845608028654 * (x + 0.044715 * x * x * x)).tanh())
}
fn silu_ref(x: f64) -> f64 {
    x / (1.0 + (-x).exp())
}

#[allow(clippy::too_many_arguments)]
fn matmul_ref(a: &[f32], w: &[f32], b: Option<&[f32]>, m: usize, n: usize, k: usize, act: Activation) -> Vec<f32> {
    let mut c = vec![0f32; m * n];
    for i in 0..m {
        for j in 0..n {
            let mut s = b.map_or(0.0, |b| b[j] as f64);
            for t in 0..k {
                s += a[i * k + t] as f64 * w[j * k + t] as f64;
            }
            c[i * n + j] = match act {
                Activation::None => s,
                Activation::GeluTanh => gelu_ref(s),
                Activation::Silu => silu_ref(s),
            } as f32;
        }
    }
    c
}

pub async fn matmul_matches_cpu_on_odd_sizes_and_activations(g: &Gpu) {
    let mut r = rng(1);
    for &(m, n, k) in &[(1, 1, 1), (67, 131, 263), (130, 70, 17), (64, 64, 64), (3, 1536, 256)] {
        for act in [Activation::None, Activation::GeluTanh, Activation::Silu] {
            let a = randn(&mut r, m * k, 1.0);
            let w = randn(&mut r, n * k, 1.0 / (k as f32).sqrt());
            let b = randn(&mut r, n, 0.5);
            let (ta, tw, tb) = (g.upload(&a, "a").unwrap(), g.upload(&w, "w").unwrap(), g.upload(&b, "b").unwrap());
            let tc = g.zeros(m * n, "c").unwrap();
            let mut args = MatmulArgs::linear(&ta, &tw, Some(&tb), &tc, m, n, k);
            args.act = act;
            let d = g.matmul(&args).unwrap();
            g.run_async(&[&d]).await.unwrap();
            let got = g.read_async(&tc).await.unwrap();
            assert_close(
                &format!("matmul {m}x{n}x{k} {act:?}"),
                &got,
                &matmul_ref(&a, &w, Some(&b), m, n, k, act),
                2e-4,
            );
        }
    }
}

pub async fn matmul_row_maps_accumulate_and_no_bias(g: &Gpu) {
    let mut r = rng(2);
    // A stream of n=5 tokens per item, batch 3, written into a joint buffer of T=9 tokens at
    // offset 2, with rows 10 wide and columns starting at 3; then accumulate a second product.
    let (batch, n, t_total, off, k, cols, ldc, col_off) = (3, 5, 9, 2, 19, 6, 10, 3);
    let m = batch * n;
    let a = randn(&mut r, m * k, 1.0);
    let w = randn(&mut r, cols * k, 0.3);
    let init = randn(&mut r, batch * t_total * ldc, 1.0);
    let (ta, tw) = (g.upload(&a, "a").unwrap(), g.upload(&w, "w").unwrap());
    let tc = g.upload(&init, "c").unwrap();
    let mut args = MatmulArgs::linear(&ta, &tw, None, &tc, m, cols, k);
    args.ldc = ldc;
    args.c_col_off = col_off;
    args.c_rows = RowMap::joint(n, t_total, off);
    args.accumulate = true;
    let d1 = g.matmul(&args).unwrap();
    g.run_async(&[&d1, &d1]).await.unwrap();
    let got = g.read_async(&tc).await.unwrap();
    let prod = matmul_ref(&a, &w, None, m, cols, k, Activation::None);
    let mut want = init.clone();
    for rr in 0..m {
        let row = (rr / n) * t_total + off + rr % n;
        for j in 0..cols {
            want[row * ldc + col_off + j] += 2.0 * prod[rr * cols + j];
        }
    }
    assert_close("joint accumulate", &got, &want, 2e-4);

    // Broadcast A row (every output row reads row 4 of a table).
    let table = randn(&mut r, 7 * k, 1.0);
    let tt = g.upload(&table, "table").unwrap();
    let out = g.zeros(3 * cols, "out").unwrap();
    let mut args = MatmulArgs::linear(&tt, &tw, None, &out, 3, cols, k);
    args.a_rows = RowMap::broadcast(4);
    let d = g.matmul(&args).unwrap();
    g.run_async(&[&d]).await.unwrap();
    let row4 = matmul_ref(&table[4 * k..5 * k], &w, None, 1, cols, k, Activation::None);
    let want: Vec<f32> = (0..3).flat_map(|_| row4.clone()).collect();
    assert_close("broadcast row", &g.read_async(&out).await.unwrap(), &want, 2e-4);
}

pub async fn matmul_zero_rows_is_a_no_op_and_bad_shapes_are_errors(g: &Gpu) {
    let a = g.zeros(0, "a").unwrap();
    let w = g.upload(&[1.0; 12], "w").unwrap();
    let c = g.upload(&[7.0; 4], "c").unwrap();
    let d = g.matmul(&MatmulArgs::linear(&a, &w, None, &c, 0, 4, 3)).unwrap();
    g.run_async(&[&d]).await.unwrap();
    assert_eq!(g.read_async(&c).await.unwrap(), vec![7.0; 4]);
    let e = g.matmul(&MatmulArgs::linear(&w, &w, None, &c, 2, 4, 3)).unwrap_err();
    assert!(matches!(e, GpuError::Shape { op: "matmul", .. }), "{e}");
}

pub async fn layer_norm_modulate_matches_cpu(g: &Gpu) {
    let mut r = rng(3);
    for &(rows, cols, tokens) in &[(7usize, 263usize, 3usize), (5, 512, 5), (1, 64, 1)] {
        let batches = rows.div_ceil(tokens);
        // Rows with a large offset: a one-pass E[x²] − E[x]² would lose the variance.
        let x: Vec<f32> = randn(&mut r, rows * cols, 1.0).iter().map(|v| v + 1000.0).collect();
        let stride = 6 * cols + 5;
        let modu = randn(&mut r, batches * stride, 1.0);
        let (shift_off, scale_off) = (cols, 4 * cols);
        let (tx, tm, ty) =
            (g.upload(&x, "x").unwrap(), g.upload(&modu, "m").unwrap(), g.zeros(rows * cols, "y").unwrap());
        let d = g.layer_norm_mod(&tx, &tm, &ty, rows, cols, tokens, stride, shift_off, scale_off, 1e-6).unwrap();
        g.run_async(&[&d]).await.unwrap();
        let mut want = vec![0f32; rows * cols];
        for i in 0..rows {
            let row = &x[i * cols..(i + 1) * cols];
            let mean = row.iter().map(|&v| v as f64).sum::<f64>() / cols as f64;
            let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / cols as f64;
            let b = i / tokens;
            for j in 0..cols {
                let nrm = (row[j] as f64 - mean) / (var + 1e-6).sqrt();
                want[i * cols + j] = (nrm * (1.0 + modu[b * stride + scale_off + j] as f64)
                    + modu[b * stride + shift_off + j] as f64) as f32;
            }
        }
        // The input's own f32 rounding at 1000 (6e-5) bounds the achievable accuracy.
        assert_close(&format!("layernorm {rows}x{cols}"), &g.read_async(&ty).await.unwrap(), &want, 1e-3);
    }
}

/// (batch, n, t_total, t_off, heads) of a stream inside a joint buffer.
const JOINT: (usize, usize, usize, usize, usize) = (2, 37, 50, 9, 3);

fn joint_index(b: usize, i: usize, h: usize, c: usize) -> usize {
    let (_, _, t_total, t_off, heads) = JOINT;
    ((b * t_total + t_off + i) * heads + h) * 64 + c
}

pub async fn rms_norm_heads_touches_only_its_stream(g: &Gpu) {
    let mut r = rng(4);
    let (batch, n, t_total, _, heads) = JOINT;
    let q = randn(&mut r, batch * t_total * heads * 64, 3.0);
    let w = randn(&mut r, 64, 1.0);
    let (tq, tw) = (g.upload(&q, "q").unwrap(), g.upload(&w, "w").unwrap());
    let d = g.rms_norm_heads(&tq, &tw, batch, n, t_total, JOINT.3, heads, 1e-6).unwrap();
    g.run_async(&[&d]).await.unwrap();
    let mut want = q.clone();
    for b in 0..batch {
        for i in 0..n {
            for h in 0..heads {
                let base = joint_index(b, i, h, 0);
                let ms = q[base..base + 64].iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / 64.0;
                for c in 0..64 {
                    want[base + c] = (q[base + c] as f64 / (ms + 1e-6).sqrt() * w[c] as f64) as f32;
                }
            }
        }
    }
    assert_close("rmsnorm", &g.read_async(&tq).await.unwrap(), &want, 1e-5);
}

fn rope_ref(x: &[f32], pos: usize, is_key: bool) -> Vec<f32> {
    // Straight from the design: θ_i = 10000^(−2i/64), ζ_i = (2i + 25.6)/89.6, c = 98.
    let mut out = vec![0f32; 64];
    for i in 0..32 {
        let theta = 10000f64.powf(-2.0 * i as f64 / 64.0);
        let zeta = (2.0 * i as f64 + 25.6) / 89.6;
        let e = (pos as f64 - 98.0) / 512.0;
        let s = if is_key { zeta.powf(-e) } else { zeta.powf(e) };
        let (sn, cs) = (pos as f64 * theta).sin_cos();
        let (x0, x1) = (x[2 * i] as f64, x[2 * i + 1] as f64);
        out[2 * i] = ((x0 * cs - x1 * sn) * s) as f32;
        out[2 * i + 1] = ((x1 * cs + x0 * sn) * s) as f32;
    }
    out
}

pub async fn rope_xpos_matches_design_formula_and_is_relative(g: &Gpu) {
    let mut r = rng(5);
    let (batch, n, t_total, t_off, heads) = JOINT;
    let table = g.upload(&rope_table(200, 98.0), "rope").unwrap();
    for is_key in [false, true] {
        let q = randn(&mut r, batch * t_total * heads * 64, 1.0);
        let tq = g.upload(&q, "q").unwrap();
        let d = g.rope(&tq, &table, batch, n, t_total, t_off, heads, is_key).unwrap();
        g.run_async(&[&d]).await.unwrap();
        let mut want = q.clone();
        for b in 0..batch {
            for i in 0..n {
                for h in 0..heads {
                    let base = joint_index(b, i, h, 0);
                    want[base..base + 64].copy_from_slice(&rope_ref(&q[base..base + 64], i, is_key));
                }
            }
        }
        assert_close(&format!("rope key={is_key}"), &g.read_async(&tq).await.unwrap(), &want, 1e-5);
    }
    // Relative: the score of (query at m, key at n) depends only on m − n.
    let qv = randn(&mut r, 64, 1.0);
    let kv = randn(&mut r, 64, 1.0);
    let big = 190;
    let mut qs = vec![0f32; big * 64];
    let mut ks = vec![0f32; big * 64];
    for p in 0..big {
        qs[p * 64..(p + 1) * 64].copy_from_slice(&qv);
        ks[p * 64..(p + 1) * 64].copy_from_slice(&kv);
    }
    let (tq, tk) = (g.upload(&qs, "q").unwrap(), g.upload(&ks, "k").unwrap());
    let dq = g.rope(&tq, &table, 1, big, big, 0, 1, false).unwrap();
    let dk = g.rope(&tk, &table, 1, big, big, 0, 1, true).unwrap();
    g.run_async(&[&dq, &dk]).await.unwrap();
    let (rq, rk) = (g.read_async(&tq).await.unwrap(), g.read_async(&tk).await.unwrap());
    let dot = |m: usize, n: usize| -> f32 { (0..64).map(|c| rq[m * 64 + c] * rk[n * 64 + c]).sum() };
    for (m, n, m2, n2) in [(10, 3, 150, 143), (0, 0, 180, 180), (5, 40, 120, 155)] {
        assert!((dot(m, n) - dot(m2, n2)).abs() < 1e-3, "score not relative: {} vs {}", dot(m, n), dot(m2, n2));
    }
}

pub async fn pos_add_adds_the_token_row_to_every_head(g: &Gpu) {
    let mut r = rng(6);
    let (batch, n, t_total, t_off, heads) = JOINT;
    let q = randn(&mut r, batch * t_total * heads * 64, 1.0);
    let table = randn(&mut r, 64 * 64, 1.0);
    let (tq, tt) = (g.upload(&q, "q").unwrap(), g.upload(&table, "t").unwrap());
    let d = g.pos_add(&tq, &tt, batch, n, t_total, t_off, heads).unwrap();
    g.run_async(&[&d]).await.unwrap();
    let mut want = q.clone();
    for b in 0..batch {
        for i in 0..n {
            for h in 0..heads {
                for c in 0..64 {
                    want[joint_index(b, i, h, c)] += table[i * 64 + c];
                }
            }
        }
    }
    assert_close("pos_add", &g.read_async(&tq).await.unwrap(), &want, 1e-6);
    let small = g.upload(&table[..10 * 64], "small").unwrap();
    assert!(
        g.pos_add(&tq, &small, batch, n, t_total, t_off, heads).is_err(),
        "table shorter than the stream must be refused"
    );
}

#[allow(clippy::too_many_arguments)]
fn attention_ref(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    valid: &[f32],
    batch: usize,
    t: usize,
    heads: usize,
    scale: f64,
) -> Vec<f32> {
    let mut o = vec![0f32; batch * t * heads * 64];
    let at = |b: usize, i: usize, h: usize| ((b * t + i) * heads + h) * 64;
    for b in 0..batch {
        for h in 0..heads {
            for i in 0..t {
                let allowed: Vec<bool> =
                    (0..t).map(|j| (valid[b * t + i] > 0.5 && valid[b * t + j] > 0.5) || i == j).collect();
                let s: Vec<f64> = (0..t)
                    .map(|j| {
                        (0..64).map(|c| q[at(b, i, h) + c] as f64 * k[at(b, j, h) + c] as f64).sum::<f64>() * scale
                    })
                    .collect();
                let mx = (0..t).filter(|&j| allowed[j]).map(|j| s[j]).fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = (0..t).map(|j| if allowed[j] { (s[j] - mx).exp() } else { 0.0 }).collect();
                let z: f64 = e.iter().sum();
                for c in 0..64 {
                    o[at(b, i, h) + c] = ((0..t).map(|j| e[j] * v[at(b, j, h) + c] as f64).sum::<f64>() / z) as f32;
                }
            }
        }
    }
    o
}

pub async fn attention_masked_keys_and_odd_lengths(g: &Gpu) {
    let mut r = rng(7);
    for &(batch, t, heads) in &[(2, 70, 2), (1, 1, 1), (3, 17, 1)] {
        let len = batch * t * heads * 64;
        let (q, k, v) = (randn(&mut r, len, 1.0), randn(&mut r, len, 1.0), randn(&mut r, len, 1.0));
        // Roughly a third of the tokens padded; batch item 0 keeps token 0 valid.
        let valid: Vec<f32> =
            (0..batch * t).map(|i| if i % t == 0 || (i * 7919) % 3 != 0 { 1.0 } else { 0.0 }).collect();
        let ts = [&q, &k, &v].map(|x| g.upload(x, "qkv").unwrap());
        let tv = g.upload(&valid, "valid").unwrap();
        let to = g.zeros(len, "o").unwrap();
        let d = g.attention(&ts[0], &ts[1], &ts[2], &tv, &to, batch, t, heads, 0, t, 0.125).unwrap();
        g.run_async(&[&d]).await.unwrap();
        let got = g.read_async(&to).await.unwrap();
        assert_close(
            &format!("attention {batch}x{t}x{heads}"),
            &got,
            &attention_ref(&q, &k, &v, &valid, batch, t, heads, 0.125),
            2e-5,
        );
        // A padded query sees only itself: its output is its own value row.
        for b in 0..batch {
            for i in 0..t {
                if valid[b * t + i] < 0.5 {
                    let base = ((b * t + i) * heads) * 64;
                    assert_close("padded row = own value", &got[base..base + 64], &v[base..base + 64], 1e-6);
                }
            }
        }
    }
}

pub async fn attention_is_stable_for_huge_logits_and_honours_the_query_range(g: &Gpu) {
    let mut r = rng(8);
    let (batch, t, heads) = (2, 45, 2);
    let len = batch * t * heads * 64;
    // |q·k| reaches ~1e4: exp without max-subtraction overflows f32.
    let q = randn(&mut r, len, 30.0);
    let k = randn(&mut r, len, 30.0);
    let v = randn(&mut r, len, 1.0);
    let valid = vec![1.0f32; batch * t];
    let ts = [&q, &k, &v].map(|x| g.upload(x, "qkv").unwrap());
    let tv = g.upload(&valid, "valid").unwrap();
    let sentinel = vec![-5.0f32; len];
    let to = g.upload(&sentinel, "o").unwrap();
    let (q_off, q_count) = (11, 20);
    let d = g.attention(&ts[0], &ts[1], &ts[2], &tv, &to, batch, t, heads, q_off, q_count, 1.0).unwrap();
    g.run_async(&[&d]).await.unwrap();
    let got = g.read_async(&to).await.unwrap();
    let want = attention_ref(&q, &k, &v, &valid, batch, t, heads, 1.0);
    let max_logit =
        (0..t).map(|j| (0..64).map(|c| q[c] * k[j * heads * 64 + c]).sum::<f32>().abs()).fold(0f32, f32::max);
    assert!(max_logit > 2000.0, "test needs huge logits, got {max_logit}");
    for b in 0..batch {
        for i in 0..t {
            for h in 0..heads {
                let base = ((b * t + i) * heads + h) * 64;
                let (gs, ws) = (&got[base..base + 64], &want[base..base + 64]);
                if (q_off..q_off + q_count).contains(&i) {
                    assert_close("huge logits", gs, ws, 1e-4);
                } else {
                    assert!(gs.iter().all(|&x| x == -5.0), "query {i} outside the range was written");
                }
            }
        }
    }
    // Zero queries: nothing dispatched, nothing written.
    let d0 = g.attention(&ts[0], &ts[1], &ts[2], &tv, &to, batch, t, heads, t, 0, 1.0).unwrap();
    g.run_async(&[&d0]).await.unwrap();
    assert_eq!(g.read_async(&to).await.unwrap(), got);
}

pub async fn attention_with_a_zero_length_stream_equals_attention_without_it(g: &Gpu) {
    // A present-but-masked stream of length 0 (all its tokens invalid) must not change the
    // output of the others: joint [a (valid), s (masked)] vs [a] alone.
    let mut r = rng(9);
    let (na, ns, heads) = (13, 6, 1);
    let t = na + ns;
    let (q, k, v) = (randn(&mut r, t * 64, 2.0), randn(&mut r, t * 64, 2.0), randn(&mut r, t * 64, 1.0));
    let mut valid = vec![1.0f32; t];
    valid[na..].iter_mut().for_each(|x| *x = 0.0);
    let joint = attend(g, &q, &k, &v, &valid, t, heads).await;
    let alone = attend(g, &q[..na * 64], &k[..na * 64], &v[..na * 64], &valid[..na], na, heads).await;
    assert_close("masked stream has no effect", &joint[..na * 64], &alone, 1e-6);
}

pub async fn gelu_and_silu_match_cpu_and_stay_finite(g: &Gpu) {
    let mut r = rng(10);
    let mut x = randn(&mut r, 1000, 6.0);
    x.extend_from_slice(&[0.0, -0.0, 100.0, -100.0, 1e4, -1e4, 88.0, -88.0]);
    let tx = g.upload(&x, "x").unwrap();
    for silu in [false, true] {
        let ty = g.zeros(x.len(), "y").unwrap();
        let d = if silu { g.silu(&tx, &ty, x.len()) } else { g.gelu(&tx, &ty, x.len()) }.unwrap();
        g.run_async(&[&d]).await.unwrap();
        let want: Vec<f32> =
            x.iter().map(|&v| if silu { silu_ref(v as f64) } else { gelu_ref(v as f64) } as f32).collect();
        let got = g.read_async(&ty).await.unwrap();
        for (i, (a, b)) in got.iter().zip(&want).enumerate() {
            assert!(a.is_finite(), "non-finite at {}", x[i]);
            assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "silu={silu} x={} got {a} want {b}", x[i]);
        }
    }
}

pub async fn gated_residual_with_and_without_gate(g: &Gpu) {
    let mut r = rng(11);
    let (rows, cols, tokens, stride, off) = (9, 70, 4, 300, 130);
    let x = randn(&mut r, rows * cols, 1.0);
    let y = randn(&mut r, rows * cols, 1.0);
    let m = randn(&mut r, rows.div_ceil(tokens) * stride, 1.0);
    let (tx, ty, tm) = (g.upload(&x, "x").unwrap(), g.upload(&y, "y").unwrap(), g.upload(&m, "m").unwrap());
    let d = g.gated_residual(&tx, &ty, Some((&tm, stride, off)), rows, cols, tokens).unwrap();
    let d2 = g.gated_residual(&tx, &ty, None, rows, cols, tokens).unwrap();
    g.run_async(&[&d, &d2]).await.unwrap();
    let want: Vec<f32> = (0..rows * cols)
        .map(|i| {
            let (rr, c) = (i / cols, i % cols);
            x[i] + m[(rr / tokens) * stride + off + c] * y[i] + y[i]
        })
        .collect();
    assert_close("gated residual", &g.read_async(&tx).await.unwrap(), &want, 1e-5);
    assert!(g.gated_residual(&tx, &ty, Some((&tm, stride, stride)), rows, cols, tokens).is_err());
}

pub async fn cfg_combine_and_euler_step_for_one_two_three_passes(g: &Gpu) {
    let mut r = rng(12);
    let cols = 263;
    let frames = 197;
    let len = frames * cols;
    let (ls, lc, dt) = (1.5f32, 2.5f32, 0.02f32);
    // Frames 190.. are padding / invalid: their model input must be zero, the state still moves.
    let mask: Vec<f32> = (0..frames).map(|f| if f < 190 { 1.0 } else { 0.0 }).collect();
    let tm = g.upload(&mask, "mask").unwrap();
    for passes in 1..=3usize {
        let v = randn(&mut r, passes * len, 1.0);
        let x = randn(&mut r, len, 1.0);
        let (tv, tx, tin) =
            (g.upload(&v, "v").unwrap(), g.upload(&x, "x").unwrap(), g.upload(&vec![9.0; passes * len], "in").unwrap());
        let d = g.cfg_euler(&tv, &tm, &tx, &tin, len, cols, passes, ls, lc, dt).unwrap();
        g.run_async(&[&d]).await.unwrap();
        let want: Vec<f32> = (0..len)
            .map(|i| {
                let gv = match passes {
                    1 => v[i],
                    2 => v[i] + lc * (v[len + i] - v[i]),
                    _ => v[i] + ls * (v[len + i] - v[i]) + lc * (v[2 * len + i] - v[len + i]),
                };
                x[i] - dt * gv
            })
            .collect();
        assert_close(&format!("cfg {passes}"), &g.read_async(&tx).await.unwrap(), &want, 1e-5);
        let xin = g.read_async(&tin).await.unwrap();
        let masked: Vec<f32> = want.iter().enumerate().map(|(i, w)| w * mask[i / cols]).collect();
        for p in 0..passes {
            assert_close("every pass gets the new masked state", &xin[p * len..(p + 1) * len], &masked, 1e-5);
        }
    }
    let t = g.zeros(8, "t").unwrap();
    assert!(g.cfg_euler(&t, &t, &t, &t, 2, 1, 4, 1.0, 1.0, 0.1).is_err(), "4 passes must be refused");
    assert!(g.cfg_euler(&t, &t, &t, &t, 3, 2, 1, 1.0, 1.0, 0.1).is_err(), "len not a multiple of cols");
}

pub async fn normalise_then_denormalise_round_trips(g: &Gpu) {
    let mut r = rng(13);
    let (rows, cols) = (31, 263);
    let x = randn(&mut r, rows * cols, 3.0);
    let mean = randn(&mut r, cols, 1.0);
    let std: Vec<f32> = randn(&mut r, cols, 1.0).iter().map(|v| v.abs() + 0.1).collect();
    let (tx, tm, ts) = (g.upload(&x, "x").unwrap(), g.upload(&mean, "m").unwrap(), g.upload(&std, "s").unwrap());
    let dn = g.normalize(&tx, &tm, &ts, rows, cols, false).unwrap();
    g.run_async(&[&dn]).await.unwrap();
    let want: Vec<f32> = (0..rows * cols).map(|i| (x[i] - mean[i % cols]) / std[i % cols]).collect();
    assert_close("normalise", &g.read_async(&tx).await.unwrap(), &want, 1e-5);
    let dd = g.normalize(&tx, &tm, &ts, rows, cols, true).unwrap();
    g.run_async(&[&dd]).await.unwrap();
    assert_close("round trip", &g.read_async(&tx).await.unwrap(), &x, 1e-5);
}

pub async fn adapter_is_reported(g: &Gpu) {
    let a = g.adapter();
    assert!(!a.name.is_empty());
    note!("adapter: {a}");
    assert!(g.allocated_bytes() == 0);
    let _t = g.zeros(1000, "t").unwrap();
    assert_eq!(g.allocated_bytes(), 4000);
}

pub async fn data_velocity_per_row_and_shared_sigma(g: &Gpu) {
    let mut r = rng(14);
    let (item, rows) = (263 * 3, 4);
    let len = item * rows;
    let y = randn(&mut r, len, 1.0);
    let sigma = vec![0.9f32, 0.01, 0.5, 0.0];
    let (ty, ts) = (g.upload(&y, "y").unwrap(), g.upload(&sigma, "s").unwrap());
    // Per-row sigma, x with one row per batch row.
    let x = randn(&mut r, len, 1.0);
    let tx = g.upload(&x, "x").unwrap();
    let d = g.data_velocity(&tx, &ts, &ty, len, len, item, true, 0.02).unwrap();
    g.run_async(&[&d]).await.unwrap();
    let want: Vec<f32> = (0..len).map(|i| (x[i] - y[i]) / sigma[i / item].max(0.02)).collect();
    assert_close("per-row sigma", &g.read_async(&ty).await.unwrap(), &want, 1e-5);
    // One state shared by two passes, one sigma for all rows.
    let ty = g.upload(&y, "y").unwrap();
    let xs = randn(&mut r, len / 2, 1.0);
    let txs = g.upload(&xs, "x").unwrap();
    let d = g.data_velocity(&txs, &ts, &ty, len, len / 2, item, false, 0.02).unwrap();
    g.run_async(&[&d]).await.unwrap();
    let want: Vec<f32> = (0..len).map(|i| (xs[i % (len / 2)] - y[i]) / 0.9).collect();
    assert_close("shared sigma", &g.read_async(&ty).await.unwrap(), &want, 1e-5);
    assert!(g.data_velocity(&txs, &ts, &ty, len, len / 2 + 1, item, false, 0.02).is_err());
}

async fn attend(g: &Gpu, q: &[f32], k: &[f32], v: &[f32], valid: &[f32], t: usize, heads: usize) -> Vec<f32> {
    let ts = [q, k, v].map(|x| g.upload(x, "qkv").unwrap());
    let tv = g.upload(valid, "valid").unwrap();
    let to = g.zeros(t * 64, "o").unwrap();
    let d = g.attention(&ts[0], &ts[1], &ts[2], &tv, &to, 1, t, heads, 0, t, 0.125).unwrap();
    g.run_async(&[&d]).await.unwrap();
    g.read_async(&to).await.unwrap()
}
