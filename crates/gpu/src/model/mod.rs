//! The MotionFlow Transformer on the GPU: weights loaded once from the `mft` safetensors
//! checkpoint, a forward pass recorded as one list of dispatches, and the whole Euler/CFG
//! sampler replayed on the device with a single read-back at the end.
//!
//! The computation follows `mft::Mft::forward` op for op (same parameter names, same chunk
//! order of the modulations, same masks, joint sequence in `Stream::ALL` order).
//!
//! Every entry point is async (`forward_async`, `sample_async`): in the browser, read-back and
//! completion are promises the page's event loop resolves. Natively the blocking `forward` and
//! `sample` wrap them with `pollster`.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use mft::model::Stream;
use mft::{
    Guidance, MftConfig, MftInput, Prediction, ResidualMode, SampleRequest, DATA_SIGMA_MIN, HEAD_DIM, TIMESTEP_DIM,
};

use crate::kernels::{rope_table, Activation, Dispatch, MatmulArgs, Op, RowMap};
use crate::{Gpu, GpuError, GpuTensor, Result};

const LN_EPS: f32 = 1e-6;
const QK_EPS: f32 = 1e-6;

fn model_err(m: impl Into<String>) -> GpuError {
    GpuError::Model(m.into())
}

fn from_mft(e: mft::MftError) -> GpuError {
    GpuError::Model(e.to_string())
}

fn from_candle(e: candle_core::Error) -> GpuError {
    GpuError::Model(format!("tensor conversion: {e}"))
}

/// A Linear layer on the device: weight (out, in), bias (out).
struct Lin {
    w: GpuTensor,
    b: GpuTensor,
    inp: usize,
    out: usize,
}

struct Path_ {
    modulation: Lin,
    q: Option<Lin>,
    k: Lin,
    v: Lin,
    norm_q: Option<GpuTensor>,
    norm_k: GpuTensor,
    post: Option<(Lin, Lin, Lin)>,
}

struct Block {
    paths: Vec<Path_>,
    text_q: Option<GpuTensor>,
    text_k: GpuTensor,
    style_q: Option<GpuTensor>,
    style_k: GpuTensor,
}

/// The MFT's parameters in GPU buffers plus the device they live on.
pub struct GpuMft {
    gpu: Gpu,
    cfg: MftConfig,
    time_l1: Lin,
    time_l2: Lin,
    instr_l1: Lin,
    instr_l2: Lin,
    embed: Vec<Lin>,
    blocks: Vec<Block>,
    head_mod: Lin,
    head_out: Lin,
    /// Zero-started condition paths (weights without bias): time-aligned hint (d, hint_dim·fpt)
    /// and pooled text (d, text_dim); see `MftConfig::{aligned_hint, pooled_text}`.
    align_hint: Option<GpuTensor>,
    pool_text: Option<GpuTensor>,
    /// Bytes of all parameters on the device.
    weight_bytes: u64,
}

/// Takes named f32 tensors out of a checkpoint's map, checking shapes.
struct Loader<'a> {
    gpu: &'a Gpu,
    tensors: HashMap<String, Tensor>,
}

impl Loader<'_> {
    fn take(&mut self, name: &str, dims: &[usize]) -> Result<GpuTensor> {
        let t = self.tensors.remove(name).ok_or_else(|| {
            model_err(format!("checkpoint tensor `{name}` is missing (does the checkpoint's config match?)"))
        })?;
        if t.dims() != dims || t.dtype() != DType::F32 {
            return Err(model_err(format!(
                "checkpoint tensor `{name}` is {:?} {:?}, expected F32 {dims:?}",
                t.dtype(),
                t.dims()
            )));
        }
        let v: Vec<f32> = t.flatten_all().and_then(|t| t.to_vec1()).map_err(from_candle)?;
        self.gpu.upload(&v, name)
    }
    fn lin(&mut self, name: &str, inp: usize, out: usize) -> Result<Lin> {
        Ok(Lin {
            w: self.take(&format!("{name}.weight"), &[out, inp])?,
            b: self.take(&format!("{name}.bias"), &[out])?,
            inp,
            out,
        })
    }
}

