//! The MotionFlow Transformer: streams, blocks, joint attention, Aligned RoPE, output head.
//!
//! Reading order follows the paper's figure 3: conditioning `c` (Task Instruction Modulation),
//! per-stream input embeddings, `n_layers` MM-DiT blocks with one modality path per stream and
//! joint attention over all present tokens, then the output head on the target stream.

use std::collections::HashMap;
use std::sync::Mutex;

use candle_core::{DType, Device, Module, Shape, Tensor};
use candle_nn::{Init, Linear, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{
    MftConfig, Prediction, ResidualMode, ALIGNED_HINT_WEIGHT, DATA_SIGMA_MIN, HEAD_DIM, POOLED_TEXT_WEIGHT,
    TIMESTEP_DIM,
};
use crate::ops::{self, RotaryTables};
use crate::{MftError, Result};

const LN_EPS: f64 = 1e-6;
const QK_EPS: f64 = 1e-6;
/// Additive bias of disallowed attention entries: exp(−1e9 − max) is exactly 0 in f32.
const MASK_BIAS: f64 = -1e9;

/// One forward pass's inputs. Frames of a padded batch are marked by the masks; masks may have
/// any numeric dtype (non-zero = valid). Feature tensors are f32 on the model's device.
#[derive(Clone, Debug)]
pub struct MftInput {
    /// Noisy target features x_σ: (B, T, feature_dim).
    pub target: Tensor,
    /// Valid target frames: (B, T).
    pub target_mask: Tensor,
    /// Flow time σ ∈ [0, 1] per item: (B). The network receives 1000σ.
    pub sigma: Tensor,
    /// Task instruction vector ι: (B, instruction_dim).
    pub instruction: Tensor,
    /// Clean source features (B, Ts, feature_dim) and their frame mask (B, Ts).
    pub source: Option<(Tensor, Tensor)>,
    /// Text token states (B, L, text_dim) and their token mask (B, L), L ≤ max_text_tokens.
    pub text: Option<(Tensor, Tensor)>,
    /// Hint (B, T, hint_dim), aligned with the target frames, and its frame mask (B, T).
    pub hint: Option<(Tensor, Tensor)>,
    /// Style embedding (B, style_dim) and its mask (B).
    pub style: Option<(Tensor, Tensor)>,
}

/// The five streams, in the order their parameters are named.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    Target,
    Source,
    Text,
    Hint,
    Style,
}

impl Stream {
    pub const ALL: [Stream; 5] = [Stream::Target, Stream::Source, Stream::Text, Stream::Hint, Stream::Style];

    /// Name used in parameter paths.
    pub fn name(self) -> &'static str {
        match self {
            Stream::Target => "target",
            Stream::Source => "source",
            Stream::Text => "text",
            Stream::Hint => "hint",
            Stream::Style => "style",
        }
    }

    fn index(self) -> usize {
        self as usize
    }

    /// Target, source and hint carry frame positions (Aligned RoPE); text and style learned ones.
    fn is_rotary(self) -> bool {
        matches!(self, Stream::Target | Stream::Source | Stream::Hint)
    }
}

/// `Linear` with PyTorch-default-equivalent init U(±1/√fan_in) for weight and bias.
fn linear(vb: &VarBuilder, name: &str, fan_in: usize, fan_out: usize) -> Result<Linear> {
    let bound = 1.0 / (fan_in as f64).sqrt();
    let init = Init::Uniform { lo: -bound, up: bound };
    let vb = vb.pp(name);
    let w = vb.get_with_hints((fan_out, fan_in), "weight", init)?;
    let b = vb.get_with_hints(fan_out, "bias", init)?;
    Ok(Linear::new(w, Some(b)))
}

/// Parameters of one stream in one block.
#[derive(Clone, Debug)]
struct StreamPath {
    /// Full: Linear(d→6d) → (shift1, scale1, gate1, shift2, scale2, gate2).
    /// Pre-only (context streams of the last block): Linear(d→2d) → (scale, shift).
    modulation: Linear,
    q: Option<Linear>,
    k: Linear,
    v: Linear,
    norm_q: Option<Tensor>,
    norm_k: Tensor,
    /// (output projection, FFN in, FFN out); absent for pre-only paths.
    post: Option<(Linear, Linear, Linear)>,
}

