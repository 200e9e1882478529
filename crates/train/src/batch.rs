//! Batches per task: one task per batch, random crops to multiples of 4 frames (at most 196),
//! padding with frame masks, hints from the target's recovered joints, text token states and
//! instruction vectors from the text table.
//!
//! Shapes of a collated batch of B items (see [`mft::FlowBatch`]): target `(B, T, 263)` with mask
//! `(B, T)`; source `(B, Ts, 263)` + `(B, Ts)`; text `(B, L, 384)` + `(B, L)`; hint `(B, T, 66)` +
//! `(B, T)`; style `(B, 256)` + `(B)`; instruction `(B, 384)`. T, Ts and L are the largest
//! lengths in the batch; padded entries are zero and masked.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use data::masks::{self, HINT_DIM};
use data::task::{HintKind, Task, TrainingData};
use mft::FlowBatch;
use motion::features::{FeatureRow, FEATURE_DIM};
use rand::distr::weighted::WeightedIndex;
use rand::distr::Distribution;
use rand::seq::IndexedRandom;
use rand::Rng;
use text::HIDDEN;

use crate::set::{PairKind, Selection, TrainSet, STYLE_DIM};
use crate::texts::TextTable;
use crate::{Result, TrainError};

/// Longest crop (frames) and the unit every crop length is a multiple of.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropConfig {
    pub max_frames: usize,
    pub unit: usize,
}

impl Default for CropConfig {
    fn default() -> Self {
        CropConfig { max_frames: 196, unit: 4 }
    }
}

/// A crop length for `avail` frames: the largest multiple of `unit` ≤ min(avail, max), one unit
/// shorter with probability 1/3 (HumanML3D's loader). Needs `avail ≥ unit`.
pub fn crop_len<R: Rng + ?Sized>(avail: usize, cfg: CropConfig, rng: &mut R) -> usize {
    let l = (avail.min(cfg.max_frames) / cfg.unit) * cfg.unit;
    if l > cfg.unit && rng.random_bool(1.0 / 3.0) {
        l - cfg.unit
    } else {
        l
    }
}

/// A random window `(start, len)` of a single clip.
pub fn single_crop<R: Rng + ?Sized>(frames: usize, cfg: CropConfig, rng: &mut R) -> (usize, usize) {
    let len = crop_len(frames, cfg, rng);
    let start = rng.random_range(0..=frames - len);
    (start, len)
}

/// The official proportional crop of a pair: fraction f ~ U(0.5, 1) and relative start
/// r ~ U(0, 1 − f) shared by source and target, each window then cut to a multiple of the unit.
pub fn proportional_crop<R: Rng + ?Sized>(
    source_frames: usize,
    target_frames: usize,
    cfg: CropConfig,
    rng: &mut R,
) -> ((usize, usize), (usize, usize)) {
    let f: f64 = rng.random_range(0.5..=1.0);
    let r: f64 = if f < 1.0 { rng.random_range(0.0..(1.0 - f)) } else { 0.0 };
    let mut window = |n: usize| {
        let w = ((f * n as f64).round() as usize).clamp(cfg.unit.min(n), n);
        let s = ((r * n as f64).floor() as usize).min(n - w);
        (s, crop_len(w, cfg, &mut *rng))
    };
    let s = window(source_frames);
    let t = window(target_frames);
    (s, t)
}

/// A pool of items (clips or pairs) drawn with tempered label balance.
///
/// Items are grouped by the content label of their target clip, then by its style label.
/// A draw picks a content with probability ∝ n_c^α, a style within it ∝ n_cs^α, then an item of
/// that (content, style) group uniformly. α = 1 is the plain uniform draw over items; α = 0 makes
/// every content equally likely (a 1-take kick as often as a 400-take walk) and every style
/// equally likely within it. Unlabelled clips form one content and one style of their own.
#[derive(Clone, Debug)]
pub struct BalancedPool {
    items: Vec<usize>,
    /// Per content: its style groups, each a list of indices into `items`.
    groups: Vec<Vec<Vec<usize>>>,
    content_draw: Option<WeightedIndex<f64>>,
    style_draw: Vec<Option<WeightedIndex<f64>>>,
    /// α = 1: every item equally likely, drawn directly.
    uniform: bool,
}

