//! The trained, frozen evaluator: training on the train split ([`fit`]), its directory
//! (`evaluator.safetensors` + `evaluator.json`), embeddings and label predictions, and its own
//! quality on the test split ([`self_quality`]).

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use motion::features::{FeatureRow, Stats, FEATURE_DIM};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use text::table::TextTable;
use text::HIDDEN;

use crate::metrics;
use crate::models::{motion_batch, Architecture, ConvNet, Networks, Params};
use crate::set::{EvalClip, EvalSet};
use crate::{EvalError, Result};

pub const WEIGHTS_FILE: &str = "evaluator.safetensors";
pub const CONFIG_FILE: &str = "evaluator.json";
pub const FORMAT: &str = "motionlab-evaluator/1";
/// InfoNCE temperature.
pub const TAU: f64 = 0.07;
/// Motions per forward when embedding or classifying.
const EMBED_BATCH: usize = 64;

/// How the evaluator is trained.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitOptions {
    /// Epochs over the train split's captioned clips for the contrastive model.
    pub contrastive_epochs: usize,
    /// Epochs over the labelled clips for each classifier.
    pub classifier_epochs: usize,
    pub batch: usize,
    pub lr: f64,
    pub weight_decay: f64,
    /// Random crops: the crop keeps at least this fraction of a clip (and at least 40 rows).
    pub min_crop: f32,
    /// Longest crop (rows) seen in training.
    pub max_frames: usize,
    pub seed: u64,
    /// How the classifiers are trained (absent in configs written before it existed: those
    /// classifiers trained with [`ClassifierOptions::legacy`]).
    #[serde(default = "ClassifierOptions::legacy")]
    pub classifier: ClassifierOptions,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            contrastive_epochs: 6,
            classifier_epochs: 12,
            batch: 64,
            lr: 1e-3,
            weight_decay: 1e-4,
            min_crop: 0.7,
            max_frames: 160,
            seed: 2026,
            classifier: ClassifierOptions::default(),
        }
    }
}

/// The classifiers' optimiser schedule and sampling.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClassifierOptions {
    /// Peak learning rate (AdamW).
    pub lr: f64,
    /// Linear warm-up steps from lr/10 to `lr`.
    pub warmup_steps: usize,
    /// The learning rate decays along a cosine to `lr · final_lr_fraction` at the last step
    /// (1 keeps it constant).
    pub final_lr_fraction: f64,
    /// Label balancing of the sampled batches: a clip is drawn with probability proportional to
    /// `n(label)^-balance`, `n(label)` being how many training clips carry its label (0: every
    /// clip equally often; 1: every label equally often).
    pub balance: f64,
}

impl Default for ClassifierOptions {
    fn default() -> Self {
        ClassifierOptions { lr: 2e-3, warmup_steps: 40, final_lr_fraction: 0.05, balance: 0.5 }
    }
}

impl ClassifierOptions {
    /// The schedule of the first evaluators: constant 1e-3, shuffled epochs without balancing.
    pub fn legacy() -> Self {
        ClassifierOptions { lr: 1e-3, warmup_steps: 0, final_lr_fraction: 1.0, balance: 0.0 }
    }

    /// Learning rate at `step` of `total`.
    pub fn lr_at(&self, step: usize, total: usize) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (0.1 + 0.9 * step as f64 / self.warmup_steps as f64);
        }
        let span = total.saturating_sub(self.warmup_steps).max(1);
        let p = ((step - self.warmup_steps) as f64 / span as f64).min(1.0);
        let f = self.final_lr_fraction;
        self.lr * (f + (1.0 - f) * 0.5 * (1.0 + (std::f64::consts::PI * p).cos()))
    }
}

/// Figures of one training run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitReport {
    pub contrastive_steps: usize,
    pub contrastive_loss_first: f64,
    pub contrastive_loss_last_epoch: f64,
    pub style_steps: usize,
    pub style_loss_last_epoch: f64,
    pub content_steps: usize,
    pub content_loss_last_epoch: f64,
    pub train_clips: usize,
    pub labelled_clips: usize,
    pub seconds: [f64; 3],
    pub threads: String,
}