/// The prepared (stacked, masked, frame-grouped) inputs of one forward batch.
struct Prepared {
    /// Batch rows (CFG passes × items).
    nb: usize,
    /// Target frames T and tokens ⌈T/fpt⌉.
    frames: usize,
    ntok: usize,
    /// Target input (nb, ntok·fpt, C), zero at invalid and padding frames.
    target: Vec<f32>,
    /// The same without the frame mask (the x_σ a data head's velocity is taken from).
    target_raw: Vec<f32>,
    /// (nb, ntok·fpt): 1 for valid target frames.
    frame_mask: Vec<f32>,
    /// Per stream in `Stream::ALL` order: kind, tokens per row, input width, data, token validity.
    streams: Vec<(Stream, usize, usize, Vec<f32>, Vec<f32>)>,
    instruction: Vec<f32>,
    /// Masked mean of the text tokens per batch row (nb, text_dim), when the model pools text
    /// and the text stream is present (zero rows where a pass drops the text).
    pooled_text: Option<Vec<f32>>,
    /// Flow time per batch row (forward only).
    sigma: Vec<f32>,
}

/// One recorded forward (and optionally sampler) graph with its buffers.
struct Plan {
    dispatches: Vec<Dispatch>,
    /// Row(s) of φ(1000σ) read by the first time Linear: (nb, 256) for a forward, (1, 256) when
    /// sampling (refreshed from `phi_table` before every step).
    phi: GpuTensor,
    /// Target input (nb, ntok·fpt·C).
    x_in: GpuTensor,
    /// Velocity (nb, ntok·fpt·C).
    v: GpuTensor,
    /// Bytes of the activation buffers.
    bytes: u64,
    _keep: Vec<GpuTensor>,
}

/// Per-step buffers a sampling plan reads: the state x_σ and the current σ.
struct StepState<'a> {
    x: &'a GpuTensor,
    sigma: &'a GpuTensor,
}

/// Timing and memory of one GPU sample.
#[derive(Clone, Debug, Default)]
pub struct SampleStats {
    /// Seconds to build the graph (buffers, bind groups) and upload the inputs.
    pub setup_s: f64,
    /// Seconds from the first submission to the read-back of the result.
    pub run_s: f64,
    /// Bytes of activation buffers of this sample.
    pub activation_bytes: u64,
}

fn tensor_vec(t: &Tensor) -> Result<Vec<f32>> {
    t.to_dtype(DType::F32).and_then(|t| t.flatten_all()).and_then(|t| t.to_vec1()).map_err(from_candle)
}

impl GpuMft {
    /// Loads `dir/config.json` and `dir/model.safetensors` into GPU buffers.
    pub fn load(gpu: Gpu, dir: &Path) -> Result<GpuMft> {
        let cfg = mft::checkpoint::read_config(dir).map_err(from_mft)?;
        let wpath = dir.join(mft::checkpoint::WEIGHTS_FILE);
        let bytes = std::fs::read(&wpath).map_err(|e| model_err(format!("reading {}: {e}", wpath.display())))?;
        Self::from_bytes(gpu, &cfg, &bytes)
    }

    /// Loads safetensors bytes (the `mft` checkpoint format) for `cfg`.
    pub fn from_bytes(gpu: Gpu, cfg: &MftConfig, weights: &[u8]) -> Result<GpuMft> {
        let tensors = mft::checkpoint::parse_weights(weights, &Device::Cpu).map_err(from_mft)?;
        Self::from_tensors(gpu, cfg, tensors)
    }