impl BalancedPool {
    /// Groups `items` by `labels(item) = (content, style)` with balance exponent `alpha` in [0, 1].
    pub fn new(
        items: Vec<usize>,
        alpha: f64,
        labels: impl Fn(usize) -> (Option<usize>, Option<usize>),
    ) -> Result<Self> {
        if !(0.0..=1.0).contains(&alpha) {
            return Err(TrainError::invalid(
                "balance",
                format!("{alpha} (0 = every content equally likely, 1 = every clip; 0 to 1 allowed)"),
            ));
        }
        let mut by_content: std::collections::BTreeMap<
            Option<usize>,
            std::collections::BTreeMap<Option<usize>, Vec<usize>>,
        > = Default::default();
        for (k, &item) in items.iter().enumerate() {
            let (c, s) = labels(item);
            by_content.entry(c).or_default().entry(s).or_default().push(k);
        }
        let groups: Vec<Vec<Vec<usize>>> = by_content.into_values().map(|m| m.into_values().collect()).collect();
        let tempered = |n: usize| (n as f64).powf(alpha);
        let weighted = |w: Vec<f64>| if w.is_empty() { None } else { WeightedIndex::new(w).ok() };
        if alpha == 1.0 {
            // The plain uniform draw (one random number per draw, as before balancing existed).
            return Ok(BalancedPool {
                groups: Vec::new(),
                content_draw: None,
                style_draw: Vec::new(),
                items,
                uniform: true,
            });
        }
        let content_draw = weighted(groups.iter().map(|g| tempered(g.iter().map(Vec::len).sum())).collect());
        let style_draw = groups.iter().map(|g| weighted(g.iter().map(|s| tempered(s.len())).collect())).collect();
        Ok(BalancedPool { items, groups, content_draw, style_draw, uniform: false })
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Draws one item; `None` only for an empty pool.
    pub fn draw<R: Rng + ?Sized>(&self, rng: &mut R) -> Option<usize> {
        if self.uniform {
            return self.items.choose(rng).copied();
        }
        let c = self.content_draw.as_ref()?.sample(rng);
        let s = self.style_draw[c].as_ref()?.sample(rng);
        let k = *self.groups[c][s].choose(rng)?;
        Some(self.items[k])
    }
}

/// One item before collation.
#[derive(Clone, Debug)]
pub struct Sample {
    /// Clean normalised target rows.
    pub target: Vec<FeatureRow>,
    /// Source rows and their visibility (invisible rows are zeroed).
    pub source: Option<(Vec<FeatureRow>, Vec<bool>)>,
    /// Text whose token states feed the text stream.
    pub text: Option<String>,
    /// Hint rows (`66` each, aligned with the target) and their validity.
    pub hint: Option<(Vec<[f32; HINT_DIM]>, Vec<bool>)>,
    /// Style embedding.
    pub style: Option<Vec<f32>>,
}

/// Draws and collates batches of any task from a [`TrainSet`].
pub struct Batcher<'a> {
    set: &'a TrainSet,
    texts: &'a dyn TextTable,
    device: Device,
    pub crop: CropConfig,
    /// Clips usable as single samples.
    singles: BalancedPool,
    captioned: BalancedPool,
    edit_pairs: BalancedPool,
    transfer_pairs: BalancedPool,
    /// (target, style reference) candidates of style generation.
    style_gen: Vec<(usize, Vec<usize>)>,
    /// Indices into `style_gen`, balanced by the target's labels.
    style_gen_pool: BalancedPool,
}

impl<'a> Batcher<'a> {
    /// A batcher over every clip and pair of `set`.
    pub fn new(set: &'a TrainSet, texts: &'a dyn TextTable, device: &Device) -> Result<Self> {
        Self::with_selection(set, texts, device, &Selection::all(set))
    }

    /// A batcher over some single clips and some pairs of `set`, drawing every clip equally often.
    pub fn with_selection(
        set: &'a TrainSet,
        texts: &'a dyn TextTable,
        device: &Device,
        sel: &Selection,
    ) -> Result<Self> {
        Self::balanced(set, texts, device, sel, 1.0)
    }