/// The evaluator's own quality on the test split.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Quality {
    /// Ground-truth text → motion R-precision top-1/2/3 (groups of 32 with distinct keys);
    /// `None` when the test split has fewer than 32 distinct keys.
    pub r_precision: Option<[f64; 3]>,
    pub r_precision_rows: usize,
    /// MM-Dist and Diversity of the ground-truth test pairs (calibration).
    pub mm_dist: f64,
    pub diversity: f64,
    /// Classifier accuracies (%) on the labelled test clips and how many there are.
    pub style_accuracy: f64,
    pub content_accuracy: f64,
    pub labelled_test_clips: usize,
    /// The same on the train split (to see over-fitting).
    pub style_accuracy_train: f64,
    pub content_accuracy_train: f64,
    /// Mean per-label recall (%) on the labelled test clips (labels present there); absent in
    /// configs written before it was measured.
    #[serde(default)]
    pub style_accuracy_balanced: Option<f64>,
    #[serde(default)]
    pub content_accuracy_balanced: Option<f64>,
    pub seed: u64,
}

/// `evaluator.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvaluatorConfig {
    pub format: String,
    pub architecture: Architecture,
    pub styles: Vec<String>,
    pub contents: Vec<String>,
    /// Feature statistics the evaluator normalises with (the train split's).
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
    pub data_hash: String,
    pub fit: FitOptions,
    pub report: FitReport,
    pub quality: Option<Quality>,
}

/// The frozen evaluator.
pub struct Evaluator {
    pub config: EvaluatorConfig,
    nets: Networks,
    stats: Stats,
}

fn sentence_of(texts: &dyn TextTable, s: &str) -> Result<[f32; HIDDEN]> {
    texts.sentence(s).ok_or_else(|| EvalError::MissingText(s.to_string()))
}

/// A random crop of `clip` (at least `min_crop` of it and 40 rows, at most `max` rows).
fn crop<'a, R: Rng>(rows: &'a [FeatureRow], min_crop: f32, max: usize, rng: &mut R) -> &'a [FeatureRow] {
    let t = rows.len();
    let hi = t.min(max);
    let lo = ((t as f32 * min_crop).ceil() as usize).max(40).min(hi);
    let len = if lo >= hi { hi } else { rng.random_range(lo..=hi) };
    let start = rng.random_range(0..=t - len);
    &rows[start..start + len]
}

fn mean_f64(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn bar(len: u64, label: &str, show: bool) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(len);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})")
            .expect("template")
            .progress_chars("=> "),
    );
    pb.set_prefix(label.to_string());
    pb
}