impl StreamPath {
    fn new(vb: &VarBuilder, cfg: &MftConfig, pre_only: bool) -> Result<Self> {
        let d = cfg.d_model;
        let ff = cfg.ff_mult * d;
        let ones = Init::Const(1.0);
        Ok(if pre_only {
            StreamPath {
                modulation: linear(vb, "mod", d, 2 * d)?,
                q: None,
                k: linear(vb, "k", d, d)?,
                v: linear(vb, "v", d, d)?,
                norm_q: None,
                norm_k: vb.get_with_hints(HEAD_DIM, "norm_k", ones)?,
                post: None,
            }
        } else {
            StreamPath {
                modulation: linear(vb, "mod", d, 6 * d)?,
                q: Some(linear(vb, "q", d, d)?),
                k: linear(vb, "k", d, d)?,
                v: linear(vb, "v", d, d)?,
                norm_q: Some(vb.get_with_hints(HEAD_DIM, "norm_q", ones)?),
                norm_k: vb.get_with_hints(HEAD_DIM, "norm_k", ones)?,
                post: Some((linear(vb, "out", d, d)?, linear(vb, "ff1", d, ff)?, linear(vb, "ff2", ff, d)?)),
            }
        })
    }
}

/// Learned absolute position tables (rows × 64), added to q and k after the QK norm.
#[derive(Clone, Debug)]
struct PosTables {
    text_q: Option<Tensor>,
    text_k: Tensor,
    style_q: Option<Tensor>,
    style_k: Tensor,
}

#[derive(Clone, Debug)]
struct Block {
    /// Indexed by `Stream::index`.
    paths: Vec<StreamPath>,
    pos: PosTables,
}

/// The MotionFlow Transformer.
#[derive(Clone, Debug)]
pub struct Mft {
    cfg: MftConfig,
    device: Device,
    time_l1: Linear,
    time_l2: Linear,
    instr_l1: Linear,
    instr_l2: Linear,
    /// Input embeddings indexed by `Stream::index`.
    embed: Vec<Linear>,
    blocks: Vec<Block>,
    head_mod: Linear,
    head_out: Linear,
    /// Time-aligned hint path (d, hint_dim · fpt), zero-started; see [`MftConfig::aligned_hint`].
    align_hint: Option<Linear>,
    /// Pooled-text path (d, text_dim), zero-started; see [`MftConfig::pooled_text`].
    pool_text: Option<Linear>,
}

/// One stream's tokens during a forward pass.
struct Tokens {
    kind: Stream,
    /// (B, N, d)
    x: Tensor,
    /// (B, N) f32 0/1
    mask: Tensor,
    n: usize,
}

fn shape_err(what: &'static str, expected: impl Into<String>, got: &Shape) -> MftError {
    MftError::Shape { what, expected: expected.into(), got: format!("{:?}", got.dims()) }
}

fn check_f32(what: &'static str, t: &Tensor) -> Result<()> {
    if t.dtype() != DType::F32 {
        return Err(MftError::Shape { what, expected: "dtype f32".into(), got: format!("{:?}", t.dtype()) });
    }
    Ok(())
}

/// Converts a mask of any dtype to f32 0/1.
fn mask_f32(m: &Tensor) -> Result<Tensor> {
    Ok(m.ne(0f64)?.to_dtype(DType::F32)?)
}

