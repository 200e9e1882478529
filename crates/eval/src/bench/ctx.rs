//! The state of one run ([`Ctx`]: the data, the evaluator, the generator, the sampling times),
//! the sections' seed streams ([`SectionSeed`]) and the helpers the sections share.

use std::collections::{BTreeMap, HashSet};
use std::time::Instant;

use data::task::Task;
use generation::{Model, Request, MAX_FRAMES, MIN_FRAMES};
use motion::features::FeatureRow;
use motion::{Pose, NUM_JOINTS};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use text::table::TextTable;
use text::HIDDEN;

use super::{planned_samples, BenchInputs, BenchOptions};
use crate::evaluator::Evaluator;
use crate::metrics::{self, ControlSample};
use crate::set::{EvalClip, EvalSet};
use crate::{EvalError, Result};

/// The seed streams of the sections ([`Ctx::seed`]). The numbers are part of the protocol:
/// every figure of a section depends on its stream's number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum SectionSeed {
    /// Text generation: the picks and one sample per caption.
    Text,
    /// Text generation's MultiModality samples.
    MultiModality,
    TrajectoryPelvis,
    TrajectoryAllJoints,
    Inbetween1,
    Inbetween5,
    Inbetween20,
    TextEdit,
    Style,
    TrajectoryEdit,
}

impl SectionSeed {
    /// The stream's number.
    pub(super) fn seed(self) -> u64 {
        match self {
            SectionSeed::Text => 1,
            SectionSeed::MultiModality => 2,
            SectionSeed::TrajectoryPelvis => 3,
            SectionSeed::TrajectoryAllJoints => 4,
            SectionSeed::Inbetween1 => 5,
            SectionSeed::Inbetween5 => 6,
            SectionSeed::Inbetween20 => 7,
            SectionSeed::TextEdit => 8,
            SectionSeed::Style => 9,
            SectionSeed::TrajectoryEdit => 10,
        }
    }
}

/// The test clips a text-conditioned section samples ([`Ctx::captioned`]).
pub(super) struct Captioned {
    /// Indices into the test split.
    pub(super) picked: Vec<usize>,
    /// One caption of each picked clip.
    pub(super) captions: Vec<String>,
    /// The picked clips' retrieval keys.
    pub(super) keys: Vec<String>,
    /// The evaluator's embeddings of the captions.
    pub(super) text_emb: Vec<Vec<f32>>,
}

/// The state of one run.
pub(super) struct Ctx<'a> {
    pub(super) set: &'a EvalSet,
    pub(super) texts: &'a dyn TextTable,
    pub(super) ev: &'a Evaluator,
    pub(super) gen: &'a Model,
    pub(super) opts: &'a BenchOptions,
    /// Every single test clip's embedding: the real set of FID, decomposed once.
    pub(super) real: Option<metrics::FidReference>,
    /// Sentence vectors of the train captions and the clip each belongs to (retrieval).
    pub(super) train_captions: Vec<([f32; HIDDEN], usize)>,
    pub(super) sampling: BTreeMap<String, (f64, usize)>,
    pub(super) pb: indicatif::ProgressBar,
}

pub(super) fn insert(m: &mut BTreeMap<String, f64>, k: &str, v: f64) {
    if v.is_finite() {
        m.insert(k.to_string(), v);
    }
}

pub(super) fn clamp_frames(n: usize) -> usize {
    n.clamp(MIN_FRAMES, MAX_FRAMES)
}

