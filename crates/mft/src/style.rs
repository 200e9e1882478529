//! The style encoder `E_s` (DESIGN G3): a motion clip → a unit 256-d style embedding, the input
//! of the MFT's style stream.
//!
//! Input: feature rows normalised with the encoder's own statistics (stored with its weights as
//! `stats.mean` / `stats.std`, so an embedding never depends on which MFT checkpoint it feeds),
//! with columns `0..zeroed_columns` (root angular velocity and planar velocity: heading and
//! speed are not style) set to 0 inside the encoder. Then:
//!
//! ```text
//! (B, T, 263) ─zero cols 0-2, zero padded frames─▶ group frames_per_token frames per token
//!   ─Linear(263·fpt → d) + sinusoidal positions─▶ n_layers × pre-LN encoder block
//!     (multi-head self-attention over valid tokens, ReLU FFN) ─LayerNorm─▶ masked mean pool (B, d)
//!   ─Linear(d → embed_dim)─▶ L2 normalisation (B, embed_dim)
//! ```
//!
//! Padded frames are zeroed before anything else, padded tokens are excluded as attention keys
//! and from the pooling, so padding never changes an item's embedding.
//!
//! Size: DESIGN G3 names 4 layers of d = 256 ([`StyleEncoderConfig::design`]). The shipped
//! encoder is [`StyleEncoderConfig::small`] (2 layers, d = 128, 4 heads, FF 512, 2 frames per
//! token): it must be trained on one shared CPU core within about ten minutes, and by its FLOP
//! count a training step of the design size costs about 8× as much (4× the width², 2× the
//! layers, 2× the tokens; estimated, not timed), so it would see an eighth of the samples in the
//! same time. Measured for the small size (`motionlab train-style --data data-prepared -o
//! runs/style-encoder --steps 500`, one thread, 600 s, 64 crops of 40-120 frames per step):
//! nearest-train-centroid style accuracy 97.8 % on the validation clips and 94.0 % on the test
//! clips (label-balanced 87.6 % / 82.8 %: the rare dataset-1 styles have 2-8 clips per split);
//! the run's `report.json` has the per-label figures. ReLU (PyTorch's `TransformerEncoderLayer`
//! default) rather than GELU, because candle's GELU is a scalar loop.
//!
//! Knows nothing of files or datasets: weights come from a [`VarBuilder`] or safetensors bytes.
//! Builds for `wasm32-unknown-unknown` (the studio embeds dropped style clips in the page).

use std::collections::HashMap;
use std::sync::Mutex;

use candle_core::{DType, Device, Module, Shape, Tensor, D};
use candle_nn::{Init, Linear, VarBuilder, VarMap};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::model::SeededInit;
use crate::ops;
use crate::{MftError, Result};

const LN_EPS: f64 = 1e-5;
const MASK_BIAS: f64 = -1e9;

/// Parameter names of the normalisation statistics inside the weights.
pub const STATS_MEAN: &str = "stats.mean";
pub const STATS_STD: &str = "stats.std";

/// Shape of a style encoder.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StyleEncoderConfig {
    /// Feature channels per frame (263).
    pub feature_dim: usize,
    /// Leading feature columns set to 0 (3: root angular velocity, planar velocity).
    pub zeroed_columns: usize,
    /// Consecutive frames concatenated into one token.
    pub frames_per_token: usize,
    pub d_model: usize,
    pub n_layers: usize,
    pub n_heads: usize,
    pub ff_dim: usize,
    /// Width of the embedding (the MFT's style input, 256).
    pub embed_dim: usize,
    /// Longest input in frames; [`StyleEncoder::embed_rows`] embeds the central window of a
    /// longer clip.
    pub max_frames: usize,
}