/// Trains the three parts on `set.train` and returns the evaluator (without its quality).
pub fn fit(set: &EvalSet, texts: &dyn TextTable, opts: &FitOptions, progress: bool) -> Result<Evaluator> {
    if opts.batch < 2 || opts.max_frames < 8 {
        return Err(EvalError::invalid(
            "fit",
            format!("batch {} and max_frames {} are too small", opts.batch, opts.max_frames),
        ));
    }
    let arch = Architecture::default_for(set.styles.len(), set.contents.len(), opts.seed);
    let nets = Networks::new(&arch)?;
    let stats = set.stats.clone();
    let mut report = FitReport {
        threads: std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "unset".into()),
        ..Default::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0xe7a1);
    let adam = |lr| ParamsAdamW { lr, weight_decay: opts.weight_decay, ..Default::default() };
    let vars = |p: &Params| p.vars.iter().map(|(_, v)| v.clone()).collect::<Vec<_>>();

    // --- Contrastive model: clips with captions and their caption sentence vectors.
    let captioned: Vec<(&EvalClip, Vec<[f32; HIDDEN]>)> = set
        .train
        .iter()
        .filter(|c| !c.captions.is_empty())
        .map(|c| Ok((c, c.captions.iter().map(|s| sentence_of(texts, s)).collect::<Result<Vec<_>>>()?)))
        .collect::<Result<_>>()?;
    if captioned.len() < opts.batch {
        return Err(EvalError::Data(format!(
            "{} captioned training clips, fewer than one batch of {}",
            captioned.len(),
            opts.batch
        )));
    }
    report.train_clips = captioned.len();
    let steps_per_epoch = captioned.len() / opts.batch;
    let t0 = Instant::now();
    let mut opt = AdamW::new(vars(&nets.contrastive_params), adam(opts.lr))?;
    let pb = bar((opts.contrastive_epochs * steps_per_epoch) as u64, "contrastive", progress);
    let mut order: Vec<usize> = (0..captioned.len()).collect();
    for epoch in 0..opts.contrastive_epochs {
        order.shuffle(&mut rng);
        let mut losses = Vec::new();
        for chunk in order.chunks_exact(opts.batch) {
            let rows: Vec<&[FeatureRow]> = chunk
                .iter()
                .map(|&i| crop(&captioned[i].0.features, opts.min_crop, opts.max_frames, &mut rng))
                .collect();
            let sent: Vec<f32> = chunk
                .iter()
                .flat_map(|&i| {
                    let c = &captioned[i].1;
                    c[rng.random_range(0..c.len())]
                })
                .collect();
            let keys: Vec<&str> = chunk.iter().map(|&i| captioned[i].0.key.as_str()).collect();
            let m = nets.embed_motion(&motion_batch(&rows, &stats)?)?;
            let t = nets.text.forward(&Tensor::from_vec(sent, (chunk.len(), HIDDEN), &Device::Cpu)?)?;
            let loss = info_nce(&t, &m, &keys)?;
            opt.backward_step(&loss)?;
            let l = loss.to_scalar::<f32>()? as f64;
            if report.contrastive_steps == 0 {
                report.contrastive_loss_first = l;
            }
            report.contrastive_steps += 1;
            losses.push(l);
            pb.inc(1);
            pb.set_message(format!("epoch {} loss {l:.3}", epoch + 1));
        }
        report.contrastive_loss_last_epoch = mean_f64(&losses);
    }
    pb.finish();
    report.seconds[0] = t0.elapsed().as_secs_f64();

    // --- Classifiers on the labelled clips.
    let labelled: Vec<&EvalClip> = set.train.iter().filter(|c| c.style.is_some() && c.content.is_some()).collect();
    if labelled.len() < opts.batch {
        return Err(EvalError::Data(format!(
            "{} labelled training clips, fewer than one batch of {}",
            labelled.len(),
            opts.batch
        )));
    }
    report.labelled_clips = labelled.len();
    let t1 = Instant::now();
    let clf = |net: &ConvNet, params: &Params, label: &dyn Fn(&EvalClip) -> usize, name: &str, rng: &mut ChaCha8Rng| {
        let bar = bar((opts.classifier_epochs * (labelled.len() / opts.batch)) as u64, name, progress);
        let r = train_classifier(net, params, &labelled, label, &stats, opts, rng, &|l, step, epoch| {
            bar.inc(1);
            bar.set_message(format!("epoch {epoch} loss {l:.3} (step {step})"));
        });
        bar.finish();
        r
    };
    let (s, l) = clf(&nets.style, &nets.style_params, &|c| c.style.unwrap_or(0), "style", &mut rng)?;
    report.style_steps = s;
    report.style_loss_last_epoch = l;
    report.seconds[1] = t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    let (s, l) = clf(&nets.content, &nets.content_params, &|c| c.content.unwrap_or(0), "content", &mut rng)?;
    report.content_steps = s;
    report.content_loss_last_epoch = l;
    report.seconds[2] = t2.elapsed().as_secs_f64();

    let config = EvaluatorConfig {
        format: FORMAT.into(),
        architecture: arch,
        styles: set.styles.clone(),
        contents: set.contents.clone(),
        mean: stats.mean.clone(),
        std: stats.std.clone(),
        data_hash: set.data_hash.clone(),
        fit: opts.clone(),
        report,
        quality: None,
    };
    Ok(Evaluator { config, nets, stats })
}