impl<'a> Ctx<'a> {
    /// The state of a run on `inp`: the FID reference of the single test clips and the train
    /// captions' sentence vectors (the retrieval baseline), then the progress bar.
    pub(super) fn new(inp: &BenchInputs<'a>, opts: &'a BenchOptions) -> Result<Self> {
        let set = inp.set;
        let singles: Vec<&[FeatureRow]> = set.test.iter().filter(|c| c.single).map(|c| c.features.as_slice()).collect();
        let real = metrics::FidReference::new(&inp.evaluator.embed_motions(&singles)?).ok();
        let mut train_captions = Vec::new();
        for (i, c) in set.train.iter().enumerate() {
            for s in &c.captions {
                let v = inp.texts.sentence(s).ok_or_else(|| EvalError::MissingText(s.clone()))?;
                train_captions.push((v, i));
            }
        }
        if train_captions.is_empty() {
            return Err(EvalError::Data("no training captions for the retrieval baseline".into()));
        }
        Ok(Ctx {
            set,
            texts: inp.texts,
            ev: inp.evaluator,
            gen: inp.generator,
            opts,
            real,
            train_captions,
            sampling: BTreeMap::new(),
            pb: progress_bar(opts),
        })
    }

    pub(super) fn sentence(&self, s: &str) -> Result<[f32; HIDDEN]> {
        self.texts.sentence(s).ok_or_else(|| EvalError::MissingText(s.to_string()))
    }
    pub(super) fn tokens(&self, s: &str) -> Result<(Vec<f32>, usize)> {
        self.texts.tokens(s).ok_or_else(|| EvalError::MissingText(s.to_string()))
    }

    /// The training clip whose caption embedding is closest (cosine) to `caption`'s.
    pub(super) fn retrieve(&self, caption: &str) -> Result<&EvalClip> {
        let q = self.sentence(caption)?;
        let mut best = (f32::NEG_INFINITY, 0usize);
        for (v, clip) in &self.train_captions {
            let s: f32 = v.iter().zip(&q).map(|(a, b)| a * b).sum();
            if s > best.0 {
                best = (s, *clip);
            }
        }
        Ok(&self.set.train[best.1])
    }

    /// One sample: denormalised rows; the sampling time is booked under `task`.
    /// Timed under the task's name, or `<task> + hint projection` when the request projects.
    pub(super) fn generate(&mut self, task: Task, req: &Request) -> Result<Vec<FeatureRow>> {
        let t0 = Instant::now();
        let rows = self.gen.generate(task, req, &mut |_, _| true)?;
        let secs = t0.elapsed().as_secs_f64();
        let key = if req.hint_projection {
            format!("{} + hint projection", task.cli_name())
        } else {
            task.cli_name().to_string()
        };
        let e = self.sampling.entry(key).or_insert((0.0, 0));
        e.0 += secs;
        e.1 += 1;
        self.pb.inc(1);
        Ok(rows)
    }

    pub(super) fn embed(&self, motions: &[&[FeatureRow]]) -> Result<Vec<Vec<f32>>> {
        self.ev.embed_motions(motions)
    }

    /// Seed `i` of a section's stream under the run's seed (`i` 0: the section's own draws;
    /// then one per sample).
    pub(super) fn seed(&self, section: SectionSeed, i: usize) -> u64 {
        self.opts.seed.wrapping_mul(1_000_003).wrapping_add(section.seed() * 100_000 + i as u64)
    }

    /// Test singles with captions, ordered so that consecutive groups of 32 have distinct keys
    /// (the first `n`; fewer when the split cannot fill them).
    pub(super) fn pick_captioned(&self, n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
        let idx: Vec<usize> = (0..self.set.test.len())
            .filter(|&i| self.set.test[i].single && !self.set.test[i].captions.is_empty())
            .collect();
        let keys: Vec<String> = idx.iter().map(|&i| self.set.test[i].key.clone()).collect();
        let mut out: Vec<usize> =
            metrics::distinct_key_groups(&keys, 32, rng).into_iter().flatten().map(|k| idx[k]).collect();
        if out.len() < n {
            // Not enough for full groups: top up with the rest (R-precision then uses fewer rows).
            let have: HashSet<usize> = out.iter().copied().collect();
            let mut rest: Vec<usize> = idx.iter().copied().filter(|i| !have.contains(i)).collect();
            rest.shuffle(rng);
            out.extend(rest);
        }
        out.truncate(n);
        out
    }