impl StyleEncoderConfig {
    /// Names accepted by [`StyleEncoderConfig::named`].
    pub const NAMES: [&'static str; 3] = ["style-s", "style-design", "style-tiny"];

    /// The shipped size: 2 layers, d 128, 4 heads, FF 512, 2 frames per token.
    pub fn small() -> Self {
        StyleEncoderConfig {
            feature_dim: 263,
            zeroed_columns: 3,
            frames_per_token: 2,
            d_model: 128,
            n_layers: 2,
            n_heads: 4,
            ff_dim: 512,
            embed_dim: 256,
            max_frames: 196,
        }
    }

    /// DESIGN G3's size: 4 layers, d 256, 4 heads, FF 1024, one frame per token.
    pub fn design() -> Self {
        StyleEncoderConfig { frames_per_token: 1, d_model: 256, n_layers: 4, ff_dim: 1024, ..Self::small() }
    }

    /// A tiny size for tests: 1 layer, d 32, 2 heads.
    pub fn tiny() -> Self {
        StyleEncoderConfig { d_model: 32, n_layers: 1, n_heads: 2, ff_dim: 64, ..Self::small() }
    }

    pub fn named(name: &str) -> Result<Self> {
        match name {
            "style-s" => Ok(Self::small()),
            "style-design" => Ok(Self::design()),
            "style-tiny" => Ok(Self::tiny()),
            other => Err(MftError::Config(format!(
                "unknown style encoder config {other:?}; expected one of {}",
                Self::NAMES.join(", ")
            ))),
        }
    }

    pub fn from_json(s: &str) -> Result<Self> {
        let c: Self = serde_json::from_str(s).map_err(|e| MftError::Config(format!("style encoder config: {e}")))?;
        c.validate()?;
        Ok(c)
    }

    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(MftError::Config(format!("style encoder: {m}")));
        if self.feature_dim == 0 || self.feature_dim > 4096 {
            return bad(format!("feature_dim {} (1 to 4096)", self.feature_dim));
        }
        if self.zeroed_columns > self.feature_dim {
            return bad(format!("zeroed_columns {} exceeds feature_dim {}", self.zeroed_columns, self.feature_dim));
        }
        if !(1..=8).contains(&self.frames_per_token) {
            return bad(format!("frames_per_token {} (1 to 8)", self.frames_per_token));
        }
        if self.d_model == 0 || self.d_model > 2048 || self.n_heads == 0 || !self.d_model.is_multiple_of(self.n_heads) {
            return bad(format!("d_model {} must be 1..=2048 and divisible by n_heads {}", self.d_model, self.n_heads));
        }
        if !self.d_model.is_multiple_of(2) {
            return bad(format!("d_model {} must be even (sinusoidal positions)", self.d_model));
        }
        if self.n_layers > 32 || self.ff_dim == 0 || self.ff_dim > 16384 {
            return bad(format!("n_layers {} (0 to 32), ff_dim {} (1 to 16384)", self.n_layers, self.ff_dim));
        }
        if self.embed_dim == 0 || self.embed_dim > 4096 {
            return bad(format!("embed_dim {} (1 to 4096)", self.embed_dim));
        }
        if !(4..=4096).contains(&self.max_frames) {
            return bad(format!("max_frames {} (4 to 4096)", self.max_frames));
        }
        Ok(())
    }

    /// Number of trainable parameters (the statistics excluded).
    pub fn parameter_count(&self) -> usize {
        let d = self.d_model;
        let lin = |i: usize, o: usize| i * o + o;
        let block = 2 * 2 * d + 4 * lin(d, d) + lin(d, self.ff_dim) + lin(self.ff_dim, d);
        lin(self.feature_dim * self.frames_per_token, d) + self.n_layers * block + 2 * d + lin(d, self.embed_dim)
    }
}

/// `Linear` with PyTorch-default init U(±1/√fan_in) for weight and bias.
fn linear(vb: &VarBuilder, name: &str, fan_in: usize, fan_out: usize) -> Result<Linear> {
    let bound = 1.0 / (fan_in as f64).sqrt();
    let init = Init::Uniform { lo: -bound, up: bound };
    let vb = vb.pp(name);
    let w = vb.get_with_hints((fan_out, fan_in), "weight", init)?;
    let b = vb.get_with_hints(fan_out, "bias", init)?;
    Ok(Linear::new(w, Some(b)))
}

/// LayerNorm with affine weight and bias.
#[derive(Clone, Debug)]
struct Norm {
    weight: Tensor,
    bias: Tensor,
}

