//! The dispatch plan: one forward pass of the MFT recorded as a list of dispatches over
//! buffers allocated for one batch, step by step in the order of `mft::Mft::forward`.

use candle_core::{Device, Tensor};
use mft::model::Stream;
use mft::{Prediction, DATA_SIGMA_MIN, HEAD_DIM, TIMESTEP_DIM};

use super::prepare::Prepared;
use super::sample::StepState;
use super::weights::{Block, Lin, StreamPath};
use super::{from_candle, from_mft, model_err, tensor_vec, GpuMft};
use crate::kernels::{rope_table, Activation, Dispatch, MatmulArgs, RowMap};
use crate::{Gpu, GpuTensor, Result};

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
    /// single φ row (refreshed per step) instead of one row per batch item, and a data head's
    /// velocity is taken from the sampler's state x_σ and σ.
    ///
    /// The steps follow `mft::Mft::forward`, except that the joint sequence's token validity
    /// (the attention mask) and rotary table, which the candle model builds after the tokens,
    /// are uploaded first.
    pub(super) fn plan(&self, p: &Prepared, sampling: Option<&StepState>) -> Result<Plan> {
        let before = self.gpu.allocated_bytes();
        let mut r =
            Recorder { m: self, g: &self.gpu, p, d: self.cfg.d_model, nb: p.nb, ds: Vec::new(), keep: Vec::new() };
        let joint = r.joint_sequence()?;
        let phi = r.timestep_features(sampling.is_some())?;
        let silu_c = r.conditioning(&phi, sampling.is_some())?;
        let (x_in, xs) = r.embeddings(&joint)?;
        let b = r.block_buffers(&joint, xs)?;
        for (i, block) in self.blocks.iter().enumerate() {
            r.block(&joint, &b, &silu_c, block, i + 1 == self.blocks.len())?;
        }
        let v = r.final_layer(&b, &silu_c)?;
        if self.cfg.prediction == Prediction::Data {
            r.data_velocity(&v, sampling)?;
        }
        r.keep.extend([joint.valid, joint.rope, silu_c, b.z, b.y, b.hid, b.q, b.k, b.v, b.o]);
        r.keep.extend(b.xs);
        r.keep.extend(b.mods);
        let bytes = self.gpu.allocated_bytes() - before;
        Ok(Plan { dispatches: r.ds, phi, x_in, v, bytes, _keep: r.keep })
    }
}

/// One stream's span of the joint sequence.
#[derive(Clone, Copy)]
struct Segment {
    kind: Stream,
    /// Tokens per batch row.
    tokens: usize,
    /// Its first token in the joint sequence.
    offset: usize,
}

/// The joint sequence: the streams in `Stream::ALL` order (the target first) and what the
/// attention of every block reads.
struct Joint {
    segments: Vec<Segment>,
    /// Tokens per batch row.
    total: usize,
    /// Token validity (nb, total).
    valid: GpuTensor,
    /// Rotary table for the longest rotary stream.
    rope: GpuTensor,
}

/// The residual streams and the scratch buffers all blocks share.
struct Buffers {
    /// Residual stream per segment (nb·tokens, d).
    xs: Vec<GpuTensor>,
    /// Modulation chunks per segment (nb, 6d; 2d used by a pre-only path and the final layer).
    mods: Vec<GpuTensor>,
    /// Modulated LN output z and a Linear's output y (rows of the longest stream, d); the MLP's
    /// hidden layer (same rows, ff).
    z: GpuTensor,
    y: GpuTensor,
    hid: GpuTensor,
    /// Queries, keys, values and attention output of the joint sequence (nb·total, d).
    q: GpuTensor,
    k: GpuTensor,
    v: GpuTensor,
    o: GpuTensor,
}

/// Records the dispatches of one forward; `keep` holds the buffers only dispatches refer to.
struct Recorder<'a> {
    m: &'a GpuMft,
    g: &'a Gpu,
    p: &'a Prepared,
    /// Model width and batch rows.
    d: usize,
    nb: usize,
    ds: Vec<Dispatch>,
    keep: Vec<GpuTensor>,
}