    /// [`Batcher::with_selection`] with label balance `alpha` (see [`BalancedPool`]): clips, edit
    /// pairs, style triplets and style targets are drawn by the labels of their target clip.
    pub fn balanced(
        set: &'a TrainSet,
        texts: &'a dyn TextTable,
        device: &Device,
        sel: &Selection,
        alpha: f64,
    ) -> Result<Self> {
        set.validate()?;
        let crop = CropConfig::default();
        if let Some(&i) = sel.clips.iter().find(|&&i| i >= set.clips.len()) {
            return Err(TrainError::Data(format!("clip index {i} out of {}", set.clips.len())));
        }
        if let Some(&i) = sel.pairs.iter().find(|&&i| i >= set.pairs.len()) {
            return Err(TrainError::Data(format!("pair index {i} out of {}", set.pairs.len())));
        }
        let singles: Vec<usize> = sel.clips.clone();
        let captioned: Vec<usize> = singles.iter().copied().filter(|&i| !set.clips[i].captions.is_empty()).collect();
        let edit_pairs: Vec<usize> = sel
            .pairs
            .iter()
            .copied()
            .filter(|&i| {
                let p = &set.pairs[i];
                matches!(p.kind, PairKind::ES | PairKind::EM | PairKind::ER | PairKind::EC) && !p.texts.is_empty()
            })
            .collect();
        let has_style = set.style_embeddings.is_some();
        let transfer_pairs: Vec<usize> = if has_style {
            sel.pairs
                .iter()
                .copied()
                .filter(|&i| set.pairs[i].kind == PairKind::TS && set.pairs[i].style_ref.is_some())
                .collect()
        } else {
            Vec::new()
        };
        // Style generation: explicit GS pairs, else built from the style labels.
        let mut style_gen: Vec<(usize, Vec<usize>)> = Vec::new();
        if has_style {
            let mut by_target: HashMap<usize, Vec<usize>> = HashMap::new();
            for p in sel.pairs.iter().map(|&i| &set.pairs[i]).filter(|p| p.kind == PairKind::GS) {
                if let Some(s) = p.style_ref {
                    by_target.entry(p.target).or_default().push(s);
                }
            }
            if by_target.is_empty() {
                let mut by_style: HashMap<usize, Vec<usize>> = HashMap::new();
                for &i in &singles {
                    if let Some(s) = set.clips[i].style {
                        by_style.entry(s).or_default().push(i);
                    }
                }
                for &i in &singles {
                    let Some(s) = set.clips[i].style else { continue };
                    let same: Vec<usize> = by_style[&s].iter().copied().filter(|&j| j != i).collect();
                    let other_content: Vec<usize> =
                        same.iter().copied().filter(|&j| set.clips[j].content != set.clips[i].content).collect();
                    let refs = if other_content.is_empty() { same } else { other_content };
                    if !refs.is_empty() {
                        by_target.insert(i, refs);
                    }
                }
            }
            style_gen = by_target.into_iter().collect();
            style_gen.sort_by_key(|(t, _)| *t);
        }
        let clip_labels = |c: usize| (set.clips[c].content, set.clips[c].style);
        let pair_labels = |p: usize| clip_labels(set.pairs[p].target);
        let style_gen_pool = BalancedPool::new((0..style_gen.len()).collect(), alpha, |k| clip_labels(style_gen[k].0))?;
        Ok(Batcher {
            set,
            texts,
            device: device.clone(),
            crop,
            singles: BalancedPool::new(singles, alpha, clip_labels)?,
            captioned: BalancedPool::new(captioned, alpha, clip_labels)?,
            edit_pairs: BalancedPool::new(edit_pairs, alpha, pair_labels)?,
            transfer_pairs: BalancedPool::new(transfer_pairs, alpha, pair_labels)?,
            style_gen,
            style_gen_pool,
        })
    }

    /// Whether the set holds the data this task needs.
    pub fn can_serve(&self, task: Task) -> bool {
        match task.training_data() {
            TrainingData::Single => !self.singles.is_empty(),
            TrainingData::SingleWithCaption => !self.captioned.is_empty(),
            TrainingData::EditPairs => !self.edit_pairs.is_empty(),
            TrainingData::StyleTriplets => !self.transfer_pairs.is_empty(),
            TrainingData::StyleGeneration => !self.style_gen.is_empty(),
        }
    }