    /// Uploads the parameters of a model with config `cfg` from named tensors; every parameter
    /// must be present with its shape, and nothing else may be there.
    pub fn from_tensors(gpu: Gpu, cfg: &MftConfig, tensors: HashMap<String, Tensor>) -> Result<GpuMft> {
        cfg.validate().map_err(from_mft)?;
        if cfg.residual != ResidualMode::Standard {
            return Err(model_err(format!(
                "residual mode {:?} is not implemented on the GPU (standard only)",
                cfg.residual
            )));
        }
        let before = gpu.allocated_bytes();
        let d = cfg.d_model;
        let fpt = cfg.frames_per_token;
        let ff = cfg.ff_mult * d;
        let mut l = Loader { gpu: &gpu, tensors };
        let time_l1 = l.lin("time.l1", TIMESTEP_DIM, d)?;
        let time_l2 = l.lin("time.l2", d, d)?;
        let instr_l1 = l.lin("instr.l1", cfg.instruction_dim, d)?;
        let instr_l2 = l.lin("instr.l2", d, d)?;
        let mut embed = Vec::new();
        for s in Stream::ALL {
            embed.push(l.lin(&format!("embed.{}", s.name()), in_dim(cfg, s), d)?);
        }
        let mut blocks = Vec::new();
        for i in 0..cfg.n_layers {
            let last = i + 1 == cfg.n_layers;
            let mut paths = Vec::new();
            for s in Stream::ALL {
                let p = format!("blocks.{i}.{}", s.name());
                let pre_only = last && s != Stream::Target;
                paths.push(if pre_only {
                    Path_ {
                        modulation: l.lin(&format!("{p}.mod"), d, 2 * d)?,
                        q: None,
                        k: l.lin(&format!("{p}.k"), d, d)?,
                        v: l.lin(&format!("{p}.v"), d, d)?,
                        norm_q: None,
                        norm_k: l.take(&format!("{p}.norm_k"), &[HEAD_DIM])?,
                        post: None,
                    }
                } else {
                    Path_ {
                        modulation: l.lin(&format!("{p}.mod"), d, 6 * d)?,
                        q: Some(l.lin(&format!("{p}.q"), d, d)?),
                        k: l.lin(&format!("{p}.k"), d, d)?,
                        v: l.lin(&format!("{p}.v"), d, d)?,
                        norm_q: Some(l.take(&format!("{p}.norm_q"), &[HEAD_DIM])?),
                        norm_k: l.take(&format!("{p}.norm_k"), &[HEAD_DIM])?,
                        post: Some((
                            l.lin(&format!("{p}.out"), d, d)?,
                            l.lin(&format!("{p}.ff1"), d, ff)?,
                            l.lin(&format!("{p}.ff2"), ff, d)?,
                        )),
                    }
                });
            }
            let pp = format!("blocks.{i}.pos");
            let rows = cfg.max_text_tokens;
            blocks.push(Block {
                paths,
                text_q: if last { None } else { Some(l.take(&format!("{pp}.text.q"), &[rows, HEAD_DIM])?) },
                text_k: l.take(&format!("{pp}.text.k"), &[rows, HEAD_DIM])?,
                style_q: if last { None } else { Some(l.take(&format!("{pp}.style.q"), &[1, HEAD_DIM])?) },
                style_k: l.take(&format!("{pp}.style.k"), &[1, HEAD_DIM])?,
            });
        }
        let head_mod = l.lin("head.mod", d, 2 * d)?;
        let head_out = l.lin("head.out", d, cfg.feature_dim * fpt)?;
        let align_hint =
            if cfg.aligned_hint { Some(l.take(mft::ALIGNED_HINT_WEIGHT, &[d, cfg.hint_dim * fpt])?) } else { None };
        let pool_text = if cfg.pooled_text { Some(l.take(mft::POOLED_TEXT_WEIGHT, &[d, cfg.text_dim])?) } else { None };
        if let Some(extra) = l.tensors.keys().min() {
            return Err(model_err(format!(
                "checkpoint tensor `{extra}` is not a parameter of a model with this config"
            )));
        }
        let weight_bytes = gpu.allocated_bytes() - before;
        gpu.check("uploading the weights")?;
        Ok(GpuMft {
            gpu,
            cfg: cfg.clone(),
            time_l1,
            time_l2,
            instr_l1,
            instr_l2,
            embed,
            blocks,
            head_mod,
            head_out,
            align_hint,
            pool_text,
            weight_bytes,
        })
    }

    /// The config of the loaded model.
    pub fn config(&self) -> &MftConfig {
        &self.cfg
    }

    /// The device.
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// Bytes of the parameters on the device.
    pub fn weight_bytes(&self) -> u64 {
        self.weight_bytes
    }

