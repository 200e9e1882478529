//! The dispatch plan: one forward pass of the MFT recorded as a list of dispatches over
//! buffers allocated for one batch, in the order of `mft::Mft::forward`.

use candle_core::{Device, Tensor};
use mft::model::Stream;
use mft::{Prediction, DATA_SIGMA_MIN, HEAD_DIM, TIMESTEP_DIM};

use super::prepare::Prepared;
use super::sample::StepState;
use super::weights::Lin;
use super::{from_candle, from_mft, model_err, tensor_vec, GpuMft};
use crate::kernels::{rope_table, Activation, Dispatch, MatmulArgs, RowMap};
use crate::{GpuTensor, Result};

const LN_EPS: f32 = 1e-6;
const QK_EPS: f32 = 1e-6;

/// One recorded forward (and optionally sampler) graph with its buffers.
pub(super) struct Plan {
    pub(super) dispatches: Vec<Dispatch>,
    /// Row(s) of φ(1000σ) read by the first time Linear: (nb, 256) for a forward, (1, 256) when
    /// sampling (refreshed from `phi_table` before every step).
    pub(super) phi: GpuTensor,
    /// Target input (nb, ntok·fpt·C).
    pub(super) x_in: GpuTensor,
    /// Velocity (nb, ntok·fpt·C).
    pub(super) v: GpuTensor,
    /// Bytes of the activation buffers.
    pub(super) bytes: u64,
    pub(super) _keep: Vec<GpuTensor>,
}