impl Mft {
    /// Builds the model, taking every parameter from `vb` (a `VarMap` for training, loaded
    /// safetensors for inference). Parameter names: `time.l{1,2}`, `instr.l{1,2}`,
    /// `embed.<stream>`, `blocks.<i>.<stream>.{mod,q,k,v,out,ff1,ff2,norm_q,norm_k}`,
    /// `blocks.<i>.pos.{text,style}.{q,k}`, `head.{mod,out}`.
    pub fn new(vb: VarBuilder, cfg: &MftConfig) -> Result<Self> {
        cfg.validate()?;
        let d = cfg.d_model;
        let fpt = cfg.frames_per_token;
        let device = vb.device().clone();
        let time_l1 = linear(&vb, "time.l1", TIMESTEP_DIM, d)?;
        let time_l2 = linear(&vb, "time.l2", d, d)?;
        let instr_l1 = linear(&vb, "instr.l1", cfg.instruction_dim, d)?;
        let instr_l2 = linear(&vb, "instr.l2", d, d)?;
        let mut embed = Vec::new();
        for s in Stream::ALL {
            let fan_in = match s {
                Stream::Target | Stream::Source => cfg.feature_dim * fpt,
                Stream::Text => cfg.text_dim,
                Stream::Hint => cfg.hint_dim * fpt,
                Stream::Style => cfg.style_dim,
            };
            embed.push(linear(&vb, &format!("embed.{}", s.name()), fan_in, d)?);
        }
        let mut blocks = Vec::new();
        let u01 = Init::Uniform { lo: 0.0, up: 1.0 };
        for i in 0..cfg.n_layers {
            let pre_only = i + 1 == cfg.n_layers;
            let bvb = vb.pp(format!("blocks.{i}"));
            let mut paths = Vec::new();
            for s in Stream::ALL {
                paths.push(StreamPath::new(&bvb.pp(s.name()), cfg, pre_only && s != Stream::Target)?);
            }
            let pvb = bvb.pp("pos");
            let rows = cfg.max_text_tokens;
            let pos = PosTables {
                text_q: if pre_only { None } else { Some(pvb.get_with_hints((rows, HEAD_DIM), "text.q", u01)?) },
                text_k: pvb.get_with_hints((rows, HEAD_DIM), "text.k", u01)?,
                style_q: if pre_only { None } else { Some(pvb.get_with_hints((1, HEAD_DIM), "style.q", u01)?) },
                style_k: pvb.get_with_hints((1, HEAD_DIM), "style.k", u01)?,
            };
            blocks.push(Block { paths, pos });
        }
        let head_mod = linear(&vb, "head.mod", d, 2 * d)?;
        let head_out = linear(&vb, "head.out", d, cfg.feature_dim * fpt)?;
        // The zero-started condition paths: Linear without bias, weights 0 at initialisation, so
        // a model that gains them computes exactly what it did before.
        let zero = |name: &str, fan_in: usize| -> Result<Linear> {
            Ok(Linear::new(vb.get_with_hints((d, fan_in), name, Init::Const(0.0))?, None))
        };
        let align_hint = cfg.aligned_hint.then(|| zero(ALIGNED_HINT_WEIGHT, cfg.hint_dim * fpt)).transpose()?;
        let pool_text = cfg.pooled_text.then(|| zero(POOLED_TEXT_WEIGHT, cfg.text_dim)).transpose()?;
        Ok(Mft {
            cfg: cfg.clone(),
            device,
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
        })
    }

    /// Creates fresh parameters in `varmap` from a seeded generator (same seed → same weights
    /// on every platform), then builds the model on them.
    pub fn init_seeded(varmap: &VarMap, cfg: &MftConfig, seed: u64, device: &Device) -> Result<Self> {
        let backend =
            SeededInit { varmap: varmap.clone(), rng: Mutex::new(ChaCha8Rng::seed_from_u64(seed)), zeros: false };
        let vb = VarBuilder::from_backend(Box::new(backend), DType::F32, device.clone());
        Self::new(vb, cfg)
    }

    /// Creates zero-filled parameters in `varmap` (to be overwritten by a checkpoint).
    pub(crate) fn init_zeros(varmap: &VarMap, cfg: &MftConfig, device: &Device) -> Result<Self> {
        let backend = SeededInit { varmap: varmap.clone(), rng: Mutex::new(ChaCha8Rng::seed_from_u64(0)), zeros: true };
        let vb = VarBuilder::from_backend(Box::new(backend), DType::F32, device.clone());
        Self::new(vb, cfg)
    }

    /// The configuration this model was built from.
    pub fn config(&self) -> &MftConfig {
        &self.cfg
    }

    /// The device the parameters live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Conditioning c = MLP_t(φ(1000σ)) + MLP_i(ι) [+ W_p · mean(text tokens)]: (B, d).
    fn conditioning(&self, sigma: &Tensor, instruction: &Tensor, text: Option<&(Tensor, Tensor)>) -> Result<Tensor> {
        let tau = (sigma * 1000.0)?;
        let phi = ops::timestep_features(&tau, TIMESTEP_DIM)?;
        let t = self.time_l2.forward(&ops::silu(&self.time_l1.forward(&phi)?)?)?;
        let i = self.instr_l2.forward(&ops::silu(&self.instr_l1.forward(instruction)?)?)?;
        let c = (t + i)?;
        match (&self.pool_text, text) {
            (Some(pool), Some((s, m))) => Ok((c + pool.forward(&pooled_text(s, m)?)?)?),
            _ => Ok(c),
        }
    }

