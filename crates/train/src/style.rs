//! Training of the style encoder `E_s` ([`mft::style`], DESIGN G3) on the merged style labels,
//! its files, per-label centroids, and embedding whole training sets with it.
//!
//! Objective: supervised contrastive loss (Khosla et al.) over the style labels at temperature
//! τ = 0.1 on the unit embeddings, plus a cross-entropy head `Linear(embed_dim → styles)` with
//! label smoothing 0.1 that is discarded after training. Batches are balanced: every batch
//! draws `styles_per_batch` styles uniformly, and for each `per_style` clips, each by first
//! drawing one of that style's contents uniformly (so the frequent contents of the larger
//! dataset do not dominate a style), then a random crop of `crop_min..=crop_max` frames.
//! AdamW with a linear warm-up and a cosine decay to a tenth of the learning rate.
//!
//! Output directory:
//!
//! | file | content |
//! | --- | --- |
//! | `style_encoder.safetensors` | the encoder's weights (f32) and its input statistics `stats.{mean,std}` |
//! | `style_encoder.json` | [`mft::StyleEncoderConfig`] |
//! | `style_centroids.safetensors` | one unit 256-d vector per style label seen in training, keyed by the label's name |
//! | `report.json` | [`StyleReport`]: options, time, nearest-centroid and 1-NN accuracy per split |
//! | `losses.csv` | step, elapsed seconds, contrastive, cross-entropy, learning rate |
//!
//! The two encoder files carry the names [`crate::checkpoint`] uses inside an MFT checkpoint, so
//! a checkpoint copies them unchanged.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var, D};
use candle_nn::VarMap;
use mft::style::{STATS_MEAN, STATS_STD};
use mft::{StyleEncoder, StyleEncoderConfig};
use motion::features::FEATURE_DIM;
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::{STYLE_CONFIG_FILE, STYLE_WEIGHTS_FILE};
use crate::optim::{AdamW, AdamWParams};
use crate::set::{TrainSet, STYLE_DIM};
use crate::{Result, TrainError};

/// File of the per-label centroids in a style encoder directory.
pub const CENTROIDS_FILE: &str = "style_centroids.safetensors";
/// File of the training report.
pub const REPORT_FILE: &str = "report.json";
/// File of the per-step losses.
pub const LOSSES_FILE: &str = "losses.csv";

/// How the style encoder is trained.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct StyleTrainOptions {
    pub config: StyleEncoderConfig,
    /// Optimiser steps (sets the learning-rate schedule's length).
    pub steps: u64,
    /// Wall-clock cap, minutes (training stops early; the schedule is not shortened).
    pub max_minutes: Option<f64>,
    pub styles_per_batch: usize,
    pub per_style: usize,
    /// Crop lengths (frames), drawn uniformly; a clip shorter than `crop_min` is used whole.
    pub crop_min: usize,
    pub crop_max: usize,
    pub lr: f64,
    pub weight_decay: f64,
    pub warmup_steps: u64,
    /// Temperature of the supervised contrastive loss.
    pub temperature: f64,
    /// Weight of the cross-entropy head's loss.
    pub ce_weight: f64,
    pub label_smoothing: f64,
    pub seed: u64,
    /// Steps between validation accuracies (the CE head on the validation clips); 0: never.
    pub eval_every: u64,
    /// Draw a progress bar when stderr is a terminal (else log lines every `eval_every` steps).
    pub progress: bool,
}

impl Default for StyleTrainOptions {
    fn default() -> Self {
        StyleTrainOptions {
            config: StyleEncoderConfig::small(),
            steps: 600,
            max_minutes: None,
            styles_per_batch: 16,
            per_style: 4,
            crop_min: 40,
            crop_max: 120,
            lr: 1e-3,
            weight_decay: 0.01,
            warmup_steps: 30,
            temperature: 0.1,
            ce_weight: 1.0,
            label_smoothing: 0.1,
            seed: 0,
            eval_every: 100,
            progress: true,
        }
    }
}