    /// Converts a forward input to the GPU layout, with the same checks as the candle model.
    fn prepare_input(&self, inp: &MftInput) -> Result<Prepared> {
        let cfg = &self.cfg;
        let (nb, t, c) = inp.target.dims3().map_err(from_candle)?;
        if c != cfg.feature_dim || nb == 0 || t == 0 {
            return Err(GpuError::Shape {
                op: "forward",
                message: format!("target {:?}, expected (B ≥ 1, T ≥ 1, {})", inp.target.dims(), cfg.feature_dim),
            });
        }
        let dims = |what: &str, t: &Tensor, want: &[usize]| -> Result<()> {
            if t.dims() != want {
                return Err(GpuError::Shape {
                    op: "forward",
                    message: format!("{what} is {:?}, expected {want:?}", t.dims()),
                });
            }
            Ok(())
        };
        dims("target_mask", &inp.target_mask, &[nb, t])?;
        dims("sigma", &inp.sigma, &[nb])?;
        dims("instruction", &inp.instruction, &[nb, cfg.instruction_dim])?;
        let target = tensor_vec(&inp.target)?;
        let tmask = mask_vec(&inp.target_mask)?;
        let mut streams = Vec::new();
        let mut pooled_text = None;
        if let Some((s, m)) = &inp.source {
            let ts = s.dim(1).map_err(from_candle)?;
            dims("source", s, &[nb, ts, cfg.feature_dim])?;
            dims("source mask", m, &[nb, ts])?;
            streams.push(self.grouped(Stream::Source, nb, ts, cfg.feature_dim, &tensor_vec(s)?, &mask_vec(m)?));
        }
        if let Some((s, m)) = &inp.text {
            let l = s.dim(1).map_err(from_candle)?;
            dims("text", s, &[nb, l, cfg.text_dim])?;
            dims("text mask", m, &[nb, l])?;
            if l == 0 || l > cfg.max_text_tokens {
                return Err(GpuError::Shape {
                    op: "forward",
                    message: format!("{l} text tokens; 1 to {} allowed", cfg.max_text_tokens),
                });
            }
            let text = plain(Stream::Text, l, cfg.text_dim, &tensor_vec(s)?, &mask_vec(m)?);
            if cfg.pooled_text {
                pooled_text = Some(masked_mean(&text.3, &text.4, nb, l, cfg.text_dim));
            }
            streams.push(text);
        }
        if let Some((s, m)) = &inp.hint {
            dims("hint", s, &[nb, t, cfg.hint_dim])?;
            dims("hint mask", m, &[nb, t])?;
            streams.push(self.grouped(Stream::Hint, nb, t, cfg.hint_dim, &tensor_vec(s)?, &mask_vec(m)?));
        }
        if let Some((s, m)) = &inp.style {
            dims("style", s, &[nb, cfg.style_dim])?;
            dims("style mask", m, &[nb])?;
            streams.push(plain(Stream::Style, 1, cfg.style_dim, &tensor_vec(s)?, &mask_vec(m)?));
        }
        let (_, _, _, tx, _) = self.grouped(Stream::Target, nb, t, c, &target, &tmask);
        let ntok = t.div_ceil(cfg.frames_per_token);
        let target_raw = pad_frames(&target, nb, t, ntok * cfg.frames_per_token, c);
        let frame_mask = expand_frame_mask(&tmask, nb, t, ntok * cfg.frames_per_token);
        Ok(Prepared {
            nb,
            frames: t,
            ntok,
            target: tx,
            target_raw,
            frame_mask,
            streams,
            instruction: tensor_vec(&inp.instruction)?,
            pooled_text,
            sigma: tensor_vec(&inp.sigma)?,
        })
    }

    /// Masks and groups `fpt` frames per token: (nb, t, c) → (nb, ⌈t/fpt⌉, fpt·c).
    fn grouped(
        &self,
        kind: Stream,
        nb: usize,
        t: usize,
        c: usize,
        x: &[f32],
        mask: &[f32],
    ) -> (Stream, usize, usize, Vec<f32>, Vec<f32>) {
        let fpt = self.cfg.frames_per_token;
        let n = t.div_ceil(fpt);
        let mut data = vec![0f32; nb * n * fpt * c];
        let mut valid = vec![0f32; nb * n];
        for b in 0..nb {
            for f in 0..t {
                let m = mask[b * t + f];
                if m != 0.0 {
                    valid[b * n + f / fpt] = 1.0;
                }
                let src = &x[(b * t + f) * c..(b * t + f + 1) * c];
                let dst = &mut data[(b * n * fpt + f) * c..(b * n * fpt + f + 1) * c];
                for (o, i) in dst.iter_mut().zip(src) {
                    *o = i * m;
                }
            }
        }
        (kind, n, fpt * c, data, valid)
    }