    /// `n` captioned test clips ([`Ctx::pick_captioned`]), one caption of each drawn from `rng`,
    /// their keys and the captions' text embeddings.
    pub(super) fn captioned(&self, n: usize, rng: &mut ChaCha8Rng) -> Result<Captioned> {
        let picked = self.pick_captioned(n, rng);
        let captions: Vec<String> = picked
            .iter()
            .map(|&i| {
                let cs = &self.set.test[i].captions;
                cs[rng.random_range(0..cs.len())].clone()
            })
            .collect();
        let keys: Vec<String> = picked.iter().map(|&i| self.set.test[i].key.clone()).collect();
        let sents: Vec<[f32; HIDDEN]> = captions.iter().map(|s| self.sentence(s)).collect::<Result<_>>()?;
        let text_emb = self.ev.embed_sentences(&sents)?;
        Ok(Captioned { picked, captions, keys, text_emb })
    }

    pub(super) fn fid_real(&self, emb: &[Vec<f32>]) -> f64 {
        self.real.as_ref().and_then(|r| r.fid(emb).ok()).unwrap_or(f64::NAN)
    }

    /// Text-motion figures of one row: FID, R@1/2/3 (when 32 distinct keys fit), MM-Dist,
    /// Diversity.
    pub(super) fn text_metrics(
        &self,
        m: &mut BTreeMap<String, f64>,
        text_emb: &[Vec<f32>],
        emb: &[Vec<f32>],
        keys: &[String],
        rng: &mut ChaCha8Rng,
    ) {
        insert(m, "FID", self.fid_real(emb));
        if let Ok((r, _)) = metrics::r_precision(text_emb, emb, keys, 32, rng) {
            insert(m, "R@1", r[0]);
            insert(m, "R@2", r[1]);
            insert(m, "R@3", r[2]);
        }
        if let Ok(d) = metrics::mm_dist(text_emb, emb) {
            insert(m, "MM-Dist", d);
        }
        if let Ok(d) = metrics::diversity(emb, 300, rng) {
            insert(m, "Diversity", d);
        }
    }
}

/// The run's progress bar over [`planned_samples`]; hidden without `opts.progress`.
fn progress_bar(opts: &BenchOptions) -> indicatif::ProgressBar {
    if !opts.progress {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(planned_samples(opts) as u64);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{prefix:>10} [{bar:30}] {pos}/{len} samples ({elapsed}, eta {eta})")
            .expect("template")
            .progress_chars("=> "),
    );
    pb.set_prefix("eval");
    pb
}

/// The joints a user is shown of generated rows without a projected hint
/// ([`generation::Shown`]: the recovered joints on one rigid skeleton, what the page plays and
/// a BVH or GLB holds). How far that skeleton is from the recovered joints is tallied for the
/// report ([`take_fit_tally`]).
pub(crate) fn joints_of(rows: &[FeatureRow]) -> Vec<Pose> {
    joints_meeting(rows, &[], &[])
}

/// [`joints_of`] for rows whose hinted joints were projected onto `targets`: the shown motion
/// meets them again inside its rigid skeleton.
/// `skeleton`: the figure the request edits or pins (its source or keyframe poses; empty: none).
pub(crate) fn joints_meeting(
    rows: &[FeatureRow],
    targets: &[motion::constraints::JointTarget],
    skeleton: &[Pose],
) -> Vec<Pose> {
    let shown = generation::Shown::of_rows(rows, targets, None, skeleton, None);
    FIT_TALLY.with(|t| t.borrow_mut().add(&shown.residual));
    shown.motion.poses
}

/// [`joints_meeting`] for rows that foot locking cleaned up: the shown motion holds the planted
/// feet again on its rigid skeleton, leaving the hinted legs alone (as `generation` does).
pub(crate) fn joints_locked(
    rows: &[FeatureRow],
    targets: &[motion::constraints::JointTarget],
    skeleton: &[Pose],
) -> Vec<Pose> {
    let shown = generation::Shown::of_rows(rows, targets, Some(targets), skeleton, None);
    FIT_TALLY.with(|t| t.borrow_mut().add(&shown.residual));
    shown.motion.poses
}

