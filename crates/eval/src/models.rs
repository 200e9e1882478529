//! The evaluator networks on candle: a 1D-conv motion encoder `E_m` with a projection into the
//! shared 256-d space, a text head `E_t` over the frozen MiniLM sentence vector, and two 1D-conv
//! classifiers (style, content). All weights are initialised from the caller's seed
//! (PyTorch's default uniform ±1/√fan_in), so one seed gives one evaluator.
//!
//! Motions enter as raw 263-d feature rows; the networks see columns 0..259 (contacts dropped)
//! normalised with the train split's statistics. Shapes: a batch is `(B, T, 259)` and stays
//! frames-first through the convolutions (`(B, T', C)`); padded frames are zero and every
//! layer's output is masked again, so an item's embedding does not depend on what it is batched
//! with.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor, Var, D};
use motion::features::{FeatureRow, Stats};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{EvalError, Result};

/// Feature columns the evaluator reads: everything but the four foot contacts.
pub const MOTION_DIM: usize = 259;
/// Width of the shared text-motion embedding space.
pub const EMBED_DIM: usize = 256;

/// One 1D convolution: `(out channels, kernel, stride)`; padding is `kernel / 2`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ConvSpec {
    pub out: usize,
    pub kernel: usize,
    pub stride: usize,
}

/// A stack of ReLU convolutions followed by masked mean pooling and a linear head.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ConvNetConfig {
    pub layers: Vec<ConvSpec>,
    /// Output width of the head.
    pub out: usize,
}

/// Valid length after one convolution of `spec` on `len` valid frames.
pub fn conv_len(len: usize, spec: &ConvSpec) -> usize {
    let pad = spec.kernel / 2;
    ((len + 2 * pad).saturating_sub(spec.kernel) / spec.stride + 1).max(1)
}

/// Trainable parameters in creation order (names are the safetensors keys).
#[derive(Default)]
pub struct Params {
    pub vars: Vec<(String, Var)>,
}