    /// Every task this batcher can serve.
    pub fn available_tasks(&self) -> Vec<Task> {
        Task::ALL.into_iter().filter(|&t| self.can_serve(t)).collect()
    }

    fn rows(&self, clip: usize, start: usize, len: usize) -> Vec<FeatureRow> {
        self.set.clips[clip].features[start..start + len].to_vec()
    }

    fn hint_for<R: Rng + ?Sized>(
        &self,
        kind: HintKind,
        prompt: &str,
        clip: usize,
        start: usize,
        len: usize,
        rng: &mut R,
    ) -> Result<(Vec<[f32; HINT_DIM]>, Vec<bool>)> {
        let joints = self.set.window_joints(clip, start, len);
        let mask = masks::hint_mask(kind, prompt, len, rng)?;
        Ok(masks::build_hint(&joints, &mask, &self.set.joint_stats.mean, &self.set.joint_stats.std)?)
    }

    fn style_of(&self, clip: usize) -> Result<Vec<f32>> {
        let e = self.set.style_embeddings.as_ref().ok_or_else(|| TrainError::Data("no style embeddings".into()))?;
        Ok(e[clip].clone())
    }

    /// Draws one item of `task`.
    pub fn sample<R: Rng + ?Sized>(&self, task: Task, rng: &mut R) -> Result<Sample> {
        if !self.can_serve(task) {
            return Err(TrainError::Data(format!("no training data for task {task} ({:?})", task.training_data())));
        }
        let streams = task.streams();
        let cfg = self.crop;
        let set = self.set;
        match task.training_data() {
            TrainingData::Single | TrainingData::SingleWithCaption => {
                let pool = if task.training_data() == TrainingData::Single { &self.singles } else { &self.captioned };
                let clip = pool.draw(rng).expect("non-empty pool");
                let (start, len) = single_crop(set.clips[clip].frames(), cfg, rng);
                let target = self.rows(clip, start, len);
                let text = if streams.text {
                    Some(set.clips[clip].captions.choose(rng).expect("captioned").clone())
                } else {
                    None
                };
                let source = match task {
                    Task::Reconstruction => Some((target.clone(), vec![true; len])),
                    Task::MaskedReconstruction => {
                        let vis = masks::masked_frames(len, rng)?;
                        let rows =
                            target.iter().zip(&vis).map(|(r, &v)| if v { *r } else { [0.0; FEATURE_DIM] }).collect();
                        Some((rows, vis))
                    }
                    _ => None,
                };
                let hint = match task.hint_kind() {
                    Some(kind) => Some(self.hint_for(kind, text.as_deref().unwrap_or(""), clip, start, len, rng)?),
                    None => None,
                };
                Ok(Sample { target, source, text, hint, style: None })
            }
            TrainingData::EditPairs => {
                let p = &set.pairs[self.edit_pairs.draw(rng).expect("non-empty")];
                let (base, src_frames) = match p.source_range {
                    Some((a, b)) => (a, b - a),
                    None => (0, set.clips[p.source].frames()),
                };
                let ((s0, sl), (t0, tl)) = proportional_crop(src_frames, set.clips[p.target].frames(), cfg, rng);
                let s0 = base + s0;
                let edit = p.texts.choose(rng).expect("edit texts").clone();
                let hint = match task.hint_kind() {
                    Some(kind) => Some(self.hint_for(kind, &edit, p.target, t0, tl, rng)?),
                    None => None,
                };
                Ok(Sample {
                    target: self.rows(p.target, t0, tl),
                    source: Some((self.rows(p.source, s0, sl), vec![true; sl])),
                    text: if streams.text { Some(edit) } else { None },
                    hint,
                    style: None,
                })
            }
            TrainingData::StyleTriplets => {
                let p = &set.pairs[self.transfer_pairs.draw(rng).expect("non-empty")];
                let ((s0, sl), (t0, tl)) =
                    proportional_crop(set.clips[p.source].frames(), set.clips[p.target].frames(), cfg, rng);
                Ok(Sample {
                    target: self.rows(p.target, t0, tl),
                    source: Some((self.rows(p.source, s0, sl), vec![true; sl])),
                    text: None,
                    hint: None,
                    style: Some(self.style_of(p.style_ref.expect("TS pairs have a style clip"))?),
                })
            }
            TrainingData::StyleGeneration => {
                let (target, refs) = &self.style_gen[self.style_gen_pool.draw(rng).expect("non-empty")];
                let style_ref = *refs.choose(rng).expect("non-empty refs");
                let (start, len) = single_crop(set.clips[*target].frames(), cfg, rng);
                Ok(Sample {
                    target: self.rows(*target, start, len),
                    source: None,
                    text: None,
                    hint: None,
                    style: Some(self.style_of(style_ref)?),
                })
            }
        }
    }