    /// Groups `fpt` consecutive frames into one token: (B, T, C) → (B, ⌈T/fpt⌉, C·fpt), zeroing
    /// invalid frames first and padding the tail; the token mask is "any frame valid".
    fn group_frames(&self, x: &Tensor, mask: &Tensor) -> Result<(Tensor, Tensor)> {
        let fpt = self.cfg.frames_per_token;
        let (b, t, c) = x.dims3()?;
        let x = x.broadcast_mul(&mask.unsqueeze(2)?)?;
        if fpt == 1 {
            return Ok((x, mask.clone()));
        }
        let n = t.div_ceil(fpt);
        let pad = n * fpt - t;
        let (x, mask) = if pad > 0 {
            let xz = Tensor::zeros((b, pad, c), DType::F32, x.device())?;
            let mz = Tensor::zeros((b, pad), DType::F32, x.device())?;
            (Tensor::cat(&[&x, &xz], 1)?, Tensor::cat(&[mask, &mz], 1)?)
        } else {
            (x, mask.clone())
        };
        let x = x.reshape((b, n, fpt * c))?;
        let mask = mask.reshape((b, n, fpt))?.max(2)?;
        Ok((x, mask))
    }

    fn check_inputs(&self, inp: &MftInput) -> Result<(usize, usize)> {
        let cfg = &self.cfg;
        let (b, t, c) =
            inp.target.dims3().map_err(|_| shape_err("target", "(B, T, feature_dim)", inp.target.shape()))?;
        if c != cfg.feature_dim {
            return Err(shape_err("target", format!("(B, T, {})", cfg.feature_dim), inp.target.shape()));
        }
        if b == 0 || t == 0 {
            return Err(shape_err("target", "B ≥ 1 and T ≥ 1", inp.target.shape()));
        }
        check_f32("target", &inp.target)?;
        if inp.target_mask.dims() != [b, t] {
            return Err(shape_err("target_mask", format!("({b}, {t})"), inp.target_mask.shape()));
        }
        if inp.sigma.dims() != [b] {
            return Err(shape_err("sigma", format!("({b})"), inp.sigma.shape()));
        }
        check_f32("sigma", &inp.sigma)?;
        if inp.instruction.dims() != [b, cfg.instruction_dim] {
            return Err(shape_err("instruction", format!("({b}, {})", cfg.instruction_dim), inp.instruction.shape()));
        }
        check_f32("instruction", &inp.instruction)?;
        if let Some((s, m)) = &inp.source {
            let ok = s.rank() == 3 && s.dim(0)? == b && s.dim(2)? == cfg.feature_dim && s.dim(1)? > 0;
            if !ok {
                return Err(shape_err("source", format!("({b}, Ts ≥ 1, {})", cfg.feature_dim), s.shape()));
            }
            check_f32("source", s)?;
            if m.dims() != [b, s.dim(1)?] {
                return Err(shape_err("source mask", format!("({b}, {})", s.dim(1)?), m.shape()));
            }
        }
        if let Some((s, m)) = &inp.text {
            let ok = s.rank() == 3 && s.dim(0)? == b && s.dim(2)? == cfg.text_dim && s.dim(1)? > 0;
            if !ok {
                return Err(shape_err("text", format!("({b}, L ≥ 1, {})", cfg.text_dim), s.shape()));
            }
            if s.dim(1)? > cfg.max_text_tokens {
                return Err(MftError::Input {
                    what: "text",
                    message: format!("{} tokens, at most {} allowed", s.dim(1)?, cfg.max_text_tokens),
                });
            }
            check_f32("text", s)?;
            if m.dims() != [b, s.dim(1)?] {
                return Err(shape_err("text mask", format!("({b}, {})", s.dim(1)?), m.shape()));
            }
        }
        if let Some((s, m)) = &inp.hint {
            if s.dims() != [b, t, cfg.hint_dim] {
                return Err(shape_err("hint", format!("({b}, {t}, {})", cfg.hint_dim), s.shape()));
            }
            check_f32("hint", s)?;
            if m.dims() != [b, t] {
                return Err(shape_err("hint mask", format!("({b}, {t})"), m.shape()));
            }
        }
        if let Some((s, m)) = &inp.style {
            if s.dims() != [b, cfg.style_dim] {
                return Err(shape_err("style", format!("({b}, {})", cfg.style_dim), s.shape()));
            }
            check_f32("style", s)?;
            if m.dims() != [b] {
                return Err(shape_err("style mask", format!("({b})"), m.shape()));
            }
        }
        Ok((b, t))
    }