impl GpuMft {
    /// Records a forward pass for prepared inputs. With `sampling`, the time Linear reads a
    /// single φ row (refreshed per step) instead of one row per batch item.
    pub(super) fn plan(&self, p: &Prepared, sampling: Option<&StepState>) -> Result<Plan> {
        let g = &self.gpu;
        let cfg = &self.cfg;
        let (d, h, nb) = (cfg.d_model, cfg.n_heads, p.nb);
        let fpt = cfg.frames_per_token;
        let ff = cfg.ff_mult * d;
        let before = g.allocated_bytes();
        let mut ds: Vec<Dispatch> = Vec::new();
        let mut keep: Vec<GpuTensor> = Vec::new();

        // Streams in Stream::ALL order: (kind, tokens, offset in the joint sequence).
        let mut layout = vec![(Stream::Target, p.ntok, 0usize)];
        let mut off = p.ntok;
        for s in &p.streams {
            layout.push((s.kind, s.tokens, off));
            off += s.tokens;
        }
        let t_total = off;
        // Token validity of the joint sequence (nb, t_total).
        let mut valid = vec![0f32; nb * t_total];
        for b in 0..nb {
            for tk in 0..p.ntok {
                let any = (0..fpt).any(|f| p.frame_mask[(b * p.ntok + tk) * fpt + f] != 0.0);
                valid[b * t_total + tk] = any as u8 as f32;
            }
            for (si, s) in p.streams.iter().enumerate() {
                let (o, n) = (layout[si + 1].2, s.tokens);
                valid[b * t_total + o..b * t_total + o + n].copy_from_slice(&s.valid[b * n..(b + 1) * n]);
            }
        }
        let valid = g.upload(&valid, "valid")?;
        let max_rot = layout.iter().filter(|l| is_rotary(l.0)).map(|l| l.1).max().unwrap_or(1);
        let rope = g.upload(&rope_table(max_rot, cfg.xpos_centre as f64), "rope")?;

        // Conditioning c = MLP_t(φ) + MLP_i(ι).
        let phi = if sampling.is_some() {
            g.zeros(TIMESTEP_DIM, "phi")?
        } else {
            let tau =
                Tensor::from_vec(p.sigma.clone(), nb, &Device::Cpu).and_then(|s| s * 1000.0).map_err(from_candle)?;
            let phi = mft::ops::timestep_features(&tau, TIMESTEP_DIM).map_err(from_mft)?;
            g.upload(&tensor_vec(&phi)?, "phi")?
        };
        let instr = g.upload(&p.instruction, "instruction")?;
        let t1 = g.zeros(nb * d, "t1")?;
        let c = g.zeros(nb * d, "c")?;
        let ci = g.zeros(nb * d, "c_instr")?;
        let sc = g.zeros(nb * d, "silu_c")?;
        let mut a = lin_args(&self.time_l1, &phi, &t1, nb);
        a.act = Activation::Silu;
        if sampling.is_some() {
            a.a_rows = RowMap::broadcast(0);
        }
        ds.push(g.matmul(&a)?);
        ds.push(g.matmul(&lin_args(&self.time_l2, &t1, &c, nb))?);
        // The instruction part is constant across steps but cheap; recomputing it keeps the
        // recorded step self-contained.
        let i1 = g.zeros(nb * d, "i1")?;
        let mut a = lin_args(&self.instr_l1, &instr, &i1, nb);
        a.act = Activation::Silu;
        ds.push(g.matmul(&a)?);
        ds.push(g.matmul(&lin_args(&self.instr_l2, &i1, &ci, nb))?);
        ds.push(g.gated_residual(&c, &ci, None, nb, d, 1)?);
        // Pooled text: c += W_p · mean(text tokens) (`mft::model::pooled_text`).
        if let (Some(w), Some(pooled)) = (&self.pool_text, &p.pooled_text) {
            let pt = g.upload(pooled, "pooled_text")?;
            let cp = g.zeros(nb * d, "c_text")?;
            ds.push(g.matmul(&MatmulArgs::linear(&pt, w, None, &cp, nb, d, cfg.text_dim))?);
            ds.push(g.gated_residual(&c, &cp, None, nb, d, 1)?);
            keep.extend([pt, cp]);
        }
        ds.push(g.silu(&c, &sc, nb * d)?);

        // Input embeddings into per-stream residual buffers (nb·n, d).
        let x_in = g.upload(&p.target, "x_in")?;
        let mut xs: Vec<GpuTensor> = Vec::new();
        let mut inputs: Vec<GpuTensor> = Vec::new();
        for (si, &(kind, n, _)) in layout.iter().enumerate() {
            let x = g.zeros(nb * n * d, "residual")?;
            let src = if si == 0 {
                &x_in
            } else {
                inputs.push(g.upload(&p.streams[si - 1].values, "stream input")?);
                inputs.last().unwrap()
            };
            ds.push(g.matmul(&lin_args(&self.embed[kind as usize], src, &x, nb * n))?);
            xs.push(x);
        }
        // Time-aligned hint: each target token += W_a · (its frames' hint); the hint stream has
        // the target's token count.
        if let (Some(w), Some(hi)) = (&self.align_hint, layout.iter().position(|l| l.0 == Stream::Hint)) {
            let rows = nb * p.ntok;
            let add = g.zeros(rows * d, "aligned_hint")?;
            ds.push(g.matmul(&MatmulArgs::linear(&inputs[hi - 1], w, None, &add, rows, d, cfg.hint_dim * fpt))?);
            ds.push(g.gated_residual(&xs[0], &add, None, rows, d, p.ntok)?);
            keep.push(add);
        }
        let max_rows = layout.iter().map(|l| nb * l.1).max().unwrap();
        let z = g.zeros(max_rows * d, "z")?;
        let y = g.zeros(max_rows * d, "y")?;
        let hid = g.zeros(max_rows * ff, "ff_hidden")?;
        let (q, k, v, o) = (
            g.zeros(nb * t_total * d, "q")?,
            g.zeros(nb * t_total * d, "k")?,
            g.zeros(nb * t_total * d, "v")?,
            g.zeros(nb * t_total * d, "o")?,
        );
        let mods: Vec<GpuTensor> = layout.iter().map(|_| g.zeros(nb * 6 * d, "modulation")).collect::<Result<_>>()?;

        for (bi, block) in self.blocks.iter().enumerate() {
            let last = bi + 1 == self.blocks.len();
            for (si, &(kind, n, off)) in layout.iter().enumerate() {
                let path = &block.paths[kind as usize];
                let rows = nb * n;
                let m = &mods[si];
                let mw = path.modulation.out;
                ds.push(g.matmul(&lin_args(&path.modulation, &sc, m, nb))?);
                // Full: (shift1, scale1, …); pre-only: (scale, shift).
                let (shift_off, scale_off) = if path.post.is_some() { (0, d) } else { (d, 0) };
                ds.push(g.layer_norm_mod(&xs[si], m, &z, rows, d, n, mw, shift_off, scale_off, LN_EPS)?);
                let joint = RowMap::joint(n, t_total, off);
                let mut proj = |lin: &Lin, dst: &GpuTensor| -> Result<()> {
                    let mut a = lin_args(lin, &z, dst, rows);
                    a.c_rows = joint;
                    ds.push(g.matmul(&a)?);
                    Ok(())
                };
                if let Some(ql) = &path.q {
                    proj(ql, &q)?;
                }
                proj(&path.k, &k)?;
                proj(&path.v, &v)?;
                if let Some(nq) = &path.norm_q {
                    ds.push(g.rms_norm_heads(&q, nq, nb, n, t_total, off, h, QK_EPS)?);
                }
                ds.push(g.rms_norm_heads(&k, &path.norm_k, nb, n, t_total, off, h, QK_EPS)?);
                let has_q = path.q.is_some();
                match kind {
                    Stream::Target | Stream::Source | Stream::Hint => {
                        ds.push(g.rope(&k, &rope, nb, n, t_total, off, h, true)?);
                        if has_q {
                            ds.push(g.rope(&q, &rope, nb, n, t_total, off, h, false)?);
                        }
                    }
                    Stream::Text | Stream::Style => {
                        let (tk, tq) = if kind == Stream::Text {
                            (&block.text_k, &block.text_q)
                        } else {
                            (&block.style_k, &block.style_q)
                        };
                        ds.push(g.pos_add(&k, tk, nb, n, t_total, off, h)?);
                        if has_q {
                            let tq = tq.as_ref().ok_or_else(|| model_err("query position table missing"))?;
                            ds.push(g.pos_add(&q, tq, nb, n, t_total, off, h)?);
                        }
                    }
                }
            }
            // Joint attention; in the last block only the target's queries are needed.
            let q_count = if last { p.ntok } else { t_total };
            ds.push(g.attention(&q, &k, &v, &valid, &o, nb, t_total, h, 0, q_count, 1.0 / (HEAD_DIM as f32).sqrt())?);
            for (si, &(kind, n, off)) in layout.iter().enumerate() {
                let path = &block.paths[kind as usize];
                let Some((out, ff1, ff2)) = &path.post else { continue };
                let rows = nb * n;
                let m = &mods[si];
                let mw = 6 * d;
                let mut a = lin_args(out, &o, &y, rows);
                a.a_rows = RowMap::joint(n, t_total, off);
                ds.push(g.matmul(&a)?);
                ds.push(g.gated_residual(&xs[si], &y, Some((m, mw, 2 * d)), rows, d, n)?);
                ds.push(g.layer_norm_mod(&xs[si], m, &z, rows, d, n, mw, 3 * d, 4 * d, LN_EPS)?);
                let mut a = lin_args(ff1, &z, &hid, rows);
                a.act = Activation::GeluTanh;
                ds.push(g.matmul(&a)?);
                ds.push(g.matmul(&lin_args(ff2, &hid, &y, rows))?);
                ds.push(g.gated_residual(&xs[si], &y, Some((m, mw, 5 * d)), rows, d, n)?);
            }
        }
        // Output head: (scale, shift) = Linear(SiLU(c)); v̂ = Linear(LN(X)(1 + scale) + shift).
        let m = &mods[0];
        ds.push(g.matmul(&lin_args(&self.head_mod, &sc, m, nb))?);
        ds.push(g.layer_norm_mod(&xs[0], m, &z, nb * p.ntok, d, p.ntok, 2 * d, d, 0, LN_EPS)?);
        let vout = g.zeros(nb * p.ntok * fpt * cfg.feature_dim, "velocity")?;
        ds.push(g.matmul(&lin_args(&self.head_out, &z, &vout, nb * p.ntok))?);
        if cfg.prediction == Prediction::Data {
            // v̂ = (x_σ − x̂_0) / max(σ, DATA_SIGMA_MIN).
            let item = p.ntok * fpt * cfg.feature_dim;
            let len = nb * item;
            let smin = DATA_SIGMA_MIN as f32;
            match sampling {
                Some(st) => ds.push(g.data_velocity(st.x, st.sigma, &vout, len, st.x.len(), item, false, smin)?),
                None => {
                    let raw = g.upload(&p.target_raw, "target_raw")?;
                    let sig = g.upload(&p.sigma, "sigma")?;
                    ds.push(g.data_velocity(&raw, &sig, &vout, len, len, item, true, smin)?);
                    keep.extend([raw, sig]);
                }
            }
        }

        keep.extend([valid, rope, instr, t1, c, ci, sc, i1, z, y, hid, q, k, v, o]);
        keep.extend(xs);
        keep.extend(inputs);
        keep.extend(mods);
        let bytes = g.allocated_bytes() - before;
        Ok(Plan { dispatches: ds, phi, x_in, v: vout, bytes, _keep: keep })
    }
}

fn is_rotary(s: Stream) -> bool {
    matches!(s, Stream::Target | Stream::Source | Stream::Hint)
}

fn lin_args<'a>(l: &'a Lin, a: &'a GpuTensor, c: &'a GpuTensor, m: usize) -> MatmulArgs<'a> {
    MatmulArgs::linear(a, &l.w, Some(&l.b), c, m, l.out, l.inp)
}