/// Accuracy of one split.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SplitAccuracy {
    /// Labelled clips scored.
    pub clips: usize,
    /// Top-1 accuracy of the nearest train centroid (cosine).
    pub nearest_centroid: f64,
    /// Mean over the labels present in the split of their nearest-centroid accuracy.
    pub nearest_centroid_balanced: f64,
    /// Top-1 accuracy of the nearest training clip (cosine), i.e. retrieval R@1.
    pub nearest_neighbour: f64,
    /// Per label: (clips, nearest-centroid accuracy).
    pub per_label: BTreeMap<String, (usize, f64)>,
}

/// What a training run did and how well the encoder separates styles.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct StyleReport {
    pub options: StyleTrainOptions,
    pub parameters: usize,
    pub steps_done: u64,
    pub train_seconds: f64,
    pub eval_seconds: f64,
    pub samples_per_s: f64,
    pub manifest_hash: String,
    /// Mean losses over the last 50 steps.
    pub final_contrastive: f64,
    pub final_cross_entropy: f64,
    /// (step, validation accuracy of the CE head) at each `eval_every`.
    pub head_val_accuracy: Vec<(u64, f64)>,
    pub train: SplitAccuracy,
    pub val: SplitAccuracy,
    pub test: SplitAccuracy,
}

/// Labelled clips of one split, for training or scoring.
#[derive(Clone, Debug, Default)]
pub struct LabelledClips {
    /// (clip index, style label, content label or usize::MAX).
    pub items: Vec<(usize, usize, usize)>,
}

impl LabelledClips {
    /// The clips of `clips` (indices into `set`) that carry a style label.
    pub fn of(set: &TrainSet, clips: &[usize]) -> Self {
        let items = clips
            .iter()
            .filter_map(|&i| set.clips.get(i).and_then(|c| c.style.map(|s| (i, s, c.content.unwrap_or(usize::MAX)))))
            .collect();
        LabelledClips { items }
    }
}

/// Balanced batches: style → content → clips.
struct BalancedSampler {
    /// Per style: its contents, each with its clips.
    by_style: Vec<(usize, Vec<Vec<usize>>)>,
}

impl BalancedSampler {
    fn new(clips: &LabelledClips) -> Self {
        let mut m: BTreeMap<usize, BTreeMap<usize, Vec<usize>>> = BTreeMap::new();
        for &(i, s, c) in &clips.items {
            m.entry(s).or_default().entry(c).or_default().push(i);
        }
        BalancedSampler { by_style: m.into_iter().map(|(s, cs)| (s, cs.into_values().collect())).collect() }
    }

    /// `(clip, style)` pairs: `styles` distinct styles (all if fewer), `per` clips each.
    fn draw<R: Rng + ?Sized>(&self, styles: usize, per: usize, rng: &mut R) -> Vec<(usize, usize)> {
        let mut order: Vec<usize> = (0..self.by_style.len()).collect();
        // Partial Fisher-Yates: the first `styles` entries are a uniform subset.
        let k = styles.min(order.len());
        for i in 0..k {
            let j = rng.random_range(i..order.len());
            order.swap(i, j);
        }
        let mut out = Vec::with_capacity(k * per);
        for &si in &order[..k] {
            let (style, contents) = &self.by_style[si];
            for _ in 0..per {
                let clips = contents.choose(rng).expect("non-empty content");
                out.push((*clips.choose(rng).expect("non-empty clips"), *style));
            }
        }
        out
    }
}

fn vars_of(vm: &VarMap) -> HashMap<String, Var> {
    vm.data().lock().expect("varmap lock").clone()
}