    /// Records a forward pass for prepared inputs. With `sampling`, the time Linear reads a
    /// single φ row (refreshed per step) instead of one row per batch item.
    fn plan(&self, p: &Prepared, sampling: Option<&StepState>) -> Result<Plan> {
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
        for (kind, n, ..) in &p.streams {
            layout.push((*kind, *n, off));
            off += n;
        }
        let t_total = off;
        // Token validity of the joint sequence (nb, t_total).
        let mut valid = vec![0f32; nb * t_total];
        for b in 0..nb {
            for tk in 0..p.ntok {
                let any = (0..fpt).any(|f| p.frame_mask[(b * p.ntok + tk) * fpt + f] != 0.0);
                valid[b * t_total + tk] = any as u8 as f32;
            }
            for (si, (_, n, _, _, v)) in p.streams.iter().enumerate() {
                let o = layout[si + 1].2;
                valid[b * t_total + o..b * t_total + o + n].copy_from_slice(&v[b * n..(b + 1) * n]);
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
                inputs.push(g.upload(&p.streams[si - 1].3, "stream input")?);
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

    /// One forward pass: the predicted velocity (B, T, feature_dim) as a flat row-major vector
    /// (blocking; native only).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn forward(&self, inp: &MftInput) -> Result<Vec<f32>> {
        pollster::block_on(self.forward_async(inp))
    }

    /// One forward pass: the predicted velocity (B, T, feature_dim) as a flat row-major vector.
    pub async fn forward_async(&self, inp: &MftInput) -> Result<Vec<f32>> {
        let p = self.prepare_input(inp)?;
        let plan = self.plan(&p, None)?;
        let refs: Vec<&Dispatch> = plan.dispatches.iter().collect();
        self.gpu.run_async(&refs).await?;
        let v = self.gpu.read_async(&plan.v).await?;
        Ok(strip_padding(&v, p.nb, p.ntok * self.cfg.frames_per_token, p.frames, self.cfg.feature_dim))
    }

    /// The whole sampler (blocking; native only); see [`GpuMft::sample_async`].
    #[cfg(not(target_arch = "wasm32"))]
    pub fn sample(
        &self,
        req: &SampleRequest,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> Result<(Tensor, SampleStats)> {
        pollster::block_on(self.sample_async(req, on_step))
    }

    /// The whole Euler/CFG sampler on the device, with the semantics of `mft::sample` (same
    /// noise, passes, guidance and step rule). Every step is one command buffer (the φ row copy
    /// plus the recorded forward of all stacked passes plus the fused CFG + Euler kernel);
    /// all steps are queued without waiting and the result (B, frames, C) is read back once.
    /// `on_step(done, total)` is called as the device completes steps (the queue runs ahead:
    /// nothing waits for the callback); returning `false` cancels.
    pub async fn sample_async(
        &self,
        req: &SampleRequest,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> Result<(Tensor, SampleStats)> {
        self.sample_from_async(req, None, on_step).await
    }

    /// [`GpuMft::sample_async`] from a given initial noise x_1 (B, frames, C) instead of the
    /// one `req.seed` draws (a caller that already drew it, e.g. a stepwise CPU sampler).
    pub async fn sample_from_async(
        &self,
        req: &SampleRequest,
        initial: Option<&Tensor>,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> Result<(Tensor, SampleStats)> {
        let t0 = web_time::Instant::now();
        let g = &self.gpu;
        let cfg = &self.cfg;
        let (p, b, lambdas) = self.prepare_request(req)?;
        let fpt = cfg.frames_per_token;
        let cols = cfg.feature_dim;
        let item = p.ntok * fpt * cols;
        let len = b * item;
        let passes = req.guidance.passes();
        // State x (b, ntok·fpt, C): the initial noise of mft::sampler::initial_noise.
        let noise = match initial {
            Some(x) => {
                if x.dims() != [b, req.frames, cols] {
                    return Err(GpuError::Shape {
                        op: "sample",
                        message: format!("initial noise {:?}, expected [{b}, {}, {cols}]", x.dims(), req.frames),
                    });
                }
                x.clone()
            }
            None => mft::sampler::initial_noise(req.seed, b, req.frames, cols, &Device::Cpu).map_err(from_mft)?,
        };
        let noise = pad_frames(&tensor_vec(&noise)?, b, req.frames, p.ntok * fpt, cols);
        let x = g.upload(&noise, "x_state")?;
        let sigma_cur = g.zeros(1, "sigma")?;
        let plan = self.plan(&p, Some(&StepState { x: &x, sigma: &sigma_cur }))?;
        let mut x0_in = Vec::with_capacity(passes * len);
        for _ in 0..passes {
            x0_in.extend(noise.iter().enumerate().map(|(i, v)| v * p.frame_mask[i / cols]));
        }
        g.write(&plan.x_in, &x0_in)?;
        let fmask = g.upload(&p.frame_mask[..len / cols], "frame_mask")?;
        let steps = req.steps;
        let dt = (1.0 / steps as f64) as f32;
        let euler = g.cfg_euler(&plan.v, &fmask, &x, &plan.x_in, len, cols, passes, lambdas.0, lambdas.1, dt)?;
        // φ(1000σ_i) for every step, computed exactly as the candle model does.
        let sig: Vec<f32> = (0..steps).map(|i| (1.0 - i as f64 / steps as f64) as f32).collect();
        let sig_t = Tensor::from_vec(sig, steps, &Device::Cpu).map_err(from_candle)?;
        let tau = (&sig_t * 1000.0).map_err(from_candle)?;
        let phi_all = tensor_vec(&mft::ops::timestep_features(&tau, TIMESTEP_DIM).map_err(from_mft)?)?;
        let phi_table = g.upload(&phi_all, "phi_table")?;
        let sigma_table = g.upload(&tensor_vec(&sig_t)?, "sigma_table")?;
        let setup_s = t0.elapsed().as_secs_f64();
        let t1 = web_time::Instant::now();
        let mut subs = Vec::with_capacity(steps);
        for i in 0..steps {
            let mut enc =
                g.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("euler step") });
            enc.copy_buffer_to_buffer(
                &phi_table.buffer,
                (i * TIMESTEP_DIM * 4) as u64,
                &plan.phi.buffer,
                0,
                (TIMESTEP_DIM * 4) as u64,
            );
            enc.copy_buffer_to_buffer(&sigma_table.buffer, (i * 4) as u64, &sigma_cur.buffer, 0, 4);
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("mft step"),
                    timestamp_writes: None,
                });
                for d in &plan.dispatches {
                    d.encode(g, &mut pass);
                }
                euler.encode(g, &mut pass);
            }
            subs.push(g.submit_tracked(enc.finish()));
        }
        for (i, s) in subs.into_iter().enumerate() {
            g.wait(s, &format!("Euler step {}", i + 1)).await?;
            if !on_step(i + 1, steps) && i + 1 < steps {
                return Err(model_err(format!("sampling cancelled before step {} of {steps}", i + 1)));
            }
        }
        let out = g.read_async(&x).await?;
        let run_s = t1.elapsed().as_secs_f64();
        let out = strip_padding(&out, b, p.ntok * fpt, req.frames, cols);
        let t = Tensor::from_vec(out, (b, req.frames, cols), &Device::Cpu).map_err(from_candle)?;
        let activation_bytes =
            plan.bytes + (phi_table.len() + sigma_table.len() + x.len() + fmask.len() + 1) as u64 * 4;
        Ok((t, SampleStats { setup_s, run_s, activation_bytes }))
    }