    /// Pads and stacks samples of one task into a [`FlowBatch`].
    pub fn collate(&self, task: Task, samples: &[Sample]) -> Result<FlowBatch> {
        collate(task, samples, self.texts, &self.device)
    }

    /// Draws `size` items of `task` and collates them.
    pub fn batch<R: Rng + ?Sized>(&self, task: Task, size: usize, rng: &mut R) -> Result<FlowBatch> {
        if size == 0 {
            return Err(TrainError::invalid("batch size", "must be at least 1"));
        }
        let samples = (0..size).map(|_| self.sample(task, rng)).collect::<Result<Vec<_>>>()?;
        self.collate(task, &samples)
    }
}

fn pad_rows(rows: &[FeatureRow], t: usize, out: &mut Vec<f32>) {
    for r in rows {
        out.extend_from_slice(r);
    }
    out.resize(out.len() + (t - rows.len()) * FEATURE_DIM, 0.0);
}

fn mask_row(valid: impl Iterator<Item = bool>, t: usize, out: &mut Vec<f32>) {
    let start = out.len();
    out.extend(valid.map(|v| if v { 1.0 } else { 0.0 }));
    out.resize(start + t, 0.0);
}

/// Pads and stacks samples into a [`FlowBatch`] (see the module doc for shapes). Every sample
/// must carry exactly the streams `task` needs.
pub fn collate(task: Task, samples: &[Sample], texts: &dyn TextTable, device: &Device) -> Result<FlowBatch> {
    let b = samples.len();
    if b == 0 {
        return Err(TrainError::invalid("batch", "no samples"));
    }
    let streams = task.streams();
    for (i, s) in samples.iter().enumerate() {
        if s.source.is_some() != streams.source
            || s.text.is_some() != streams.text
            || s.hint.is_some() != streams.hint
            || s.style.is_some() != streams.style
        {
            return Err(TrainError::invalid("batch", format!("sample {i} does not carry the streams of task {task}")));
        }
        if s.target.is_empty() {
            return Err(TrainError::invalid("batch", format!("sample {i} has an empty target")));
        }
    }
    let instr = task.instruction();
    let iv = texts.sentence(instr).ok_or_else(|| TrainError::MissingText(instr.to_string()))?;
    let instruction = Tensor::from_vec(iv.repeat(b), (b, HIDDEN), device)?;

    let t = samples.iter().map(|s| s.target.len()).max().expect("b > 0");
    let mut x0 = Vec::with_capacity(b * t * FEATURE_DIM);
    let mut tm = Vec::with_capacity(b * t);
    for s in samples {
        pad_rows(&s.target, t, &mut x0);
        mask_row(s.target.iter().map(|_| true), t, &mut tm);
    }
    let x0 = Tensor::from_vec(x0, (b, t, FEATURE_DIM), device)?;
    let target_mask = Tensor::from_vec(tm, (b, t), device)?;

    let source = if streams.source {
        let ts = samples.iter().map(|s| s.source.as_ref().expect("checked").0.len()).max().expect("b > 0");
        let mut data = Vec::with_capacity(b * ts * FEATURE_DIM);
        let mut mask = Vec::with_capacity(b * ts);
        for s in samples {
            let (rows, vis) = s.source.as_ref().expect("checked");
            pad_rows(rows, ts, &mut data);
            mask_row(vis.iter().copied(), ts, &mut mask);
        }
        Some((Tensor::from_vec(data, (b, ts, FEATURE_DIM), device)?, Tensor::from_vec(mask, (b, ts), device)?))
    } else {
        None
    };

    let text = if streams.text {
        let mut states = Vec::with_capacity(b);
        for s in samples {
            let key = s.text.as_ref().expect("checked");
            states.push(texts.tokens(key).ok_or_else(|| TrainError::MissingText(key.clone()))?);
        }
        let l = states.iter().map(|(_, l)| *l).max().expect("b > 0").max(1);
        let mut data = Vec::with_capacity(b * l * HIDDEN);
        let mut mask = Vec::with_capacity(b * l);
        for (tok, n) in &states {
            data.extend_from_slice(tok);
            data.resize(data.len() + (l - n) * HIDDEN, 0.0);
            mask_row((0..*n).map(|_| true), l, &mut mask);
        }
        Some((Tensor::from_vec(data, (b, l, HIDDEN), device)?, Tensor::from_vec(mask, (b, l), device)?))
    } else {
        None
    };

    let hint = if streams.hint {
        let mut data = Vec::with_capacity(b * t * HINT_DIM);
        let mut mask = Vec::with_capacity(b * t);
        for s in samples {
            let (rows, valid) = s.hint.as_ref().expect("checked");
            if rows.len() != s.target.len() || valid.len() != s.target.len() {
                return Err(TrainError::invalid(
                    "batch",
                    format!("hint has {} rows for {} target frames", rows.len(), s.target.len()),
                ));
            }
            for r in rows {
                data.extend_from_slice(r);
            }
            data.resize(data.len() + (t - rows.len()) * HINT_DIM, 0.0);
            mask_row(valid.iter().copied(), t, &mut mask);
        }
        Some((Tensor::from_vec(data, (b, t, HINT_DIM), device)?, Tensor::from_vec(mask, (b, t), device)?))
    } else {
        None
    };

    let style = if streams.style {
        let mut data = Vec::with_capacity(b * STYLE_DIM);
        for s in samples {
            let e = s.style.as_ref().expect("checked");
            if e.len() != STYLE_DIM {
                return Err(TrainError::invalid(
                    "batch",
                    format!("style embedding has {} values, expected {STYLE_DIM}", e.len()),
                ));
            }
            data.extend_from_slice(e);
        }
        Some((Tensor::from_vec(data, (b, STYLE_DIM), device)?, Tensor::ones(b, candle_core::DType::F32, device)?))
    } else {
        None
    };

    Ok(FlowBatch { x0, target_mask, instruction, source, text, hint, style })
}