/// Pads feature windows into `(B, T, 263)` plus a `(B, T)` mask.
fn collate(windows: &[&[[f32; FEATURE_DIM]]], device: &Device) -> Result<(Tensor, Tensor)> {
    let b = windows.len();
    let t = windows.iter().map(|w| w.len()).max().unwrap_or(0);
    let mut x = Vec::with_capacity(b * t * FEATURE_DIM);
    let mut m = Vec::with_capacity(b * t);
    for w in windows {
        for r in *w {
            x.extend_from_slice(r);
        }
        x.resize(x.len() + (t - w.len()) * FEATURE_DIM, 0.0);
        m.extend((0..t).map(|i| if i < w.len() { 1f32 } else { 0.0 }));
    }
    Ok((Tensor::from_vec(x, (b, t, FEATURE_DIM), device)?, Tensor::from_vec(m, (b, t), device)?))
}

/// Supervised contrastive loss of unit embeddings `z` (B, E) with `labels` (B): for every
/// anchor with at least one positive, `−mean_{p ∈ P(i)} log softmax_{a ≠ i}(z_i·z_a/τ)[p]`,
/// averaged over those anchors. Errors when no anchor has a positive.
pub fn supcon_loss(z: &Tensor, labels: &[usize], temperature: f64) -> Result<Tensor> {
    let b = labels.len();
    let device = z.device();
    let mut pos = vec![0f32; b * b];
    let mut eye = vec![0f32; b * b];
    let mut has = vec![0f32; b];
    for i in 0..b {
        eye[i * b + i] = 1.0;
        for j in 0..b {
            if i != j && labels[i] == labels[j] {
                pos[i * b + j] = 1.0;
                has[i] = 1.0;
            }
        }
    }
    let anchors: f32 = has.iter().sum();
    if anchors == 0.0 {
        return Err(TrainError::invalid("style batch", "no two items share a style label"));
    }
    let pos = Tensor::from_vec(pos, (b, b), device)?;
    let eye = Tensor::from_vec(eye, (b, b), device)?;
    let sim = (z.matmul(&z.t()?)? / temperature)?;
    let logits = (sim + (eye * -1e9)?)?;
    let max = logits.max_keepdim(D::Minus1)?.detach();
    let lse = (logits.broadcast_sub(&max)?.exp()?.sum_keepdim(D::Minus1)?.log()? + max)?;
    let log_prob = logits.broadcast_sub(&lse)?;
    let counts = pos.sum(1)?.clamp(1f32, f32::MAX)?;
    let per_anchor = (pos * log_prob)?.sum(1)?.div(&counts)?;
    let has = Tensor::from_vec(has, b, device)?;
    Ok(((per_anchor * has)?.sum_all()? * (-1.0 / anchors as f64))?)
}

/// Cross-entropy with label smoothing ε: targets (1 − ε) on the label plus ε/K everywhere.
pub fn smoothed_cross_entropy(logits: &Tensor, labels: &[usize], smoothing: f64) -> Result<Tensor> {
    let (b, k) = logits.dims2()?;
    if labels.len() != b || labels.iter().any(|&l| l >= k) {
        return Err(TrainError::invalid("labels", format!("{} labels for {b} items of {k} classes", labels.len())));
    }
    let mut q = vec![(smoothing / k as f64) as f32; b * k];
    for (i, &l) in labels.iter().enumerate() {
        q[i * k + l] += (1.0 - smoothing) as f32;
    }
    let q = Tensor::from_vec(q, (b, k), logits.device())?;
    let max = logits.max_keepdim(D::Minus1)?.detach();
    let lse = (logits.broadcast_sub(&max)?.exp()?.sum_keepdim(D::Minus1)?.log()? + max)?;
    let logp = logits.broadcast_sub(&lse)?;
    Ok(((q * logp)?.sum_all()? * (-1.0 / b as f64))?)
}