    /// Where the device time of one Euler step goes: the step's recorded dispatches grouped
    /// by kernel kind, each group submitted on its own `reps` times and waited for. Returns
    /// (kernel, dispatches per step, seconds per step) in [`Op::ALL`] order, kinds the step does
    /// not use left out. The values computed are meaningless (kinds run out of order); only
    /// the times are.
    pub async fn profile_step_async(&self, req: &SampleRequest, reps: usize) -> Result<Vec<(Op, usize, f64)>> {
        let g = &self.gpu;
        let (p, b, lambdas) = self.prepare_request(req)?;
        let cols = self.cfg.feature_dim;
        let len = b * p.ntok * self.cfg.frames_per_token * cols;
        let x = g.zeros(len, "x_state")?;
        let sigma_cur = g.upload(&[0.5], "sigma")?;
        let plan = self.plan(&p, Some(&StepState { x: &x, sigma: &sigma_cur }))?;
        let fmask = g.upload(&p.frame_mask[..len / cols], "frame_mask")?;
        let euler =
            g.cfg_euler(&plan.v, &fmask, &x, &plan.x_in, len, cols, req.guidance.passes(), lambdas.0, lambdas.1, 0.1)?;
        let mut all: Vec<&Dispatch> = plan.dispatches.iter().collect();
        all.push(&euler);
        let mut out = Vec::new();
        for op in Op::ALL {
            let group: Vec<&Dispatch> = all.iter().copied().filter(|d| d.op() == op).collect();
            if group.is_empty() {
                continue;
            }
            g.run_async(&group).await?; // warm-up
            let t0 = web_time::Instant::now();
            for _ in 0..reps.max(1) {
                g.run_async(&group).await?;
            }
            out.push((op, group.len(), t0.elapsed().as_secs_f64() / reps.max(1) as f64));
        }
        Ok(out)
    }