impl Norm {
    fn new(vb: &VarBuilder, name: &str, d: usize) -> Result<Self> {
        let vb = vb.pp(name);
        Ok(Norm {
            weight: vb.get_with_hints(d, "weight", Init::Const(1.0))?,
            bias: vb.get_with_hints(d, "bias", Init::Const(0.0))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(ops::layer_norm(x, LN_EPS)?.broadcast_mul(&self.weight)?.broadcast_add(&self.bias)?)
    }
}

#[derive(Clone, Debug)]
struct Layer {
    ln1: Norm,
    q: Linear,
    k: Linear,
    v: Linear,
    out: Linear,
    ln2: Norm,
    ff1: Linear,
    ff2: Linear,
}

/// The style encoder.
#[derive(Clone, Debug)]
pub struct StyleEncoder {
    cfg: StyleEncoderConfig,
    device: Device,
    /// (1, 1, feature_dim) each.
    mean: Tensor,
    std: Tensor,
    /// (1, 1, feature_dim): 0 on the zeroed columns, 1 elsewhere.
    keep: Tensor,
    input: Linear,
    layers: Vec<Layer>,
    final_ln: Norm,
    proj: Linear,
}

impl StyleEncoder {
    /// Builds the encoder from `vb`. Parameter names: `stats.{mean,std}`, `input`,
    /// `layers.<i>.{ln1,q,k,v,out,ln2,ff1,ff2}`, `final_ln`, `proj` (Linears and norms carry
    /// `.weight` and `.bias`).
    pub fn new(vb: VarBuilder, cfg: &StyleEncoderConfig) -> Result<Self> {
        cfg.validate()?;
        let d = cfg.d_model;
        let f = cfg.feature_dim;
        let device = vb.device().clone();
        let mean = vb.get_with_hints(f, STATS_MEAN, Init::Const(0.0))?;
        let std = vb.get_with_hints(f, STATS_STD, Init::Const(1.0))?;
        let keep: Vec<f32> = (0..f).map(|i| if i < cfg.zeroed_columns { 0.0 } else { 1.0 }).collect();
        let keep = Tensor::from_vec(keep, (1, 1, f), &device)?;
        let input = linear(&vb, "input", f * cfg.frames_per_token, d)?;
        let mut layers = Vec::with_capacity(cfg.n_layers);
        for i in 0..cfg.n_layers {
            let vb = vb.pp(format!("layers.{i}"));
            layers.push(Layer {
                ln1: Norm::new(&vb, "ln1", d)?,
                q: linear(&vb, "q", d, d)?,
                k: linear(&vb, "k", d, d)?,
                v: linear(&vb, "v", d, d)?,
                out: linear(&vb, "out", d, d)?,
                ln2: Norm::new(&vb, "ln2", d)?,
                ff1: linear(&vb, "ff1", d, cfg.ff_dim)?,
                ff2: linear(&vb, "ff2", cfg.ff_dim, d)?,
            });
        }
        let final_ln = Norm::new(&vb, "final_ln", d)?;
        let proj = linear(&vb, "proj", d, cfg.embed_dim)?;
        Ok(StyleEncoder {
            cfg: cfg.clone(),
            device,
            mean: mean.reshape((1, 1, f))?,
            std: std.reshape((1, 1, f))?,
            keep,
            input,
            layers,
            final_ln,
            proj,
        })
    }

    /// Creates the parameters in `varmap` from a seeded generator (reproducible initial
    /// weights); the statistics start as mean 0, std 1.
    pub fn init_seeded(varmap: &VarMap, cfg: &StyleEncoderConfig, seed: u64, device: &Device) -> Result<Self> {
        let backend =
            SeededInit { varmap: varmap.clone(), rng: Mutex::new(ChaCha8Rng::seed_from_u64(seed)), zeros: false };
        Self::new(VarBuilder::from_backend(Box::new(backend), DType::F32, device.clone()), cfg)
    }

    /// An inference encoder from safetensors bytes, loaded strictly: every parameter the config
    /// implies must be present with its shape and dtype (f32, or f16 which is widened), and
    /// nothing else. Errors name the tensor.
    pub fn from_safetensors(cfg: &StyleEncoderConfig, bytes: &[u8], device: &Device) -> Result<Self> {
        cfg.validate()?;
        // f32, f16 or compact weights, widened to f32.
        let tensors = crate::checkpoint::parse_weights_widened(bytes, device)?;
        let varmap = VarMap::new();
        let backend = SeededInit { varmap: varmap.clone(), rng: Mutex::new(ChaCha8Rng::seed_from_u64(0)), zeros: true };
        Self::new(VarBuilder::from_backend(Box::new(backend), DType::F32, device.clone()), cfg)?;
        crate::checkpoint::load_into_varmap(&varmap, tensors)?;
        let plain: HashMap<String, Tensor> = varmap
            .data()
            .lock()
            .expect("varmap lock")
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().detach()))
            .collect();
        Self::new(VarBuilder::from_tensors(plain, DType::F32, device), cfg)
    }