/// Embeddings of clips of `set` (indices), each whole (its central `max_frames` window when
/// longer), in batches of similar lengths. The set's normalised features are converted to the
/// encoder's own normalisation when the two differ.
pub fn embed_clips(
    enc: &StyleEncoder,
    set: &TrainSet,
    clips: &[usize],
    on_batch: &mut dyn FnMut(usize, usize),
) -> Result<Vec<Vec<f32>>> {
    if let Some(&i) = clips.iter().find(|&&i| i >= set.clips.len()) {
        return Err(TrainError::Data(format!("clip index {i} out of {}", set.clips.len())));
    }
    let (em, es) = enc.stats()?;
    if em.len() != FEATURE_DIM {
        return Err(TrainError::invalid(
            "style encoder",
            format!("feature_dim {} but the set has {FEATURE_DIM}", em.len()),
        ));
    }
    let same = em.iter().zip(&set.stats.mean).all(|(a, b)| a.to_bits() == b.to_bits())
        && es.iter().zip(&set.stats.std).all(|(a, b)| a.to_bits() == b.to_bits());
    let max = enc.config().max_frames;
    let window = |i: usize| -> Vec<[f32; FEATURE_DIM]> {
        let f = &set.clips[i].features;
        let len = f.len().min(max);
        let s = (f.len() - len) / 2;
        f[s..s + len]
            .iter()
            .map(|r| {
                if same {
                    *r
                } else {
                    std::array::from_fn(|k| (r[k] * set.stats.std[k] + set.stats.mean[k] - em[k]) / es[k])
                }
            })
            .collect()
    };
    let mut order: Vec<usize> = (0..clips.len()).collect();
    order.sort_by_key(|&k| set.clips[clips[k]].frames().min(max));
    let mut out = vec![Vec::new(); clips.len()];
    const BATCH: usize = 32;
    let total = order.len().div_ceil(BATCH);
    for (bi, chunk) in order.chunks(BATCH).enumerate() {
        let ws: Vec<Vec<[f32; FEATURE_DIM]>> = chunk.iter().map(|&k| window(clips[k])).collect();
        let refs: Vec<&[[f32; FEATURE_DIM]]> = ws.iter().map(|w| w.as_slice()).collect();
        let (x, m) = collate(&refs, enc.device())?;
        let e = enc.forward(&x, &m)?.to_vec2::<f32>()?;
        for (&k, v) in chunk.iter().zip(e) {
            out[k] = v;
        }
        on_batch(bi + 1, total);
    }
    Ok(out)
}

/// Style embeddings of every clip of `set` (for [`TrainSet::style_embeddings`]).
pub fn embed_set(enc: &StyleEncoder, set: &TrainSet, on_batch: &mut dyn FnMut(usize, usize)) -> Result<Vec<Vec<f32>>> {
    if enc.config().embed_dim != STYLE_DIM {
        return Err(TrainError::invalid(
            "style encoder",
            format!("embeds to {} values; the style stream takes {STYLE_DIM}", enc.config().embed_dim),
        ));
    }
    let all: Vec<usize> = (0..set.clips.len()).collect();
    embed_clips(enc, set, &all, on_batch)
}