    /// Embeds every present stream into tokens (B, N, d) with token masks (B, N).
    fn tokens(&self, inp: &MftInput) -> Result<Vec<Tokens>> {
        let mut out = Vec::new();
        let mut push = |kind: Stream, x: Tensor, mask: Tensor| -> Result<()> {
            let n = x.dim(1)?;
            let x = self.embed[kind.index()].forward(&x)?;
            out.push(Tokens { kind, x, mask, n });
            Ok(())
        };
        let (x, m) = self.group_frames(&inp.target, &mask_f32(&inp.target_mask)?)?;
        push(Stream::Target, x, m)?;
        if let Some((s, m)) = &inp.source {
            let (x, m) = self.group_frames(s, &mask_f32(m)?)?;
            push(Stream::Source, x, m)?;
        }
        if let Some((s, m)) = &inp.text {
            let m = mask_f32(m)?;
            push(Stream::Text, s.broadcast_mul(&m.unsqueeze(2)?)?, m)?;
        }
        if let Some((s, m)) = &inp.hint {
            let (x, m) = self.group_frames(s, &mask_f32(m)?)?;
            push(Stream::Hint, x, m)?;
        }
        if let Some((s, m)) = &inp.style {
            let m = mask_f32(&m.unsqueeze(1)?)?;
            push(Stream::Style, s.unsqueeze(1)?.broadcast_mul(&m.unsqueeze(2)?)?, m)?;
        }
        if let (Some(align), Some((s, m))) = (&self.align_hint, &inp.hint) {
            // The hint of each target token's own frames, added to that token: (B, N, d).
            let (h, _) = self.group_frames(s, &mask_f32(m)?)?;
            out[0].x = (&out[0].x + align.forward(&h)?)?;
        }
        Ok(out)
    }

    /// Predicted velocity v̂(x_σ, σ, conditions): (B, T, feature_dim).
    pub fn forward(&self, inp: &MftInput) -> Result<Tensor> {
        self.forward_ordered(inp, &Stream::ALL)
    }