    pub fn config(&self) -> &StyleEncoderConfig {
        &self.cfg
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The normalisation statistics (mean, std), feature_dim each.
    pub fn stats(&self) -> Result<(Vec<f32>, Vec<f32>)> {
        Ok((self.mean.flatten_all()?.to_vec1()?, self.std.flatten_all()?.to_vec1()?))
    }

    /// Sinusoidal positions (n, d): sin on even channels, cos on odd ones.
    fn positions(&self, n: usize) -> Result<Tensor> {
        let d = self.cfg.d_model;
        let mut v = Vec::with_capacity(n * d);
        for p in 0..n {
            for i in 0..d {
                let freq = (-(10000f64.ln()) * (2 * (i / 2)) as f64 / d as f64).exp();
                let a = p as f64 * freq;
                v.push(if i % 2 == 0 { a.sin() } else { a.cos() } as f32);
            }
        }
        Ok(Tensor::from_vec(v, (n, d), &self.device)?)
    }

    fn check_inputs(&self, x: &Tensor, mask: &Tensor) -> Result<(usize, usize)> {
        let f = self.cfg.feature_dim;
        let shape_err = |what: &'static str, expected: String, got: &Shape| MftError::Shape {
            what,
            expected,
            got: format!("{:?}", got.dims()),
        };
        let (b, t, c) = x.dims3().map_err(|_| shape_err("style features", format!("(B, T, {f})"), x.shape()))?;
        if c != f {
            return Err(shape_err("style features", format!("(B, T, {f})"), x.shape()));
        }
        if x.dtype() != DType::F32 {
            return Err(MftError::Shape {
                what: "style features",
                expected: "dtype f32".into(),
                got: format!("{:?}", x.dtype()),
            });
        }
        if mask.dims() != [b, t] {
            return Err(shape_err("style mask", format!("({b}, {t})"), mask.shape()));
        }
        if b == 0 || t == 0 {
            return Err(MftError::Input { what: "style features", message: "empty batch or clip".into() });
        }
        if t > self.cfg.max_frames {
            return Err(MftError::Input {
                what: "style features",
                message: format!("{t} frames; at most {} per forward", self.cfg.max_frames),
            });
        }
        Ok((b, t))
    }