fn unit(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    v.iter_mut().for_each(|x| *x /= n);
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Unit mean embedding per label (labels without clips are absent).
pub fn centroids(emb: &[Vec<f32>], labels: &[usize]) -> BTreeMap<usize, Vec<f32>> {
    let mut sums: BTreeMap<usize, Vec<f32>> = BTreeMap::new();
    for (e, &l) in emb.iter().zip(labels) {
        let s = sums.entry(l).or_insert_with(|| vec![0.0; e.len()]);
        s.iter_mut().zip(e).for_each(|(a, b)| *a += b);
    }
    sums.values_mut().for_each(|v| unit(v));
    sums
}

/// Scores embeddings against train centroids and train embeddings. `skip_self`: the query set
/// is the reference set (1-NN then skips the query itself).
fn score(
    emb: &[Vec<f32>],
    labels: &[usize],
    cents: &BTreeMap<usize, Vec<f32>>,
    ref_emb: &[Vec<f32>],
    ref_labels: &[usize],
    skip_self: bool,
    names: &[String],
) -> SplitAccuracy {
    let mut hit_c = 0usize;
    let mut hit_n = 0usize;
    let mut per: BTreeMap<usize, (usize, usize)> = BTreeMap::new();
    for (i, (e, &l)) in emb.iter().zip(labels).enumerate() {
        let best = cents.iter().max_by(|a, b| dot(e, a.1).total_cmp(&dot(e, b.1))).map(|(k, _)| *k);
        let ok = best == Some(l);
        hit_c += ok as usize;
        let p = per.entry(l).or_insert((0, 0));
        p.0 += 1;
        p.1 += ok as usize;
        let nn = ref_emb
            .iter()
            .enumerate()
            .filter(|(j, _)| !(skip_self && *j == i))
            .max_by(|a, b| dot(e, a.1).total_cmp(&dot(e, b.1)))
            .map(|(j, _)| ref_labels[j]);
        hit_n += (nn == Some(l)) as usize;
    }
    let n = emb.len().max(1) as f64;
    let balanced = if per.is_empty() {
        0.0
    } else {
        per.values().map(|(c, h)| *h as f64 / *c as f64).sum::<f64>() / per.len() as f64
    };
    SplitAccuracy {
        clips: emb.len(),
        nearest_centroid: hit_c as f64 / n,
        nearest_centroid_balanced: balanced,
        nearest_neighbour: hit_n as f64 / n,
        per_label: per
            .into_iter()
            .map(|(l, (c, h))| {
                (names.get(l).cloned().unwrap_or_else(|| format!("style-{l}")), (c, h as f64 / c as f64))
            })
            .collect(),
    }
}

/// Writes the encoder's weights (statistics included) and config into `dir` under the
/// checkpoint's file names.
pub fn save_encoder(dir: &Path, cfg: &StyleEncoderConfig, varmap: &VarMap) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    let bytes = mft::checkpoint::weights_to_bytes(varmap)?;
    let w = dir.join(STYLE_WEIGHTS_FILE);
    let tmp = dir.join(format!("{STYLE_WEIGHTS_FILE}.tmp"));
    std::fs::write(&tmp, bytes).map_err(|e| TrainError::io(&tmp, e))?;
    std::fs::rename(&tmp, &w).map_err(|e| TrainError::io(&w, e))?;
    let c = dir.join(STYLE_CONFIG_FILE);
    std::fs::write(&c, serde_json::to_string_pretty(cfg).expect("config serialises")).map_err(|e| TrainError::io(&c, e))
}

/// Loads an encoder from its weights and config files.
pub fn load_encoder_files(weights: &Path, config: &Path, _device: &Device) -> Result<StyleEncoder> {
    Ok(generation::bundle::load_style_encoder_files(weights, config)?)
}

/// The encoder files of a directory (a `train-style` output or an MFT checkpoint), checked to
/// exist.
pub fn encoder_files(dir: &Path) -> Result<(PathBuf, PathBuf)> {
    let w = dir.join(STYLE_WEIGHTS_FILE);
    let c = dir.join(STYLE_CONFIG_FILE);
    for p in [&w, &c] {
        if !p.is_file() {
            return Err(TrainError::checkpoint(
                dir,
                format!(
                    "no {} here: not a style encoder directory (write one with `motionlab train-style`)",
                    p.file_name().unwrap_or_default().to_string_lossy()
                ),
            ));
        }
    }
    Ok((w, c))
}

/// Loads the encoder of a directory.
pub fn load_encoder(dir: &Path, device: &Device) -> Result<StyleEncoder> {
    let (w, c) = encoder_files(dir)?;
    load_encoder_files(&w, &c, device)
}

/// Writes per-label centroids keyed by label name.
pub fn save_centroids(path: &Path, cents: &[(String, Vec<f32>)]) -> Result<()> {
    let mut t: HashMap<String, Tensor> = HashMap::new();
    for (name, v) in cents {
        t.insert(name.clone(), Tensor::from_vec(v.clone(), v.len(), &Device::Cpu)?);
    }
    candle_core::safetensors::save(&t, path).map_err(|e| TrainError::checkpoint(path, e.to_string()))
}