    /// Stacks the passes of a request along the batch exactly as `mft::sample` does in
    /// `StackMode::Masked` (a condition a pass lacks is present with a zero mask).
    fn prepare_request(&self, req: &SampleRequest) -> Result<(Prepared, usize, (f32, f32))> {
        let cfg = &self.cfg;
        let bad = |m: String| GpuError::Shape { op: "sample", message: m };
        if req.steps == 0 || req.steps > 10_000 {
            return Err(bad(format!("{} steps; 1 to 10000 allowed", req.steps)));
        }
        if req.frames == 0 || req.frames > 100_000 {
            return Err(bad(format!("{} frames; 1 to 100000 allowed", req.frames)));
        }
        let idims = req.instruction.dims();
        if idims.len() != 2 || idims[1] != cfg.instruction_dim || idims[0] == 0 {
            return Err(bad(format!("instruction {:?}, expected (B, {})", idims, cfg.instruction_dim)));
        }
        let b = idims[0];
        // (instruction, with_source, with_conditions) per pass: the sampler's own pass list.
        let passes: Vec<(Tensor, bool, bool)> = mft::sampler::passes(req)
            .map_err(from_mft)?
            .into_iter()
            .map(|p| (p.instruction, p.with_source, p.with_conditions))
            .collect();
        let lambdas: (f32, f32) = match req.guidance {
            Guidance::None => (0.0, 0.0),
            Guidance::Generation { lambda_c } => (0.0, lambda_c as f32),
            Guidance::Editing { lambda_s, lambda_c } => (lambda_s as f32, lambda_c as f32),
        };
        let dev = Device::Cpu;
        let np = passes.len();
        let cat = |ts: Vec<Tensor>| Tensor::cat(&ts, 0).map_err(from_candle);
        let tmask = match &req.target_mask {
            Some(m) => m.to_dtype(DType::F32).map_err(from_candle)?,
            None => Tensor::ones((b, req.frames), DType::F32, &dev).map_err(from_candle)?,
        };
        let stack = |s: &Option<(Tensor, Tensor)>, present: Vec<bool>| -> Result<Option<(Tensor, Tensor)>> {
            let Some((x, m)) = s else { return Ok(None) };
            if !present.iter().any(|&p| p) {
                return Ok(None);
            }
            let m = m.to_dtype(DType::F32).map_err(from_candle)?;
            let z = m.zeros_like().map_err(from_candle)?;
            Ok(Some((
                cat(vec![x.clone(); np])?,
                cat(present.iter().map(|&p| if p { m.clone() } else { z.clone() }).collect())?,
            )))
        };
        let src: Vec<bool> = passes.iter().map(|p| p.1).collect();
        let cond: Vec<bool> = passes.iter().map(|p| p.2).collect();
        let nbt = np * b;
        let input = MftInput {
            target: Tensor::zeros((nbt, req.frames, cfg.feature_dim), DType::F32, &dev).map_err(from_candle)?,
            target_mask: cat(vec![tmask; np])?,
            sigma: Tensor::ones(nbt, DType::F32, &dev).map_err(from_candle)?,
            instruction: cat(passes.iter().map(|p| p.0.clone()).collect())?,
            source: stack(&req.source, src)?,
            text: stack(&req.text, cond.clone())?,
            hint: stack(&req.hint, cond.clone())?,
            style: stack(&req.style, cond)?,
        };
        Ok((self.prepare_input(&input)?, b, lambdas))
    }
}