/// Trains one classifier `net` (its parameters `params`) with cross-entropy on random crops of
/// `clips` labelled by `label`, for `opts.classifier_epochs · ⌊clips / batch⌋` AdamW steps with
/// the schedule and label balancing of `opts.classifier`. `step` is called after every step with
/// (loss, step, epoch), both counted from 1. Returns the steps done and the mean loss of the
/// last epoch.
#[allow(clippy::too_many_arguments)]
pub fn train_classifier(
    net: &ConvNet,
    params: &Params,
    clips: &[&EvalClip],
    label: &dyn Fn(&EvalClip) -> usize,
    stats: &Stats,
    opts: &FitOptions,
    rng: &mut ChaCha8Rng,
    step: &dyn Fn(f64, usize, usize),
) -> Result<(usize, f64)> {
    let co = &opts.classifier;
    if clips.len() < opts.batch || !(co.lr > 0.0 && co.balance.is_finite() && co.final_lr_fraction >= 0.0) {
        return Err(EvalError::invalid(
            "classifier",
            format!("{} clips for batches of {}, options {co:?}", clips.len(), opts.batch),
        ));
    }
    let vars = params.vars.iter().map(|(_, v)| v.clone()).collect::<Vec<_>>();
    let mut opt = AdamW::new(vars, ParamsAdamW { lr: co.lr, weight_decay: opts.weight_decay, ..Default::default() })?;
    let sampler = LabelSampler::new(&clips.iter().map(|c| label(c)).collect::<Vec<_>>(), co.balance);
    let steps_per_epoch = clips.len() / opts.batch;
    let total = opts.classifier_epochs * steps_per_epoch;
    let mut order: Vec<usize> = (0..clips.len()).collect();
    let (mut steps, mut last) = (0, f64::NAN);
    for epoch in 0..opts.classifier_epochs {
        order.shuffle(rng);
        let mut losses = Vec::new();
        for k in 0..steps_per_epoch {
            let chunk: Vec<usize> = if co.balance == 0.0 {
                order[k * opts.batch..(k + 1) * opts.batch].to_vec()
            } else {
                (0..opts.batch).map(|_| sampler.draw(rng)).collect()
            };
            let rows: Vec<&[FeatureRow]> =
                chunk.iter().map(|&i| crop(&clips[i].features, opts.min_crop, opts.max_frames, rng)).collect();
            let y: Vec<u32> = chunk.iter().map(|&i| label(clips[i]) as u32).collect();
            let b = motion_batch(&rows, stats)?;
            let logits = net.forward(&b.x, &b.lens)?;
            let loss = candle_nn::loss::cross_entropy(&logits, &Tensor::new(y, &Device::Cpu)?)?;
            opt.set_learning_rate(co.lr_at(steps, total));
            opt.backward_step(&loss)?;
            let l = loss.to_scalar::<f32>()? as f64;
            losses.push(l);
            steps += 1;
            step(l, steps, epoch + 1);
        }
        last = mean_f64(&losses);
    }
    Ok((steps, last))
}

/// Draws clip indices with probability proportional to `n(label)^-balance`.
struct LabelSampler {
    /// Cumulative weights, one per clip.
    cumulative: Vec<f64>,
}

impl LabelSampler {
    fn new(labels: &[usize], balance: f64) -> Self {
        let mut count: HashMap<usize, usize> = HashMap::new();
        labels.iter().for_each(|l| *count.entry(*l).or_default() += 1);
        let mut acc = 0.0;
        let cumulative = labels
            .iter()
            .map(|l| {
                acc += (count[l] as f64).powf(-balance);
                acc
            })
            .collect();
        LabelSampler { cumulative }
    }

    fn draw<R: Rng>(&self, rng: &mut R) -> usize {
        let total = *self.cumulative.last().expect("at least one clip");
        let u = rng.random_range(0.0..total);
        self.cumulative.partition_point(|&c| c <= u).min(self.cumulative.len() - 1)
    }
}

/// Mean per-label recall (%) over the labels present in `expected`.
pub fn balanced_accuracy(predicted: &[usize], expected: &[usize]) -> Result<f64> {
    metrics::accuracy(predicted, expected)?;
    let mut per: HashMap<usize, (usize, usize)> = HashMap::new();
    for (p, e) in predicted.iter().zip(expected) {
        let v = per.entry(*e).or_default();
        v.0 += usize::from(p == e);
        v.1 += 1;
    }
    Ok(100.0 * per.values().map(|(h, n)| *h as f64 / *n as f64).sum::<f64>() / per.len() as f64)
}

/// Symmetric InfoNCE over `(B, D)` unit text and motion embeddings with temperature [`TAU`];
/// items sharing a key are removed from each other's negatives.
pub fn info_nce(text: &Tensor, motion: &Tensor, keys: &[&str]) -> Result<Tensor> {
    let b = keys.len();
    let logits = (text.matmul(&motion.t()?)? / TAU)?;
    let mut mask = vec![0f32; b * b];
    for i in 0..b {
        for j in 0..b {
            if i != j && keys[i] == keys[j] {
                mask[i * b + j] = -1e4;
            }
        }
    }
    let logits = logits.broadcast_add(&Tensor::from_vec(mask, (b, b), &Device::Cpu)?)?;
    let target = Tensor::from_vec((0..b as u32).collect::<Vec<_>>(), b, &Device::Cpu)?;
    let a = candle_nn::loss::cross_entropy(&logits, &target)?;
    let c = candle_nn::loss::cross_entropy(&logits.t()?.contiguous()?, &target)?;
    Ok(((a + c)? * 0.5)?)
}