#[cfg(test)]
mod balance_tests {
    use super::BalancedPool;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// 400 clips of content 0 (two styles), 4 of content 1, 1 of content 2.
    fn labels(i: usize) -> (Option<usize>, Option<usize>) {
        match i {
            0..400 => (Some(0), Some(i % 2)),
            400..404 => (Some(1), Some(0)),
            _ => (Some(2), None),
        }
    }

    fn content_shares(alpha: f64) -> [f64; 3] {
        let pool = BalancedPool::new((0..405).collect(), alpha, labels).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut n = [0usize; 3];
        let draws = 30_000;
        for _ in 0..draws {
            n[labels(pool.draw(&mut rng).unwrap()).0.unwrap()] += 1;
        }
        n.map(|c| c as f64 / draws as f64)
    }

    #[test]
    fn alpha_zero_draws_every_content_equally_and_alpha_one_every_clip() {
        let balanced = content_shares(0.0);
        assert!(balanced.iter().all(|s| (s - 1.0 / 3.0).abs() < 0.02), "{balanced:?}");
        let uniform = content_shares(1.0);
        assert!((uniform[0] - 400.0 / 405.0).abs() < 0.01 && uniform[2] < 0.01, "{uniform:?}");
        let half = content_shares(0.5);
        assert!(half[2] > uniform[2] && half[2] < balanced[2], "{half:?}");
    }

    #[test]
    fn a_bad_exponent_and_an_empty_pool_are_refused_or_empty() {
        assert!(BalancedPool::new(vec![1, 2], 1.5, labels).is_err());
        assert!(BalancedPool::new(vec![1, 2], f64::NAN, labels).is_err());
        let empty = BalancedPool::new(Vec::new(), 0.0, labels).unwrap();
        assert!(empty.is_empty() && empty.draw(&mut ChaCha8Rng::seed_from_u64(1)).is_none());
    }
}