/// The targets of a hint: every masked joint of `hint` on the masked frames it covers.
pub(super) fn hint_targets(hint: &[Pose], mask: &[[bool; NUM_JOINTS]]) -> Vec<motion::constraints::JointTarget> {
    let mut out = Vec::new();
    for (t, (m, pose)) in mask.iter().zip(hint).enumerate() {
        for j in 0..NUM_JOINTS {
            if m[j] {
                out.push(motion::constraints::JointTarget::at(t, j, pose[j]));
            }
        }
    }
    out
}

thread_local! {
    /// The fits of one run (the evaluator samples on one thread; candle's own threads never call here).
    static FIT_TALLY: std::cell::RefCell<FitTally> = std::cell::RefCell::new(FitTally::default());
}

/// Residuals of the rigid fits of a run's generated motions.
#[derive(Default)]
pub(super) struct FitTally {
    motions: usize,
    sum_mean: [f64; motion::NUM_JOINTS],
    max: [f32; motion::NUM_JOINTS],
}

impl FitTally {
    fn add(&mut self, r: &motion::rigid::FitResidual) {
        self.motions += 1;
        for j in 0..motion::NUM_JOINTS {
            self.sum_mean[j] += r.mean_m[j] as f64;
            self.max[j] = self.max[j].max(r.max_m[j]);
        }
    }
}

/// The tally since the last call, as the report's summary (`None` when nothing was fitted).
pub(super) fn take_fit_tally() -> Option<super::report::RigidFitSummary> {
    let t = FIT_TALLY.with(|t| std::mem::take(&mut *t.borrow_mut()));
    if t.motions == 0 {
        return None;
    }
    let r = motion::rigid::FitResidual {
        mean_m: std::array::from_fn(|j| (t.sum_mean[j] / t.motions as f64) as f32),
        max_m: t.max,
    };
    let (mean, worst) = r.overall();
    Some(super::report::RigidFitSummary {
        motions: t.motions,
        mean_mm: mean as f64 * 1e3,
        worst_mm: worst as f64 * 1e3,
        groups: r.groups().into_iter().map(|(g, m, w)| (g.to_string(), m as f64 * 1e3, w as f64 * 1e3)).collect(),
    })
}

pub(super) fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Control figures of generated motions against hints.
pub(super) fn control_metrics(
    m: &mut BTreeMap<String, f64>,
    motions: &[Vec<Pose>],
    hints: &[&[Pose]],
    masks: &[Vec<[bool; NUM_JOINTS]>],
    prefix: &str,
) -> Result<()> {
    let samples: Vec<ControlSample> = motions
        .iter()
        .zip(hints)
        .zip(masks)
        .map(|((g, h), mk)| ControlSample { generated: g, hint: h, mask: mk })
        .collect();
    let e = metrics::control_errors(&samples)?;
    insert(m, &format!("{prefix}error"), e.avg_error);
    // Its 95 % interval over samples: each sample's summed error over its hinted points.
    let (sums, points): (Vec<f64>, Vec<f64>) = samples
        .iter()
        .filter_map(|s| metrics::control_errors(std::slice::from_ref(s)).ok())
        .map(|e| (e.avg_error * e.points as f64, e.points as f64))
        .unzip();
    let (lo, hi) = crate::following::bootstrap_ratio_interval(&sums, &points, 1000);
    insert(m, &format!("{prefix}error 95% lo"), lo);
    insert(m, &format!("{prefix}error 95% hi"), hi);
    if prefix.is_empty() {
        insert(m, "traj fail 0.2", e.traj_fail_20cm);
        insert(m, "traj fail 0.5", e.traj_fail_50cm);
        insert(m, "loc fail 0.2", e.loc_fail_20cm);
        insert(m, "loc fail 0.5", e.loc_fail_50cm);
    }
    Ok(())
}