    /// Unit style embeddings `(B, embed_dim)` of normalised features `x` `(B, T, feature_dim)`
    /// with frame mask `(B, T)` (non-zero = valid). Every item needs at least one valid frame.
    pub fn forward(&self, x: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let (b, t) = self.check_inputs(x, mask)?;
        let mask = mask.ne(0f64)?.to_dtype(DType::F32)?;
        let counts = mask.sum(1)?.to_vec1::<f32>()?;
        if let Some(i) = counts.iter().position(|&c| c < 0.5) {
            return Err(MftError::Input { what: "style mask", message: format!("item {i} has no valid frame") });
        }
        // Zero the ignored columns and the padded frames.
        let x = x.broadcast_mul(&self.keep)?.broadcast_mul(&mask.unsqueeze(2)?)?;
        // Group frames into tokens: (B, N, C·fpt), token valid iff any of its frames is.
        let fpt = self.cfg.frames_per_token;
        let n = t.div_ceil(fpt);
        let (x, tmask) = if fpt == 1 {
            (x, mask)
        } else {
            let pad = n * fpt - t;
            let x = if pad > 0 { x.pad_with_zeros(1, 0, pad)? } else { x };
            let m = if pad > 0 { mask.pad_with_zeros(1, 0, pad)? } else { mask };
            let x = x.reshape((b, n, fpt * self.cfg.feature_dim))?;
            let m = m.reshape((b, n, fpt))?.max(D::Minus1)?;
            (x, m)
        };
        let mut h = self.input.forward(&x)?.broadcast_add(&self.positions(n)?)?;
        // Keys of padded tokens get −1e9: (B, 1, 1, N).
        let bias = ((tmask.ones_like()? - &tmask)? * MASK_BIAS)?.reshape((b, 1, 1, n))?;
        let heads = self.cfg.n_heads;
        let hd = self.cfg.d_model / heads;
        let split = |t: Tensor| -> Result<Tensor> { Ok(t.reshape((b, n, heads, hd))?.transpose(1, 2)?.contiguous()?) };
        let scale = 1.0 / (hd as f64).sqrt();
        for l in &self.layers {
            let z = l.ln1.forward(&h)?;
            let q = split((l.q.forward(&z)? * scale)?)?;
            let k = split(l.k.forward(&z)?)?;
            let v = split(l.v.forward(&z)?)?;
            let att = q.matmul(&k.t()?)?.broadcast_add(&bias)?;
            let att = ops::softmax_last_dim(&att)?;
            let o = att.matmul(&v)?.transpose(1, 2)?.reshape((b, n, self.cfg.d_model))?;
            h = (h + l.out.forward(&o)?)?;
            let z = l.ln2.forward(&h)?;
            h = (&h + l.ff2.forward(&l.ff1.forward(&z)?.relu()?)?)?;
        }
        let h = self.final_ln.forward(&h)?;
        // Masked mean over tokens.
        let w = tmask.unsqueeze(2)?;
        let pooled = h.broadcast_mul(&w)?.sum(1)?.broadcast_div(&w.sum(1)?)?;
        let z = self.proj.forward(&pooled)?;
        let norm = (z.sqr()?.sum_keepdim(1)? + 1e-12)?.sqrt()?;
        Ok(z.broadcast_div(&norm)?)
    }

    /// Normalises raw (denormalised) feature rows with the encoder's statistics: `rows` is
    /// `frames × feature_dim` values, row-major.
    pub fn normalise(&self, rows: &[f32]) -> Result<Vec<f32>> {
        let f = self.cfg.feature_dim;
        if rows.is_empty() || !rows.len().is_multiple_of(f) {
            return Err(MftError::Input {
                what: "style rows",
                message: format!("{} values is not a whole number of {f}-value rows", rows.len()),
            });
        }
        let (mean, std) = self.stats()?;
        Ok(rows
            .chunks_exact(f)
            .flat_map(|r| r.iter().enumerate().map(|(i, v)| (v - mean[i]) / std[i]).collect::<Vec<_>>())
            .collect())
    }

    /// The unit embedding of one clip of raw (denormalised) feature rows (`frames ×
    /// feature_dim` values, row-major, at least 4 frames). A clip longer than `max_frames`
    /// is embedded by its central `max_frames` window.
    pub fn embed_rows(&self, rows: &[f32]) -> Result<Vec<f32>> {
        let f = self.cfg.feature_dim;
        let x = self.normalise(rows)?;
        let frames = x.len() / f;
        if frames < 4 {
            return Err(MftError::Input {
                what: "style rows",
                message: format!("{frames} frames; a style clip needs at least 4"),
            });
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(MftError::Input { what: "style rows", message: "non-finite feature value".into() });
        }
        let len = frames.min(self.cfg.max_frames);
        let start = (frames - len) / 2;
        let x = x[start * f..(start + len) * f].to_vec();
        let x = Tensor::from_vec(x, (1, len, f), &self.device)?;
        let m = Tensor::ones((1, len), DType::F32, &self.device)?;
        Ok(self.forward(&x, &m)?.flatten_all()?.to_vec1()?)
    }
}