    /// [`Mft::forward`] with the joint sequence concatenated in the given stream order (streams
    /// not listed or absent are skipped, but the target must be listed). The order does not
    /// change the result beyond float rounding; runtimes with a fixed buffer layout may use it.
    pub fn forward_ordered(&self, inp: &MftInput, order: &[Stream]) -> Result<Tensor> {
        if !order.contains(&Stream::Target) {
            return Err(MftError::Input { what: "order", message: "the target stream must be in the order".into() });
        }
        let (b, t) = self.check_inputs(inp)?;
        let cfg = &self.cfg;
        let (d, h) = (cfg.d_model, cfg.n_heads);
        let c = self.conditioning(&inp.sigma, &inp.instruction, inp.text.as_ref())?;
        let silu_c = ops::silu(&c)?;
        let mut built = self.tokens(inp)?;
        let mut streams = Vec::with_capacity(built.len());
        for kind in order {
            if let Some(i) = built.iter().position(|s| s.kind == *kind) {
                streams.push(built.swap_remove(i));
            }
        }

        // Attention bias per query stream: (B, 1, N_m, N_total), 0 where allowed, −1e9 elsewhere.
        // Allowed: query and key both valid, or the key is the query itself.
        let n_total: usize = streams.iter().map(|s| s.n).sum();
        let key_mask = Tensor::cat(&streams.iter().map(|s| &s.mask).collect::<Vec<_>>(), 1)?; // (B, Ntot)
        let mut biases = Vec::new();
        let mut offset = 0;
        for s in &streams {
            let both = s.mask.unsqueeze(2)?.broadcast_mul(&key_mask.unsqueeze(1)?)?; // (B, N_m, Ntot)
            let mut diag = vec![0f32; s.n * n_total];
            for i in 0..s.n {
                diag[i * n_total + offset + i] = 1.0;
            }
            let diag = Tensor::from_vec(diag, (1, s.n, n_total), &self.device)?;
            let allowed = both.broadcast_maximum(&diag)?;
            biases.push(((allowed - 1.0)? * (-MASK_BIAS))?.unsqueeze(1)?);
            offset += s.n;
        }
        // Rotary tables per token count (target, source and hint count from 0 each).
        let mut rotary: HashMap<usize, RotaryTables> = HashMap::new();
        for s in &streams {
            if s.kind.is_rotary() && !rotary.contains_key(&s.n) {
                rotary.insert(s.n, RotaryTables::new(s.n, 0.0, cfg.xpos_centre as f64, HEAD_DIM, &self.device)?);
            }
        }

        let split_heads = |x: Tensor, n: usize| -> Result<Tensor> {
            Ok(x.reshape((b, n, h, HEAD_DIM))?.transpose(1, 2)?.contiguous()?)
        };
        for block in &self.blocks {
            let mut ks = Vec::with_capacity(streams.len());
            let mut vs = Vec::with_capacity(streams.len());
            let mut qs = Vec::with_capacity(streams.len());
            let mut mods = Vec::with_capacity(streams.len());
            for s in &streams {
                let path = &block.paths[s.kind.index()];
                let m = path.modulation.forward(&silu_c)?.unsqueeze(1)?; // (B, 1, 6d) or (B, 1, 2d)
                let chunk = |i: usize| m.narrow(2, i * d, d);
                let ln = ops::layer_norm(&s.x, LN_EPS)?;
                let (z, post_mod) = if path.post.is_some() {
                    let (shift1, scale1) = (chunk(0)?, chunk(1)?);
                    let z = ln.broadcast_mul(&(scale1 + 1.0)?)?.broadcast_add(&shift1)?;
                    (z, Some((chunk(2)?, chunk(3)?, chunk(4)?, chunk(5)?)))
                } else {
                    let (scale, shift) = (chunk(0)?, chunk(1)?);
                    (ln.broadcast_mul(&(scale + 1.0)?)?.broadcast_add(&shift)?, None)
                };
                let mut k = ops::rms_norm(&split_heads(path.k.forward(&z)?, s.n)?, &path.norm_k, QK_EPS)?;
                let v = split_heads(path.v.forward(&z)?, s.n)?;
                let mut q = match (&path.q, &path.norm_q) {
                    (Some(q), Some(nq)) => Some(ops::rms_norm(&split_heads(q.forward(&z)?, s.n)?, nq, QK_EPS)?),
                    _ => None,
                };
                match s.kind {
                    Stream::Target | Stream::Source | Stream::Hint => {
                        let rt = &rotary[&s.n];
                        k = rt.apply_k(&k)?;
                        q = q.map(|q| rt.apply_q(&q)).transpose()?;
                    }
                    Stream::Text => {
                        k = k.broadcast_add(&block.pos.text_k.narrow(0, 0, s.n)?)?;
                        if let Some(tq) = &block.pos.text_q {
                            q = q.map(|q| q.broadcast_add(&tq.narrow(0, 0, s.n)?)).transpose()?;
                        }
                    }
                    Stream::Style => {
                        k = k.broadcast_add(&block.pos.style_k)?;
                        if let Some(sq) = &block.pos.style_q {
                            q = q.map(|q| q.broadcast_add(sq)).transpose()?;
                        }
                    }
                }
                ks.push(k);
                vs.push(v);
                qs.push(q);
                mods.push(post_mod);
            }
            // Joint attention: each stream's queries attend to the concatenated keys/values.
            let k_all = Tensor::cat(&ks, 2)?; // (B, H, Ntot, 64)
            let v_all = Tensor::cat(&vs, 2)?;
            let k_all_t = k_all.transpose(2, 3)?.contiguous()?; // (B, H, 64, Ntot)
            let scale = 1.0 / (HEAD_DIM as f64).sqrt();
            let mut next = Vec::with_capacity(streams.len());
            for (si, s) in streams.iter().enumerate() {
                let (Some(q), Some((gate1, shift2, scale2, gate2))) = (&qs[si], &mods[si]) else {
                    continue; // pre-only context stream: keys/values only, output discarded
                };
                let path = &block.paths[s.kind.index()];
                let (out, ff1, ff2) = path.post.as_ref().expect("full path");
                let scores = (q.matmul(&k_all_t)? * scale)?.broadcast_add(&biases[si])?;
                let attn = ops::softmax_last_dim(&scores)?.matmul(&v_all)?; // (B, H, N, 64)
                let attn = attn.transpose(1, 2)?.reshape((b, s.n, d))?;
                let o = out.forward(&attn)?.broadcast_mul(gate1)?;
                // Both residual modes feed the FFN with H = M + g1·O; they differ in what H adds to.
                let h_attn = (&s.x + o)?;
                let ff_in = ops::layer_norm(&h_attn, LN_EPS)?.broadcast_mul(&(scale2 + 1.0)?)?.broadcast_add(shift2)?;
                let ff = ff2.forward(&ops::gelu_tanh(&ff1.forward(&ff_in)?)?)?.broadcast_mul(gate2)?;
                let x = match cfg.residual {
                    ResidualMode::Standard => (h_attn + ff)?,
                    ResidualMode::Official => (&s.x + ff)?,
                };
                next.push(Tokens { kind: s.kind, x, mask: s.mask.clone(), n: s.n });
            }
            streams = next; // after the pre-only last block only the target remains
        }
        let target = streams.into_iter().find(|s| s.kind == Stream::Target).expect("target stream");
        let m = self.head_mod.forward(&silu_c)?.unsqueeze(1)?;
        let (scale, shift) = (m.narrow(2, 0, d)?, m.narrow(2, d, d)?);
        let y = ops::layer_norm(&target.x, LN_EPS)?.broadcast_mul(&(scale + 1.0)?)?.broadcast_add(&shift)?;
        let y = self.head_out.forward(&y)?; // (B, N, feature_dim · fpt)
        let y = y.reshape((b, target.n * cfg.frames_per_token, cfg.feature_dim))?;
        let y = if y.dim(1)? == t { y } else { y.narrow(1, 0, t)?.contiguous()? };
        Ok(match cfg.prediction {
            Prediction::Velocity => y,
            Prediction::Data => {
                let s = inp.sigma.clamp(DATA_SIGMA_MIN, f64::INFINITY)?.reshape((b, 1, 1))?;
                (&inp.target - y)?.broadcast_div(&s)?
            }
        })
    }
}