impl Evaluator {
    /// Writes `evaluator.safetensors` and `evaluator.json` into `dir` (created if missing).
    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| EvalError::io(dir, e))?;
        let w = dir.join(WEIGHTS_FILE);
        candle_core::safetensors::save(&self.nets.tensors(), &w)?;
        let c = dir.join(CONFIG_FILE);
        let text = serde_json::to_string_pretty(&self.config).expect("config serialises");
        std::fs::write(&c, text).map_err(|e| EvalError::io(&c, e))
    }

    /// Loads an evaluator directory written by [`Evaluator::save`].
    pub fn load(dir: &Path) -> Result<Self> {
        let c = dir.join(CONFIG_FILE);
        let text = std::fs::read_to_string(&c).map_err(|e| EvalError::io(&c, e))?;
        let config: EvaluatorConfig = serde_json::from_str(&text)
            .map_err(|e| EvalError::evaluator(&c, format!("not an evaluator config: {e}")))?;
        if config.format != FORMAT {
            return Err(EvalError::evaluator(&c, format!("format {:?}, expected {FORMAT:?}", config.format)));
        }
        if config.mean.len() != FEATURE_DIM
            || config.std.len() != FEATURE_DIM
            || config.std.iter().any(|s| !(s.is_finite() && *s > 0.0))
        {
            return Err(EvalError::evaluator(&c, "mean/std must have 263 values, std positive"));
        }
        if config.architecture.style.out != config.styles.len()
            || config.architecture.content.out != config.contents.len()
        {
            return Err(EvalError::evaluator(&c, "classifier widths do not match the label vocabularies"));
        }
        let nets = Networks::new(&config.architecture)?;
        let w = dir.join(WEIGHTS_FILE);
        let tensors: HashMap<String, Tensor> =
            candle_core::safetensors::load(&w, &Device::Cpu).map_err(|e| EvalError::evaluator(&w, e.to_string()))?;
        nets.load(&tensors).map_err(|e| EvalError::evaluator(&w, e))?;
        let stats = Stats { mean: config.mean.clone(), std: config.std.clone() };
        Ok(Evaluator { config, nets, stats })
    }

    /// Runs `f` over batches of motions sorted by length (less padding), in input order.
    fn batched(
        &self,
        motions: &[&[FeatureRow]],
        f: &dyn Fn(&crate::models::MotionBatch) -> Result<Tensor>,
    ) -> Result<Vec<Vec<f32>>> {
        let mut order: Vec<usize> = (0..motions.len()).collect();
        order.sort_by_key(|&i| motions[i].len());
        let mut out = vec![Vec::new(); motions.len()];
        for chunk in order.chunks(EMBED_BATCH) {
            let rows: Vec<&[FeatureRow]> = chunk.iter().map(|&i| motions[i]).collect();
            let y = f(&motion_batch(&rows, &self.stats)?)?.to_dtype(DType::F32)?.to_vec2::<f32>()?;
            for (k, &i) in chunk.iter().enumerate() {
                out[i] = y[k].clone();
            }
        }
        Ok(out)
    }

    /// `E_m` embeddings (unit rows of 256) of raw feature sequences.
    pub fn embed_motions(&self, motions: &[&[FeatureRow]]) -> Result<Vec<Vec<f32>>> {
        self.batched(motions, &|b| self.nets.embed_motion(b))
    }

    /// `E_t` embeddings (unit rows of 256) of MiniLM sentence vectors.
    pub fn embed_sentences(&self, sentences: &[[f32; HIDDEN]]) -> Result<Vec<Vec<f32>>> {
        if sentences.is_empty() {
            return Ok(Vec::new());
        }
        let flat: Vec<f32> = sentences.iter().flatten().copied().collect();
        Ok(self
            .nets
            .text
            .forward(&Tensor::from_vec(flat, (sentences.len(), HIDDEN), &Device::Cpu)?)?
            .to_vec2::<f32>()?)
    }

    fn argmax(rows: Vec<Vec<f32>>) -> Vec<usize> {
        rows.iter()
            .map(|r| r.iter().enumerate().fold((0, f32::NEG_INFINITY), |a, (i, &v)| if v > a.1 { (i, v) } else { a }).0)
            .collect()
    }

    /// Predicted style labels.
    pub fn classify_style(&self, motions: &[&[FeatureRow]]) -> Result<Vec<usize>> {
        Ok(Self::argmax(self.batched(motions, &|b| self.nets.style.forward(&b.x, &b.lens))?))
    }

    /// Predicted content labels.
    pub fn classify_content(&self, motions: &[&[FeatureRow]]) -> Result<Vec<usize>> {
        Ok(Self::argmax(self.batched(motions, &|b| self.nets.content.forward(&b.x, &b.lens))?))
    }
}