/// Reads per-label centroids, sorted by name; every vector must have `dim` values.
pub fn load_centroids(path: &Path, dim: usize) -> Result<Vec<(String, Vec<f32>)>> {
    if !path.is_file() {
        return Err(TrainError::checkpoint(path, "file is missing"));
    }
    let t =
        candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| TrainError::checkpoint(path, e.to_string()))?;
    let mut out = Vec::with_capacity(t.len());
    for (name, v) in t {
        let v = v.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
        if v.len() != dim {
            return Err(TrainError::checkpoint(
                path,
                format!("centroid `{name}` has {} values, expected {dim}", v.len()),
            ));
        }
        out.push((name, v));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

fn lr_at(o: &StyleTrainOptions, step: u64) -> f64 {
    if step < o.warmup_steps {
        return o.lr * (step + 1) as f64 / o.warmup_steps as f64;
    }
    let span = o.steps.saturating_sub(o.warmup_steps).max(1) as f64;
    let p = ((step - o.warmup_steps) as f64 / span).min(1.0);
    o.lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * p).cos()))
}

fn validate_options(o: &StyleTrainOptions) -> Result<()> {
    o.config.validate()?;
    let bad = |m: String| Err(TrainError::invalid("style training", m));
    if o.steps == 0 || o.steps > 10_000_000 {
        return bad(format!("steps {} (1 to 10^7)", o.steps));
    }
    if o.styles_per_batch < 2 || o.per_style < 2 || o.styles_per_batch * o.per_style > 4096 {
        return bad(format!(
            "{} styles × {} clips per batch: at least 2 × 2, at most 4096 items",
            o.styles_per_batch, o.per_style
        ));
    }
    if o.crop_min < 4 || o.crop_min > o.crop_max || o.crop_max > o.config.max_frames {
        return bad(format!(
            "crops {}..={} frames: need 4 ≤ min ≤ max ≤ max_frames {}",
            o.crop_min, o.crop_max, o.config.max_frames
        ));
    }
    // Written as what holds, so a NaN fails every comparison and is refused.
    let valid = o.lr > 0.0
        && o.lr < 1.0
        && o.temperature > 0.0
        && (0.0..1.0).contains(&o.label_smoothing)
        && o.ce_weight >= 0.0;
    if !valid {
        return bad("lr in (0, 1), temperature > 0, label smoothing in [0, 1), ce_weight ≥ 0".into());
    }
    Ok(())
}