impl Params {
    fn uniform(&mut self, name: String, shape: &[usize], fan_in: usize, rng: &mut ChaCha8Rng) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        let b = 1.0 / (fan_in as f32).sqrt();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-b..b)).collect();
        let var = Var::from_tensor(&Tensor::from_vec(v, shape, &Device::Cpu)?)?;
        let t = var.as_tensor().clone();
        self.vars.push((name, var));
        Ok(t)
    }

    /// All tensors by name (for saving).
    pub fn tensors(&self) -> HashMap<String, Tensor> {
        self.vars.iter().map(|(n, v)| (n.clone(), v.as_tensor().clone())).collect()
    }

    /// Overwrites every parameter from `tensors` (loading), checking names and shapes.
    pub fn load(&self, tensors: &HashMap<String, Tensor>) -> std::result::Result<(), String> {
        for (n, v) in &self.vars {
            let t = tensors.get(n).ok_or_else(|| format!("tensor '{n}' is missing"))?;
            if t.dims() != v.dims() {
                return Err(format!("tensor '{n}' has shape {:?}, expected {:?}", t.dims(), v.dims()));
            }
            v.set(&t.to_dtype(DType::F32).map_err(|e| e.to_string())?).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

struct Conv {
    w: Tensor,
    b: Tensor,
    spec: ConvSpec,
}

struct Linear {
    w: Tensor,
    b: Tensor,
}

impl Linear {
    fn new(p: &mut Params, name: &str, inp: usize, out: usize, rng: &mut ChaCha8Rng) -> Result<Self> {
        Ok(Linear {
            w: p.uniform(format!("{name}.weight"), &[out, inp], inp, rng)?,
            b: p.uniform(format!("{name}.bias"), &[out], inp, rng)?,
        })
    }
    /// `(B, in) → (B, out)`.
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(x.matmul(&self.w.t()?)?.broadcast_add(&self.b)?)
    }
}

/// Convolutions + masked mean pooling + linear head.
pub struct ConvNet {
    pub config: ConvNetConfig,
    convs: Vec<Conv>,
    head: Linear,
}

impl ConvNet {
    pub fn new(
        config: &ConvNetConfig,
        in_dim: usize,
        prefix: &str,
        p: &mut Params,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self> {
        if config.layers.is_empty()
            || config.layers.iter().any(|l| l.out == 0 || l.kernel == 0 || l.stride == 0)
            || config.out == 0
        {
            return Err(EvalError::invalid("network", format!("{config:?} is not a valid conv stack")));
        }
        let mut convs = Vec::new();
        let mut c = in_dim;
        for (i, spec) in config.layers.iter().enumerate() {
            let fan = c * spec.kernel;
            convs.push(Conv {
                w: p.uniform(format!("{prefix}.conv{i}.weight"), &[spec.out, c, spec.kernel], fan, rng)?,
                b: p.uniform(format!("{prefix}.conv{i}.bias"), &[spec.out], fan, rng)?,
                spec: *spec,
            });
            c = spec.out;
        }
        let head = Linear::new(p, &format!("{prefix}.head"), c, config.out, rng)?;
        Ok(ConvNet { config: config.clone(), convs, head })
    }

    /// `x`: `(B, T, C_in)` with padded frames zero; `lens`: valid frames per item. Returns `(B, out)`.
    pub fn forward(&self, x: &Tensor, lens: &[usize]) -> Result<Tensor> {
        let dev = x.device();
        let mut h = x.clone(); // (B, T, C)
        let mut lens = lens.to_vec();
        for conv in &self.convs {
            h = conv.forward(&h)?.relu()?; // (B, T', out)
            lens.iter_mut().for_each(|l| *l = conv_len(*l, &conv.spec));
            let mask = frame_mask(&lens, h.dim(1)?, dev)?; // (B, T', 1)
            h = h.broadcast_mul(&mask)?;
        }
        let mask = frame_mask(&lens, h.dim(1)?, dev)?;
        let count = mask.sum(1)?; // (B, 1)
        let pooled = h.sum(1)?.broadcast_div(&count)?; // (B, C)
        self.head.forward(&pooled)
    }
}

impl Conv {
    /// `(B, T, C_in) → (B, T', out)`: zero padding of `kernel / 2` frames on both sides, then
    /// the `kernel` strided frame windows side by side, `(B, T', kernel · C_in)`, times the
    /// weights laid out as `(kernel · C_in, out)`. Written with narrow/cat/matmul rather than
    /// `Tensor::conv1d`, whose kernel gradient is wrong on this candle version (it reads the
    /// transposed output gradient as if it were contiguous).
    fn forward(&self, h: &Tensor) -> Result<Tensor> {
        let (b, t, c) = h.dims3()?;
        let ConvSpec { out, kernel: k, stride: s } = self.spec;
        let pad = k / 2;
        let t_out = (t + 2 * pad).saturating_sub(k) / s + 1;
        // Every window j reads frames j, j + s, …, j + s·(t_out − 1) of the padded sequence,
        // taken as a narrow of s·t_out frames; pad the end so that the last window fits.
        let total = (k - 1 + s * t_out).max(t + 2 * pad);
        let back = total - t - pad;
        let mut parts = Vec::with_capacity(3);
        if pad > 0 {
            parts.push(Tensor::zeros((b, pad, c), h.dtype(), h.device())?);
        }
        parts.push(h.clone());
        parts.push(Tensor::zeros((b, back, c), h.dtype(), h.device())?);
        let padded = Tensor::cat(&parts, 1)?; // (B, total, C)
        let windows = (0..k)
            .map(|j| {
                let w = padded.narrow(1, j, s * t_out)?;
                Ok(if s == 1 { w } else { w.reshape((b, t_out, s, c))?.narrow(2, 0, 1)?.squeeze(2)? })
            })
            .collect::<Result<Vec<_>>>()?;
        let cols = Tensor::cat(&windows, 2)?.reshape((b * t_out, k * c))?; // (B·T', k·C)
        let w = self.w.permute((2, 1, 0))?.contiguous()?.reshape((k * c, out))?; // w[o, c, j] at (j·C + c, o)
        Ok(cols.matmul(&w)?.broadcast_add(&self.b)?.reshape((b, t_out, out))?)
    }
}

/// `(B, T, 1)` mask: 1 on the first `lens[b]` frames (clamped to `t`).
fn frame_mask(lens: &[usize], t: usize, dev: &Device) -> Result<Tensor> {
    let m: Vec<f32> =
        lens.iter().flat_map(|&l| (0..t).map(move |i| if i < l.min(t).max(1) { 1.0 } else { 0.0 })).collect();
    Ok(Tensor::from_vec(m, (lens.len(), t, 1), dev)?)
}

/// Row-wise L2 normalisation.
pub fn l2_normalise(x: &Tensor) -> Result<Tensor> {
    let n = (x.sqr()?.sum_keepdim(D::Minus1)? + 1e-12)?.sqrt()?;
    Ok(x.broadcast_div(&n)?)
}

/// The text head `E_t`: MiniLM sentence vector (384) → hidden → ReLU → 256, L2 normalised.
pub struct TextHead {
    l1: Linear,
    l2: Linear,
}

impl TextHead {
    pub fn new(hidden: usize, p: &mut Params, rng: &mut ChaCha8Rng) -> Result<Self> {
        Ok(TextHead {
            l1: Linear::new(p, "text.l1", text::HIDDEN, hidden, rng)?,
            l2: Linear::new(p, "text.l2", hidden, EMBED_DIM, rng)?,
        })
    }
    /// `(B, 384) → (B, 256)`, unit rows.
    pub fn forward(&self, s: &Tensor) -> Result<Tensor> {
        l2_normalise(&self.l2.forward(&self.l1.forward(s)?.relu()?)?)
    }
}

/// Architecture of the whole evaluator (stored as JSON beside the weights).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Architecture {
    /// `E_m` (its head is the projection into the shared space, out = 256).
    pub motion: ConvNetConfig,
    /// Hidden width of the text head.
    pub text_hidden: usize,
    /// Style classifier (out = number of style labels) and content classifier.
    pub style: ConvNetConfig,
    pub content: ConvNetConfig,
    /// Seeds of the three separately initialised parts.
    pub seeds: [u64; 3],
}

impl Architecture {
    /// The default: a 3-layer conv encoder (259→256→256→256, kernels 5/3/3, strides 2/2/1) and
    /// two lighter classifiers with other kernels and seeds.
    pub fn default_for(n_styles: usize, n_contents: usize, seed: u64) -> Self {
        let c = |out, kernel, stride| ConvSpec { out, kernel, stride };
        Architecture {
            motion: ConvNetConfig { layers: vec![c(256, 5, 2), c(256, 3, 2), c(256, 3, 1)], out: EMBED_DIM },
            text_hidden: 512,
            style: ConvNetConfig { layers: vec![c(128, 7, 2), c(128, 5, 2), c(128, 3, 1)], out: n_styles },
            content: ConvNetConfig { layers: vec![c(128, 7, 2), c(128, 5, 2), c(128, 3, 1)], out: n_contents },
            seeds: [seed, seed.wrapping_add(0x5157_1e00), seed.wrapping_add(0xc0_7e07)],
        }
    }
}

/// The three parts of the evaluator with their parameters (one [`Params`] each, so that each
/// part trains with its own optimiser).
pub struct Networks {
    pub arch: Architecture,
    pub motion: ConvNet,
    pub text: TextHead,
    pub style: ConvNet,
    pub content: ConvNet,
    pub contrastive_params: Params,
    pub style_params: Params,
    pub content_params: Params,
}

impl Networks {
    pub fn new(arch: &Architecture) -> Result<Self> {
        let mut pc = Params::default();
        let mut rng = ChaCha8Rng::seed_from_u64(arch.seeds[0]);
        let motion = ConvNet::new(&arch.motion, MOTION_DIM, "motion", &mut pc, &mut rng)?;
        let text = TextHead::new(arch.text_hidden, &mut pc, &mut rng)?;
        let mut ps = Params::default();
        let style =
            ConvNet::new(&arch.style, MOTION_DIM, "style", &mut ps, &mut ChaCha8Rng::seed_from_u64(arch.seeds[1]))?;
        let mut pk = Params::default();
        let content =
            ConvNet::new(&arch.content, MOTION_DIM, "content", &mut pk, &mut ChaCha8Rng::seed_from_u64(arch.seeds[2]))?;
        Ok(Networks {
            arch: arch.clone(),
            motion,
            text,
            style,
            content,
            contrastive_params: pc,
            style_params: ps,
            content_params: pk,
        })
    }

    /// All weights by name.
    pub fn tensors(&self) -> HashMap<String, Tensor> {
        let mut t = self.contrastive_params.tensors();
        t.extend(self.style_params.tensors());
        t.extend(self.content_params.tensors());
        t
    }

    /// Loads every part's weights.
    pub fn load(&self, tensors: &HashMap<String, Tensor>) -> std::result::Result<(), String> {
        self.contrastive_params.load(tensors)?;
        self.style_params.load(tensors)?;
        self.content_params.load(tensors)
    }

    /// Motion embeddings `(B, 256)`, unit rows, of a prepared batch.
    pub fn embed_motion(&self, batch: &MotionBatch) -> Result<Tensor> {
        l2_normalise(&self.motion.forward(&batch.x, &batch.lens)?)
    }
}

/// A padded batch of normalised motions: `x` is `(B, T_max, 259)`.
pub struct MotionBatch {
    pub x: Tensor,
    pub lens: Vec<usize>,
}

/// Normalises columns 0..259 of each motion with `stats` and pads to the longest.
pub fn motion_batch(motions: &[&[FeatureRow]], stats: &Stats) -> Result<MotionBatch> {
    let t = motions.iter().map(|m| m.len()).max().unwrap_or(0);
    if t == 0 || motions.iter().any(|m| m.is_empty()) {
        return Err(EvalError::invalid("motions", "an empty motion"));
    }
    let mut data = vec![0f32; motions.len() * t * MOTION_DIM];
    for (b, m) in motions.iter().enumerate() {
        for (i, row) in m.iter().enumerate() {
            let o = (b * t + i) * MOTION_DIM;
            for k in 0..MOTION_DIM {
                let v = (row[k] - stats.mean[k]) / stats.std[k];
                if !v.is_finite() {
                    return Err(EvalError::invalid(
                        "motions",
                        format!("motion {b}, frame {i}, column {k}: non-finite value"),
                    ));
                }
                data[o + k] = v;
            }
        }
    }
    Ok(MotionBatch {
        x: Tensor::from_vec(data, (motions.len(), t, MOTION_DIM), &Device::Cpu)?,
        lens: motions.iter().map(|m| m.len()).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toy(len: usize, phase: f32) -> Vec<FeatureRow> {
        (0..len).map(|t| std::array::from_fn(|k| (t as f32 * 0.1 + k as f32 * 0.01 + phase).sin())).collect()
    }

    #[test]
    fn an_embedding_does_not_depend_on_its_batch_and_is_unit_length() {
        let arch = Architecture::default_for(16, 25, 1);
        let net = Networks::new(&arch).unwrap();
        let stats = Stats { mean: vec![0.0; 263], std: vec![1.0; 263] };
        let a = toy(50, 0.0);
        let b = toy(120, 1.0);
        let alone = net.embed_motion(&motion_batch(&[&a], &stats).unwrap()).unwrap().to_vec2::<f32>().unwrap();
        let both = net.embed_motion(&motion_batch(&[&a, &b], &stats).unwrap()).unwrap().to_vec2::<f32>().unwrap();
        let diff: f32 = alone[0].iter().zip(&both[0]).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
        assert!(diff < 1e-5, "padding changed the embedding by {diff}");
        let norm: f32 = both[1].iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-5);
        assert_ne!(both[0], both[1]);
    }

    /// A direct loop over `x` `(B, T, C)`, weights `[out, C, k]`: the convolution by definition.
    fn naive_conv(x: &[Vec<Vec<f32>>], w: &[f32], bias: &[f32], spec: ConvSpec, c: usize) -> Vec<Vec<Vec<f32>>> {
        let (k, s, pad) = (spec.kernel, spec.stride, spec.kernel / 2);
        x.iter()
            .map(|seq| {
                let t_out = (seq.len() + 2 * pad - k) / s + 1;
                (0..t_out)
                    .map(|i| {
                        (0..spec.out)
                            .map(|o| {
                                let mut acc = bias[o];
                                for j in 0..k {
                                    let f = (i * s + j) as isize - pad as isize;
                                    if f >= 0 && (f as usize) < seq.len() {
                                        for ci in 0..c {
                                            acc += w[(o * c + ci) * k + j] * seq[f as usize][ci];
                                        }
                                    }
                                }
                                acc
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn the_convolution_matches_its_definition() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for spec in [
            ConvSpec { out: 4, kernel: 7, stride: 2 },
            ConvSpec { out: 3, kernel: 3, stride: 1 },
            ConvSpec { out: 2, kernel: 4, stride: 3 },
        ] {
            let c = 5;
            let mut p = Params::default();
            let w = p.uniform("w".into(), &[spec.out, c, spec.kernel], c * spec.kernel, &mut rng).unwrap();
            let b = p.uniform("b".into(), &[spec.out], c * spec.kernel, &mut rng).unwrap();
            let conv = Conv { w: w.clone(), b: b.clone(), spec };
            for t in [1usize, 2, 9, 16] {
                let x: Vec<Vec<Vec<f32>>> = (0..2)
                    .map(|_| (0..t).map(|_| (0..c).map(|_| rng.random_range(-1.0..1.0)).collect()).collect())
                    .collect();
                let flat: Vec<f32> = x.iter().flatten().flatten().copied().collect();
                let got = conv
                    .forward(&Tensor::from_vec(flat, (2, t, c), &Device::Cpu).unwrap())
                    .unwrap()
                    .to_vec3::<f32>()
                    .unwrap();
                let want = naive_conv(&x, &w.flatten_all().unwrap().to_vec1().unwrap(), &b.to_vec1().unwrap(), spec, c);
                assert_eq!(got.len(), want.len());
                for (g, w) in got.iter().flatten().flatten().zip(want.iter().flatten().flatten()) {
                    assert!((g - w).abs() < 1e-5, "{spec:?} T={t}: {g} vs {w}");
                }
                assert_eq!(got[0].len(), conv_len(t, &spec), "{spec:?} T={t}");
            }
        }
    }

    /// Backpropagated gradients of every parameter of a small classifier against central
    /// differences (this is what failed with `Tensor::conv1d`, whose kernel gradient was wrong;
    /// a step of 1e-3 keeps the ReLU kinks from spoiling the differences).
    #[test]
    fn gradients_reach_every_layer_and_match_finite_differences() {
        let cfg = ConvNetConfig {
            layers: vec![ConvSpec { out: 6, kernel: 5, stride: 2 }, ConvSpec { out: 5, kernel: 3, stride: 1 }],
            out: 3,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut p = Params::default();
        let net = ConvNet::new(&cfg, 4, "t", &mut p, &mut rng).unwrap();
        let lens = [11usize, 7, 4];
        let mut x = vec![0f32; 3 * 11 * 4];
        for (b, &l) in lens.iter().enumerate() {
            for i in 0..l * 4 {
                x[b * 44 + i] = rng.random_range(-2.0..2.0);
            }
        }
        let x = Tensor::from_vec(x, (3, 11, 4), &Device::Cpu).unwrap();
        let y = Tensor::new(&[0u32, 2, 1], &Device::Cpu).unwrap();
        let loss = |net: &ConvNet| candle_nn::loss::cross_entropy(&net.forward(&x, &lens).unwrap(), &y).unwrap();
        let grads = loss(&net).backward().unwrap();
        for (name, var) in &p.vars {
            let g = grads
                .get(var.as_tensor())
                .unwrap_or_else(|| panic!("no gradient for {name}"))
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let w0 = var.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let dims = var.dims().to_vec();
            let eps = 1e-3f32;
            let mut worst = 0f32;
            for i in 0..w0.len() {
                let at = |d: f32| {
                    let mut w = w0.clone();
                    w[i] += d;
                    var.set(&Tensor::from_vec(w, dims.clone(), &Device::Cpu).unwrap()).unwrap();
                    loss(&net).to_scalar::<f32>().unwrap()
                };
                let numeric = (at(eps) - at(-eps)) / (2.0 * eps);
                worst = worst.max((numeric - g[i]).abs());
            }
            var.set(&Tensor::from_vec(w0, dims.clone(), &Device::Cpu).unwrap()).unwrap();
            let scale = g.iter().fold(0f32, |a, v| a.max(v.abs()));
            assert!(scale > 1e-4, "{name}: gradient is zero");
            assert!(
                worst < 2e-3 + 0.02 * scale,
                "{name}: backprop and finite differences differ by {worst} (largest gradient {scale})"
            );
        }
    }

    #[test]
    fn seeds_decide_the_weights_and_loading_restores_them() {
        let a = Networks::new(&Architecture::default_for(16, 25, 1)).unwrap();
        let b = Networks::new(&Architecture::default_for(16, 25, 2)).unwrap();
        let w = |n: &Networks| n.tensors()["motion.conv0.weight"].flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_ne!(w(&a), w(&b));
        b.load(&a.tensors()).unwrap();
        assert_eq!(w(&a), w(&b));
        let mut t = a.tensors();
        t.remove("style.head.bias");
        assert!(b.load(&t).unwrap_err().contains("style.head.bias"));
        assert_eq!(conv_len(10, &ConvSpec { out: 1, kernel: 5, stride: 2 }), 5);
        assert_eq!(conv_len(1, &ConvSpec { out: 1, kernel: 3, stride: 2 }), 1);
    }
}