fn in_dim(cfg: &MftConfig, s: Stream) -> usize {
    let fpt = cfg.frames_per_token;
    match s {
        Stream::Target | Stream::Source => cfg.feature_dim * fpt,
        Stream::Text => cfg.text_dim,
        Stream::Hint => cfg.hint_dim * fpt,
        Stream::Style => cfg.style_dim,
    }
}

fn is_rotary(s: Stream) -> bool {
    matches!(s, Stream::Target | Stream::Source | Stream::Hint)
}

fn lin_args<'a>(l: &'a Lin, a: &'a GpuTensor, c: &'a GpuTensor, m: usize) -> MatmulArgs<'a> {
    MatmulArgs::linear(a, &l.w, Some(&l.b), c, m, l.out, l.inp)
}

/// Mean over the valid tokens of (nb, n, c) already-masked rows; zero where none is valid.
fn masked_mean(x: &[f32], valid: &[f32], nb: usize, n: usize, c: usize) -> Vec<f32> {
    let mut out = vec![0f32; nb * c];
    for b in 0..nb {
        let count = valid[b * n..(b + 1) * n].iter().sum::<f32>().max(1.0);
        for t in 0..n {
            for (o, v) in out[b * c..(b + 1) * c].iter_mut().zip(&x[(b * n + t) * c..(b * n + t + 1) * c]) {
                *o += v;
            }
        }
        out[b * c..(b + 1) * c].iter_mut().for_each(|o| *o /= count);
    }
    out
}

/// Masks a non-grouped stream (text, style): (nb, n, c) · mask.
fn plain(kind: Stream, n: usize, c: usize, x: &[f32], mask: &[f32]) -> (Stream, usize, usize, Vec<f32>, Vec<f32>) {
    let data = x.iter().enumerate().map(|(i, v)| v * mask[i / c]).collect();
    let valid = mask.iter().map(|&m| (m != 0.0) as u8 as f32).collect();
    (kind, n, c, data, valid)
}

fn mask_vec(m: &Tensor) -> Result<Vec<f32>> {
    let v: Vec<f32> = tensor_vec(m)?;
    Ok(v.into_iter().map(|x| (x != 0.0) as u8 as f32).collect())
}

/// (nb, t) frame mask → (nb, padded) with zeros for the padding frames.
fn expand_frame_mask(m: &[f32], nb: usize, t: usize, padded: usize) -> Vec<f32> {
    let mut out = vec![0f32; nb * padded];
    for b in 0..nb {
        out[b * padded..b * padded + t].copy_from_slice(&m[b * t..(b + 1) * t]);
    }
    out
}

/// (nb, t, c) → (nb, padded, c) with zero frames appended.
fn pad_frames(x: &[f32], nb: usize, t: usize, padded: usize, c: usize) -> Vec<f32> {
    let mut out = vec![0f32; nb * padded * c];
    for b in 0..nb {
        out[b * padded * c..(b * padded + t) * c].copy_from_slice(&x[b * t * c..(b + 1) * t * c]);
    }
    out
}

/// (nb, padded, c) → (nb, t, c).
fn strip_padding(x: &[f32], nb: usize, padded: usize, t: usize, c: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(nb * t * c);
    for b in 0..nb {
        out.extend_from_slice(&x[b * padded * c..(b * padded + t) * c]);
    }
    out
}

/// The GPU model as an `mft` velocity model (one forward per call, read back each time; the
/// whole-loop path is [`GpuMft::sample`]).
#[cfg(not(target_arch = "wasm32"))]
impl mft::VelocityModel for GpuMft {
    fn velocity(&self, input: &MftInput) -> mft::Result<Tensor> {
        let (b, t, c) = input.target.dims3()?;
        let v =
            self.forward(input).map_err(|e| mft::MftError::Input { what: "gpu runtime", message: e.to_string() })?;
        Ok(Tensor::from_vec(v, (b, t, c), input.target.device())?)
    }
    fn feature_dim(&self) -> usize {
        self.cfg.feature_dim
    }
}