/// Trains a style encoder on the labelled clips of `train`, scores it on `val` and `test`, and
/// writes the output directory (see the module doc). `names` are the style labels' names
/// (index = label). Stops early when `stop` is raised or the time cap is reached; the files
/// are written either way.
#[allow(clippy::too_many_arguments)]
pub fn train_style(
    set: &TrainSet,
    names: &[String],
    train: &[usize],
    val: &[usize],
    test: &[usize],
    opts: &StyleTrainOptions,
    out_dir: &Path,
    stop: &AtomicBool,
) -> Result<StyleReport> {
    validate_options(opts)?;
    set.validate()?;
    let device = Device::Cpu;
    let tr = LabelledClips::of(set, train);
    let n_styles = tr.items.iter().map(|x| x.1).max().map(|m| m + 1).unwrap_or(0).max(names.len());
    let sampler = BalancedSampler::new(&tr);
    if sampler.by_style.len() < 2 {
        return Err(TrainError::Data(format!(
            "{} style label(s) among the training clips; at least 2 needed",
            sampler.by_style.len()
        )));
    }
    std::fs::create_dir_all(out_dir).map_err(|e| TrainError::io(out_dir, e))?;

    let cfg = &opts.config;
    let varmap = VarMap::new();
    let enc = StyleEncoder::init_seeded(&varmap, cfg, opts.seed, &device)?;
    {
        let data = varmap.data().lock().expect("varmap lock");
        data[STATS_MEAN].set(&Tensor::from_vec(set.stats.mean.clone(), FEATURE_DIM, &device)?)?;
        data[STATS_STD].set(&Tensor::from_vec(set.stats.std.clone(), FEATURE_DIM, &device)?)?;
    }
    // The CE head, discarded after training.
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x5717_1E00);
    let bound = 1.0 / (cfg.embed_dim as f32).sqrt();
    let hw: Vec<f32> = (0..n_styles * cfg.embed_dim).map(|_| rng.random_range(-bound..bound)).collect();
    let hb: Vec<f32> = (0..n_styles).map(|_| rng.random_range(-bound..bound)).collect();
    let head_w = Var::from_tensor(&Tensor::from_vec(hw, (n_styles, cfg.embed_dim), &device)?)?;
    let head_b = Var::from_tensor(&Tensor::from_vec(hb, n_styles, &device)?)?;
    let mut vars: HashMap<String, Var> =
        vars_of(&varmap).into_iter().filter(|(k, _)| !k.starts_with("stats.")).collect();
    vars.insert("head.weight".into(), head_w.clone());
    vars.insert("head.bias".into(), head_b.clone());
    let mut opt =
        AdamW::new(&vars, AdamWParams { lr: opts.lr, weight_decay: opts.weight_decay, ..Default::default() })?;
    let head =
        |z: &Tensor| -> Result<Tensor> { Ok(z.matmul(&head_w.as_tensor().t()?)?.broadcast_add(head_b.as_tensor())?) };

    let va = LabelledClips::of(set, val);
    let lpath = out_dir.join(LOSSES_FILE);
    let mut lfile = std::fs::File::create(&lpath).map_err(|e| TrainError::io(&lpath, e))?;
    lfile.write_all(b"step,elapsed_s,contrastive,cross_entropy,lr\n").map_err(|e| TrainError::io(&lpath, e))?;

    let bar = progress_bar(opts);
    let start = Instant::now();
    let mut recent: Vec<(f64, f64)> = Vec::new();
    let mut head_val = Vec::new();
    let mut samples = 0u64;
    let mut step = 0u64;
    while step < opts.steps {
        if stop.load(Ordering::SeqCst) || opts.max_minutes.is_some_and(|m| start.elapsed().as_secs_f64() >= m * 60.0) {
            break;
        }
        let mut srng = ChaCha8Rng::seed_from_u64(opts.seed);
        srng.set_stream(step + 1);
        let picks = sampler.draw(opts.styles_per_batch, opts.per_style, &mut srng);
        let mut windows = Vec::with_capacity(picks.len());
        let mut labels = Vec::with_capacity(picks.len());
        for &(clip, style) in &picks {
            let f = &set.clips[clip].features;
            let hi = opts.crop_max.min(f.len());
            let lo = opts.crop_min.min(hi);
            let len = srng.random_range(lo..=hi);
            let s = srng.random_range(0..=f.len() - len);
            windows.push(&f[s..s + len]);
            labels.push(style);
        }
        let (x, m) = collate(&windows, &device)?;
        let z = enc.forward(&x, &m)?;
        let lc = supcon_loss(&z, &labels, opts.temperature)?;
        let le = smoothed_cross_entropy(&head(&z)?, &labels, opts.label_smoothing)?;
        let loss = (&lc + (&le * opts.ce_weight)?)?;
        opt.params.lr = lr_at(opts, step);
        opt.step(&loss.backward()?)?;
        let (vc, ve) = (lc.to_scalar::<f32>()? as f64, le.to_scalar::<f32>()? as f64);
        if !(vc.is_finite() && ve.is_finite()) {
            return Err(TrainError::invalid("loss", format!("non-finite style loss at step {}", step + 1)));
        }
        step += 1;
        samples += picks.len() as u64;
        recent.push((vc, ve));
        if recent.len() > 50 {
            recent.remove(0);
        }
        let el = start.elapsed().as_secs_f64();
        writeln!(lfile, "{step},{el:.3},{vc:.6},{ve:.6},{:.3e}", opt.params.lr)
            .map_err(|e| TrainError::io(&lpath, e))?;
        if opts.eval_every > 0 && (step.is_multiple_of(opts.eval_every) || step == opts.steps) && !va.items.is_empty() {
            let idx: Vec<usize> = va.items.iter().map(|x| x.0).collect();
            let emb = embed_clips(&enc, set, &idx, &mut |_, _| {})?;
            let flat: Vec<f32> = emb.iter().flatten().copied().collect();
            let logits = head(&Tensor::from_vec(flat, (emb.len(), cfg.embed_dim), &device)?)?;
            let pred = logits.argmax(D::Minus1)?.to_vec1::<u32>()?;
            let acc =
                pred.iter().zip(&va.items).filter(|(p, x)| **p as usize == x.1).count() as f64 / va.items.len() as f64;
            head_val.push((step, acc));
            let line = format!("step {step}: head val accuracy {:.1} %", 100.0 * acc);
            match &bar {
                Some(b) => b.println(line),
                None => eprintln!("{line}"),
            }
        }
        let msg = format!("supcon {vc:.3} | ce {ve:.3} | {:.1} samples/s", samples as f64 / el.max(1e-9));
        match &bar {
            Some(b) => {
                b.set_position(step);
                b.set_message(msg);
            }
            None => {
                if step.is_multiple_of(25) {
                    eprintln!("step {step}/{} | {msg} | {el:.0} s", opts.steps);
                }
            }
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let train_seconds = start.elapsed().as_secs_f64();
    save_encoder(out_dir, cfg, &varmap)?;

    // Scores: whole clips, centroids from the training clips.
    let t0 = Instant::now();
    let embed = |c: &LabelledClips| -> Result<(Vec<Vec<f32>>, Vec<usize>)> {
        let idx: Vec<usize> = c.items.iter().map(|x| x.0).collect();
        Ok((embed_clips(&enc, set, &idx, &mut |_, _| {})?, c.items.iter().map(|x| x.1).collect()))
    };
    let (tr_e, tr_l) = embed(&tr)?;
    let cents = centroids(&tr_e, &tr_l);
    let (va_e, va_l) = embed(&va)?;
    let (te_e, te_l) = embed(&LabelledClips::of(set, test))?;
    let report = StyleReport {
        options: opts.clone(),
        parameters: cfg.parameter_count(),
        steps_done: step,
        train_seconds,
        eval_seconds: t0.elapsed().as_secs_f64(),
        samples_per_s: samples as f64 / train_seconds.max(1e-9),
        manifest_hash: set.manifest_hash.clone(),
        final_contrastive: recent.iter().map(|r| r.0).sum::<f64>() / recent.len().max(1) as f64,
        final_cross_entropy: recent.iter().map(|r| r.1).sum::<f64>() / recent.len().max(1) as f64,
        head_val_accuracy: head_val,
        train: score(&tr_e, &tr_l, &cents, &tr_e, &tr_l, true, names),
        val: score(&va_e, &va_l, &cents, &tr_e, &tr_l, false, names),
        test: score(&te_e, &te_l, &cents, &tr_e, &tr_l, false, names),
    };
    let named: Vec<(String, Vec<f32>)> =
        cents.into_iter().map(|(l, v)| (names.get(l).cloned().unwrap_or_else(|| format!("style-{l}")), v)).collect();
    save_centroids(&out_dir.join(CENTROIDS_FILE), &named)?;
    let rpath = out_dir.join(REPORT_FILE);
    std::fs::write(&rpath, serde_json::to_string_pretty(&report).expect("report serialises"))
        .map_err(|e| TrainError::io(&rpath, e))?;
    Ok(report)
}

fn progress_bar(opts: &StyleTrainOptions) -> Option<indicatif::ProgressBar> {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    if !opts.progress || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return None;
    }
    let bar = ProgressBar::with_draw_target(Some(opts.steps), ProgressDrawTarget::stderr());
    let style = ProgressStyle::with_template("[{elapsed_precise}] {bar:30} {pos}/{len} steps (eta {eta}) {msg}")
        .expect("valid template");
    bar.set_style(style);
    Some(bar)
}