impl Recorder<'_> {
    /// The joint sequence's layout, token validity and rotary table.
    fn joint_sequence(&mut self) -> Result<Joint> {
        let (p, nb) = (self.p, self.nb);
        let fpt = self.m.cfg.frames_per_token;
        let mut segments = vec![Segment { kind: Stream::Target, tokens: p.ntok, offset: 0 }];
        let mut total = p.ntok;
        for s in &p.streams {
            segments.push(Segment { kind: s.kind, tokens: s.tokens, offset: total });
            total += s.tokens;
        }
        let mut valid = vec![0f32; nb * total];
        for b in 0..nb {
            for tk in 0..p.ntok {
                let any = (0..fpt).any(|f| p.frame_mask[(b * p.ntok + tk) * fpt + f] != 0.0);
                valid[b * total + tk] = any as u8 as f32;
            }
            for (seg, s) in segments[1..].iter().zip(&p.streams) {
                let (o, n) = (seg.offset, s.tokens);
                valid[b * total + o..b * total + o + n].copy_from_slice(&s.valid[b * n..(b + 1) * n]);
            }
        }
        let valid = self.g.upload(&valid, "valid")?;
        let max_rot = segments.iter().filter(|s| is_rotary(s.kind)).map(|s| s.tokens).max().unwrap_or(1);
        let rope = self.g.upload(&rope_table(max_rot, self.m.cfg.xpos_centre as f64), "rope")?;
        Ok(Joint { segments, total, valid, rope })
    }

    /// φ(1000σ): one zero row refreshed per step when sampling, else one row per batch item.
    fn timestep_features(&mut self, sampling: bool) -> Result<GpuTensor> {
        if sampling {
            return self.g.zeros(TIMESTEP_DIM, "phi");
        }
        let tau = Tensor::from_vec(self.p.sigma.clone(), self.nb, &Device::Cpu)
            .and_then(|s| s * 1000.0)
            .map_err(from_candle)?;
        let phi = mft::ops::timestep_features(&tau, TIMESTEP_DIM).map_err(from_mft)?;
        self.g.upload(&tensor_vec(&phi)?, "phi")
    }

    /// Conditioning c = MLP_t(φ) + MLP_i(ι) [+ W_p · pooled text]; returns SiLU(c) (nb, d).
    fn conditioning(&mut self, phi: &GpuTensor, sampling: bool) -> Result<GpuTensor> {
        let (g, m, nb, d) = (self.g, self.m, self.nb, self.d);
        let instr = g.upload(&self.p.instruction, "instruction")?;
        let t1 = g.zeros(nb * d, "t1")?;
        let c = g.zeros(nb * d, "c")?;
        let ci = g.zeros(nb * d, "c_instr")?;
        let sc = g.zeros(nb * d, "silu_c")?;
        let mut a = lin_args(&m.time_l1, phi, &t1, nb);
        a.act = Activation::Silu;
        if sampling {
            a.a_rows = RowMap::broadcast(0);
        }
        self.ds.push(g.matmul(&a)?);
        self.ds.push(g.matmul(&lin_args(&m.time_l2, &t1, &c, nb))?);
        // The instruction part is constant across steps but cheap; recomputing it keeps the
        // recorded step self-contained.
        let i1 = g.zeros(nb * d, "i1")?;
        let mut a = lin_args(&m.instr_l1, &instr, &i1, nb);
        a.act = Activation::Silu;
        self.ds.push(g.matmul(&a)?);
        self.ds.push(g.matmul(&lin_args(&m.instr_l2, &i1, &ci, nb))?);
        self.ds.push(g.gated_residual(&c, &ci, None, nb, d, 1)?);
        self.pooled_text(&c)?;
        self.ds.push(g.silu(&c, &sc, nb * d)?);
        self.keep.extend([instr, t1, c, ci, i1]);
        Ok(sc)
    }

    /// Pooled text: c += W_p · mean(text tokens) (`mft::model::pooled_text`), when the model
    /// has it and the text stream is present.
    fn pooled_text(&mut self, c: &GpuTensor) -> Result<()> {
        let (g, nb, d) = (self.g, self.nb, self.d);
        let (Some(w), Some(pooled)) = (&self.m.pool_text, &self.p.pooled_text) else { return Ok(()) };
        let pt = g.upload(pooled, "pooled_text")?;
        let cp = g.zeros(nb * d, "c_text")?;
        self.ds.push(g.matmul(&MatmulArgs::linear(&pt, w, None, &cp, nb, d, self.m.cfg.text_dim))?);
        self.ds.push(g.gated_residual(c, &cp, None, nb, d, 1)?);
        self.keep.extend([pt, cp]);
        Ok(())
    }

    /// Input embeddings of every stream into its residual buffer (nb·tokens, d), then the
    /// aligned hint; returns the target's input buffer and the residual streams.
    fn embeddings(&mut self, joint: &Joint) -> Result<(GpuTensor, Vec<GpuTensor>)> {
        let (g, p, nb, d) = (self.g, self.p, self.nb, self.d);
        let x_in = g.upload(&p.target, "x_in")?;
        let mut xs: Vec<GpuTensor> = Vec::new();
        let mut inputs: Vec<GpuTensor> = Vec::new();
        for (si, seg) in joint.segments.iter().enumerate() {
            let x = g.zeros(nb * seg.tokens * d, "residual")?;
            let src = if si == 0 {
                &x_in
            } else {
                inputs.push(g.upload(&p.streams[si - 1].values, "stream input")?);
                inputs.last().unwrap()
            };
            self.ds.push(g.matmul(&lin_args(&self.m.embed[seg.kind as usize], src, &x, nb * seg.tokens))?);
            xs.push(x);
        }
        self.aligned_hint(joint, &inputs, &xs[0])?;
        self.keep.extend(inputs);
        Ok((x_in, xs))
    }

    /// Time-aligned hint: each target token += W_a · (its frames' hint), when the model has it
    /// and the hint stream (with the target's token count) is present.
    fn aligned_hint(&mut self, joint: &Joint, inputs: &[GpuTensor], target: &GpuTensor) -> Result<()> {
        let (g, p, d) = (self.g, self.p, self.d);
        let hint = joint.segments.iter().position(|s| s.kind == Stream::Hint);
        let (Some(w), Some(hi)) = (&self.m.align_hint, hint) else { return Ok(()) };
        let rows = self.nb * p.ntok;
        let width = self.m.cfg.hint_dim * self.m.cfg.frames_per_token;
        let add = g.zeros(rows * d, "aligned_hint")?;
        self.ds.push(g.matmul(&MatmulArgs::linear(&inputs[hi - 1], w, None, &add, rows, d, width))?);
        self.ds.push(g.gated_residual(target, &add, None, rows, d, p.ntok)?);
        self.keep.push(add);
        Ok(())
    }

    /// The scratch buffers of the blocks, around the residual streams `xs`.
    fn block_buffers(&mut self, joint: &Joint, xs: Vec<GpuTensor>) -> Result<Buffers> {
        let (g, nb, d) = (self.g, self.nb, self.d);
        let ff = self.m.cfg.ff_mult * d;
        let max_rows = joint.segments.iter().map(|s| nb * s.tokens).max().unwrap();
        let z = g.zeros(max_rows * d, "z")?;
        let y = g.zeros(max_rows * d, "y")?;
        let hid = g.zeros(max_rows * ff, "ff_hidden")?;
        let (q, k, v, o) = (
            g.zeros(nb * joint.total * d, "q")?,
            g.zeros(nb * joint.total * d, "k")?,
            g.zeros(nb * joint.total * d, "v")?,
            g.zeros(nb * joint.total * d, "o")?,
        );
        let mods = joint.segments.iter().map(|_| g.zeros(nb * 6 * d, "modulation")).collect::<Result<_>>()?;
        Ok(Buffers { xs, mods, z, y, hid, q, k, v, o })
    }

    /// One block: per stream the modulated LN, q/k/v and positions, the joint attention, then
    /// per full stream the attention residual and the MLP.
    fn block(&mut self, joint: &Joint, b: &Buffers, silu_c: &GpuTensor, block: &Block, last: bool) -> Result<()> {
        for (si, &seg) in joint.segments.iter().enumerate() {
            let path = &block.paths[seg.kind as usize];
            self.modulated_norm(b, silu_c, path, si, seg)?;
            self.qkv(joint, b, path, seg)?;
            self.positions(joint, b, block, path, seg)?;
        }
        self.joint_attention(joint, b, last)?;
        for (si, &seg) in joint.segments.iter().enumerate() {
            let Some((out, ff1, ff2)) = &block.paths[seg.kind as usize].post else { continue };
            self.attention_residual(joint, b, out, si, seg)?;
            self.mlp(b, ff1, ff2, si, seg)?;
        }
        Ok(())
    }

    /// The path's modulation = Linear(SiLU(c)) and z = LN(x)(1 + scale) + shift, with full
    /// chunks (shift1, scale1, gate1, shift2, scale2, gate2) or pre-only (scale, shift).
    fn modulated_norm(
        &mut self,
        b: &Buffers,
        silu_c: &GpuTensor,
        path: &StreamPath,
        si: usize,
        seg: Segment,
    ) -> Result<()> {
        let (g, nb, d) = (self.g, self.nb, self.d);
        let (m, mw) = (&b.mods[si], path.modulation.out);
        self.ds.push(g.matmul(&lin_args(&path.modulation, silu_c, m, nb))?);
        let (shift_off, scale_off) = if path.post.is_some() { (0, d) } else { (d, 0) };
        let (rows, n) = (nb * seg.tokens, seg.tokens);
        self.ds.push(g.layer_norm_mod(&b.xs[si], m, &b.z, rows, d, n, mw, shift_off, scale_off, LN_EPS)?);
        Ok(())
    }

    /// q (full paths only), k and v = Linear(z) into the stream's rows of the joint sequence,
    /// q and k RMS-normed per head.
    fn qkv(&mut self, joint: &Joint, b: &Buffers, path: &StreamPath, seg: Segment) -> Result<()> {
        let (g, nb, h) = (self.g, self.nb, self.m.cfg.n_heads);
        let (n, off, total) = (seg.tokens, seg.offset, joint.total);
        for (lin, dst) in [(path.q.as_ref(), &b.q), (Some(&path.k), &b.k), (Some(&path.v), &b.v)] {
            let Some(lin) = lin else { continue };
            let mut a = lin_args(lin, &b.z, dst, nb * n);
            a.c_rows = RowMap::joint(n, total, off);
            self.ds.push(g.matmul(&a)?);
        }
        if let Some(nq) = &path.norm_q {
            self.ds.push(g.rms_norm_heads(&b.q, nq, nb, n, total, off, h, QK_EPS)?);
        }
        self.ds.push(g.rms_norm_heads(&b.k, &path.norm_k, nb, n, total, off, h, QK_EPS)?);
        Ok(())
    }

    /// Positions of k (and q): rotary for target, source and hint, the block's learned
    /// per-token tables for text and style.
    fn positions(&mut self, joint: &Joint, b: &Buffers, block: &Block, path: &StreamPath, seg: Segment) -> Result<()> {
        let (g, nb, h) = (self.g, self.nb, self.m.cfg.n_heads);
        let (n, off, total) = (seg.tokens, seg.offset, joint.total);
        let has_q = path.q.is_some();
        match seg.kind {
            Stream::Target | Stream::Source | Stream::Hint => {
                self.ds.push(g.rope(&b.k, &joint.rope, nb, n, total, off, h, true)?);
                if has_q {
                    self.ds.push(g.rope(&b.q, &joint.rope, nb, n, total, off, h, false)?);
                }
            }
            Stream::Text | Stream::Style => {
                let (tk, tq) = if seg.kind == Stream::Text {
                    (&block.text_k, &block.text_q)
                } else {
                    (&block.style_k, &block.style_q)
                };
                self.ds.push(g.pos_add(&b.k, tk, nb, n, total, off, h)?);
                if has_q {
                    let tq = tq.as_ref().ok_or_else(|| model_err("query position table missing"))?;
                    self.ds.push(g.pos_add(&b.q, tq, nb, n, total, off, h)?);
                }
            }
        }
        Ok(())
    }

    /// Joint attention of all queries over all valid keys; in the last block only the target's
    /// queries are needed.
    fn joint_attention(&mut self, joint: &Joint, b: &Buffers, last: bool) -> Result<()> {
        let (nb, h, total) = (self.nb, self.m.cfg.n_heads, joint.total);
        let q_count = if last { self.p.ntok } else { total };
        let scale = 1.0 / (HEAD_DIM as f32).sqrt();
        self.ds.push(self.g.attention(&b.q, &b.k, &b.v, &joint.valid, &b.o, nb, total, h, 0, q_count, scale)?);
        Ok(())
    }

    /// x += gate1 · Linear(attention output of the stream's rows).
    fn attention_residual(&mut self, joint: &Joint, b: &Buffers, out: &Lin, si: usize, seg: Segment) -> Result<()> {
        let (g, d) = (self.g, self.d);
        let (rows, n) = (self.nb * seg.tokens, seg.tokens);
        let mut a = lin_args(out, &b.o, &b.y, rows);
        a.a_rows = RowMap::joint(n, joint.total, seg.offset);
        self.ds.push(g.matmul(&a)?);
        self.ds.push(g.gated_residual(&b.xs[si], &b.y, Some((&b.mods[si], 6 * d, 2 * d)), rows, d, n)?);
        Ok(())
    }

    /// x += gate2 · ff2(GELU(ff1(LN(x)(1 + scale2) + shift2))).
    fn mlp(&mut self, b: &Buffers, ff1: &Lin, ff2: &Lin, si: usize, seg: Segment) -> Result<()> {
        let (g, d) = (self.g, self.d);
        let (rows, n) = (self.nb * seg.tokens, seg.tokens);
        let (x, m, mw) = (&b.xs[si], &b.mods[si], 6 * d);
        self.ds.push(g.layer_norm_mod(x, m, &b.z, rows, d, n, mw, 3 * d, 4 * d, LN_EPS)?);
        let mut a = lin_args(ff1, &b.z, &b.hid, rows);
        a.act = Activation::GeluTanh;
        self.ds.push(g.matmul(&a)?);
        self.ds.push(g.matmul(&lin_args(ff2, &b.hid, &b.y, rows))?);
        self.ds.push(g.gated_residual(x, &b.y, Some((m, mw, 5 * d)), rows, d, n)?);
        Ok(())
    }

    /// Final layer: (scale, shift) = Linear(SiLU(c)); v̂ = Linear(LN(x)(1 + scale) + shift) of
    /// the target tokens, (nb, ntok·fpt, C).
    fn final_layer(&mut self, b: &Buffers, silu_c: &GpuTensor) -> Result<GpuTensor> {
        let (g, m, p, nb, d) = (self.g, self.m, self.p, self.nb, self.d);
        let rows = nb * p.ntok;
        let mods = &b.mods[0];
        self.ds.push(g.matmul(&lin_args(&m.head_mod, silu_c, mods, nb))?);
        self.ds.push(g.layer_norm_mod(&b.xs[0], mods, &b.z, rows, d, p.ntok, 2 * d, d, 0, LN_EPS)?);
        let v = g.zeros(rows * m.cfg.frames_per_token * m.cfg.feature_dim, "velocity")?;
        self.ds.push(g.matmul(&lin_args(&m.head_out, &b.z, &v, rows))?);
        Ok(v)
    }

    /// A data head's velocity in place: v̂ = (x_σ − x̂_0) / max(σ, DATA_SIGMA_MIN), from the
    /// sampler's state or from the forward's own input and σ.
    fn data_velocity(&mut self, v: &GpuTensor, sampling: Option<&StepState>) -> Result<()> {
        let (g, p) = (self.g, self.p);
        let item = p.ntok * self.m.cfg.frames_per_token * self.m.cfg.feature_dim;
        let len = self.nb * item;
        let smin = DATA_SIGMA_MIN as f32;
        match sampling {
            Some(st) => self.ds.push(g.data_velocity(st.x, st.sigma, v, len, st.x.len(), item, false, smin)?),
            None => {
                let raw = g.upload(&p.target_raw, "target_raw")?;
                let sig = g.upload(&p.sigma, "sigma")?;
                self.ds.push(g.data_velocity(&raw, &sig, v, len, len, item, true, smin)?);
                self.keep.extend([raw, sig]);
            }
        }
        Ok(())
    }
}

/// Whether stream `s` has rotary positions (the frame-aligned streams).
fn is_rotary(s: Stream) -> bool {
    matches!(s, Stream::Target | Stream::Source | Stream::Hint)
}

/// The matmul of Linear `l` on `m` rows of `a` into `c`.
fn lin_args<'a>(l: &'a Lin, a: &'a GpuTensor, c: &'a GpuTensor, m: usize) -> MatmulArgs<'a> {
    MatmulArgs::linear(a, &l.w, Some(&l.b), c, m, l.out, l.inp)
}