/// Masked mean of the text token states: (B, L, text_dim), (B, L) → (B, text_dim); zero for an
/// item without valid tokens (the dropped text of a CFG pass).
pub fn pooled_text(states: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let m = mask_f32(mask)?;
    let sum = states.broadcast_mul(&m.unsqueeze(2)?)?.sum(1)?;
    let count = m.sum_keepdim(1)?.clamp(1f64, f64::INFINITY)?;
    Ok(sum.broadcast_div(&count)?)
}

/// A `VarBuilder` backend that creates missing parameters in a `VarMap` from a seeded ChaCha
/// generator, so that initial weights are reproducible.
/// Shared by the MFT and the style encoder.
pub(crate) struct SeededInit {
    pub(crate) varmap: VarMap,
    pub(crate) rng: Mutex<ChaCha8Rng>,
    pub(crate) zeros: bool,
}

impl candle_nn::var_builder::SimpleBackend for SeededInit {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let mut data = self.varmap.data().lock().expect("varmap lock");
        if let Some(v) = data.get(name) {
            if v.shape() != &s {
                candle_core::bail!("shape mismatch on {name}: {s:?} <> {:?}", v.shape());
            }
            return Ok(v.as_tensor().clone());
        }
        let n = s.elem_count();
        let mut rng = self.rng.lock().expect("rng lock");
        let vals: Vec<f32> = match h {
            _ if self.zeros => vec![0.0; n],
            Init::Const(c) => vec![c as f32; n],
            Init::Uniform { lo, up } => (0..n).map(|_| rng.random_range(lo..up) as f32).collect(),
            other => candle_core::bail!("seeded init does not support {other:?} for {name}"),
        };
        let t = Tensor::from_vec(vals, s, dev)?.to_dtype(dtype)?;
        let var = candle_core::Var::from_tensor(&t)?;
        let out = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(out)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> candle_core::Result<Tensor> {
        let data = self.varmap.data().lock().expect("varmap lock");
        match data.get(name) {
            Some(v) => Ok(v.as_tensor().clone()),
            None => candle_core::bail!("cannot find tensor {name}"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.varmap.data().lock().expect("varmap lock").contains_key(name)
    }
}