/// The evaluator's quality on the test split: ground-truth text → motion R-precision with one
/// seeded caption per clip, MM-Dist, Diversity, and classifier accuracies (test and train).
pub fn self_quality(ev: &Evaluator, set: &EvalSet, texts: &dyn TextTable, seed: u64) -> Result<Quality> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let test: Vec<&EvalClip> = set.test.iter().filter(|c| c.single && !c.captions.is_empty()).collect();
    let rows: Vec<&[FeatureRow]> = test.iter().map(|c| c.features.as_slice()).collect();
    let m = ev.embed_motions(&rows)?;
    let sents: Vec<[f32; HIDDEN]> = test
        .iter()
        .map(|c| sentence_of(texts, &c.captions[rng.random_range(0..c.captions.len())]))
        .collect::<Result<_>>()?;
    let t = ev.embed_sentences(&sents)?;
    let keys: Vec<String> = test.iter().map(|c| c.key.clone()).collect();
    let (r, n) = match metrics::r_precision(&t, &m, &keys, 32, &mut rng) {
        Ok((r, n)) => (Some(r), n),
        Err(_) => (None, 0),
    };
    // (style %, content %, clips, balanced style %, balanced content %)
    type Accuracies = (f64, f64, usize, Option<f64>, Option<f64>);
    let acc = |clips: Vec<&EvalClip>| -> Result<Accuracies> {
        let rows: Vec<&[FeatureRow]> = clips.iter().map(|c| c.features.as_slice()).collect();
        if rows.is_empty() {
            return Ok((f64::NAN, f64::NAN, 0, None, None));
        }
        let s = ev.classify_style(&rows)?;
        let k = ev.classify_content(&rows)?;
        let ys: Vec<usize> = clips.iter().map(|c| c.style.unwrap_or(0)).collect();
        let yk: Vec<usize> = clips.iter().map(|c| c.content.unwrap_or(0)).collect();
        Ok((
            metrics::accuracy(&s, &ys)?,
            metrics::accuracy(&k, &yk)?,
            clips.len(),
            Some(balanced_accuracy(&s, &ys)?),
            Some(balanced_accuracy(&k, &yk)?),
        ))
    };
    let (sa, ca, nl, sb, cb) =
        acc(set.test.iter().filter(|c| c.single && c.style.is_some() && c.content.is_some()).collect())?;
    let (sat, cat, _, _, _) = acc(set.train.iter().filter(|c| c.style.is_some() && c.content.is_some()).collect())?;
    Ok(Quality {
        r_precision: r,
        r_precision_rows: n,
        mm_dist: metrics::mm_dist(&t, &m)?,
        diversity: metrics::diversity(&m, 300, &mut rng)?,
        style_accuracy: sa,
        content_accuracy: ca,
        labelled_test_clips: nl,
        style_accuracy_train: sat,
        content_accuracy_train: cat,
        style_accuracy_balanced: sb,
        content_accuracy_balanced: cb,
        seed,
    })
}

