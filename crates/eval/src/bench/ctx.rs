//! The state of one run ([`Ctx`]: the data, the evaluator, the generator, the sampling times)
//! and the helpers the sections share.

use std::collections::{BTreeMap, HashSet};
use std::time::Instant;

use data::task::Task;
use generation::{Model, Request, MAX_FRAMES, MIN_FRAMES};
use motion::features::{recover_joints, FeatureRow};
use motion::{Pose, NUM_JOINTS};
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use text::table::TextTable;
use text::HIDDEN;

use super::BenchOptions;
use crate::evaluator::Evaluator;
use crate::metrics::{self, ControlSample};
use crate::set::{EvalClip, EvalSet};
use crate::{EvalError, Result};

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

impl Ctx<'_> {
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

    pub(super) fn seed(&self, section: u64, i: usize) -> u64 {
        self.opts.seed.wrapping_mul(1_000_003).wrapping_add(section * 100_000 + i as u64)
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

pub(super) fn joints_of(rows: &[FeatureRow]) -> Vec<Pose> {
    recover_joints(rows)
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
    if prefix.is_empty() {
        insert(m, "traj fail 0.2", e.traj_fail_20cm);
        insert(m, "traj fail 0.5", e.traj_fail_50cm);
        insert(m, "loc fail 0.2", e.loc_fail_20cm);
        insert(m, "loc fail 0.5", e.loc_fail_50cm);
    }
    Ok(())
}