impl Evaluator {
    /// Records the quality in the config (saved with [`Evaluator::save`]).
    pub fn set_quality(&mut self, q: Quality) {
        self.config.quality = Some(q);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::{ConvNetConfig, ConvSpec, MOTION_DIM};

    #[test]
    fn the_sampler_balances_labels_as_asked() {
        let labels: Vec<usize> = (0..100).map(|i| usize::from(i >= 90)).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let share = |balance: f64, rng: &mut ChaCha8Rng| {
            let s = LabelSampler::new(&labels, balance);
            (0..20_000).filter(|_| labels[s.draw(rng)] == 1).count() as f64 / 20_000.0
        };
        assert!((share(0.0, &mut rng) - 0.1).abs() < 0.015);
        assert!((share(1.0, &mut rng) - 0.5).abs() < 0.015);
        // n^-1/2: 10·10^-½ / (10·10^-½ + 90·90^-½) = 0.25
        assert!((share(0.5, &mut rng) - 0.25).abs() < 0.015);
    }

    #[test]
    fn the_schedule_warms_up_and_decays() {
        let o = ClassifierOptions { lr: 1.0, warmup_steps: 10, final_lr_fraction: 0.1, balance: 0.0 };
        assert!((o.lr_at(0, 110) - 0.1).abs() < 1e-12);
        assert!((o.lr_at(10, 110) - 1.0).abs() < 1e-12);
        assert!((o.lr_at(60, 110) - 0.55).abs() < 1e-12);
        assert!((o.lr_at(110, 110) - 0.1).abs() < 1e-12);
        let c = ClassifierOptions::legacy();
        assert_eq!(c.lr_at(0, 10), c.lr_at(9, 10));
        assert_eq!(balanced_accuracy(&[0, 0, 0, 1], &[0, 0, 0, 0]).unwrap(), 75.0);
        assert_eq!(balanced_accuracy(&[0, 0, 0, 0], &[0, 0, 0, 1]).unwrap(), 50.0);
    }

    /// Three labels told apart only by the frequency of an oscillation in a few columns: a
    /// classifier trained with the default schedule must fit them (it did not while the
    /// convolutions' gradients were wrong).
    #[test]
    fn a_classifier_learns_a_separable_toy_task() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let clips: Vec<EvalClip> = (0..48)
            .map(|i| {
                let label = i % 3;
                let len = rng.random_range(40..60);
                let phase: f32 = rng.random_range(0.0..std::f32::consts::TAU);
                let features: Vec<FeatureRow> = (0..len)
                    .map(|t| {
                        std::array::from_fn(|k| {
                            let noise: f32 = rng.random_range(-0.5..0.5);
                            if k < 8 {
                                (t as f32 * 0.25 * (label + 1) as f32 + phase + k as f32).sin() + noise
                            } else {
                                noise
                            }
                        })
                    })
                    .collect();
                EvalClip {
                    id: format!("c{i}"),
                    joints: vec![[[0.0; 3]; motion::NUM_JOINTS]; len],
                    features,
                    captions: vec![],
                    content: Some(0),
                    style: Some(label),
                    key: format!("k{i}"),
                    single: true,
                }
            })
            .collect();
        let refs: Vec<&EvalClip> = clips.iter().collect();
        let stats = Stats { mean: vec![0.0; FEATURE_DIM], std: vec![1.0; FEATURE_DIM] };
        let cfg = ConvNetConfig {
            layers: vec![ConvSpec { out: 16, kernel: 5, stride: 2 }, ConvSpec { out: 16, kernel: 3, stride: 1 }],
            out: 3,
        };
        let mut p = Params::default();
        let net = ConvNet::new(&cfg, MOTION_DIM, "toy", &mut p, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let opts = FitOptions {
            classifier_epochs: 15,
            batch: 8,
            classifier: ClassifierOptions { warmup_steps: 5, ..Default::default() },
            ..Default::default()
        };
        let (steps, last) =
            train_classifier(&net, &p, &refs, &|c| c.style.unwrap(), &stats, &opts, &mut rng, &|_, _, _| {}).unwrap();
        assert_eq!(steps, 15 * 6);
        let b = motion_batch(&refs.iter().map(|c| c.features.as_slice()).collect::<Vec<_>>(), &stats).unwrap();
        let pred: Vec<usize> = net
            .forward(&b.x, &b.lens)
            .unwrap()
            .argmax(1)
            .unwrap()
            .to_vec1::<u32>()
            .unwrap()
            .into_iter()
            .map(|v| v as usize)
            .collect();
        let truth: Vec<usize> = refs.iter().map(|c| c.style.unwrap()).collect();
        let acc = metrics::accuracy(&pred, &truth).unwrap();
        assert!(acc >= 95.0 && last < 0.8, "train accuracy {acc} %, last-epoch loss {last}");
    }
}
