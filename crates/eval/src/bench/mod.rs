//! The benchmark run: generates with a checkpoint through `generation::Model` on the
//! test split, scores ground truth, the nearest-neighbour retrieval baseline and the model with
//! the frozen evaluator, checks the floor of the results table, and renders it as Markdown.
//!
//! Sections (DESIGN.md "Protocols"): text generation (FID, R@1/2/3, MM-Dist, Diversity,
//! MultiModality), trajectory generation with text (pelvis, and each control joint in turn as
//! "all"; 100 % density), in-betweening with text (1, 5, 20 keyframes), text editing and
//! trajectory editing (generated → target and → source retrieval, FID to targets, control
//! error), style transfer (SRA, CRA, TSI, FID), and the sampling time per sample.

use std::collections::{BTreeMap, HashSet};
use std::path::Path;
use std::time::Instant;

use data::pairs::PairKind;
use data::task::Task;
use generation::{HintPoint, Model, Request, MAX_FRAMES, MIN_FRAMES};
use motion::features::{recover_joints, FeatureRow};
use motion::skeleton::CONTROL_JOINTS;
use motion::{Pose, FPS, NUM_JOINTS};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use text::table::TextTable;
use text::HIDDEN;

use crate::evaluator::Evaluator;
use crate::metrics::{self, ControlSample};
use crate::set::{EvalClip, EvalSet};
use crate::{EvalError, Result};

mod report;

use report::row;
pub use report::{file_sha256, floor_checks, markdown, utc_date, FloorCheck, Report, Row, Section};

/// Sample counts and sampler settings of one run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BenchOptions {
    pub quick: bool,
    pub seed: u64,
    /// Euler steps per sample.
    pub steps: usize,
    /// Text generation samples (groups of 32 for R-precision).
    pub text: usize,
    /// Trajectory samples per row (pelvis; all joints).
    pub trajectory: usize,
    /// In-between samples per keyframe count.
    pub inbetween: usize,
    /// Edit pairs per editing section.
    pub edit: usize,
    /// Style-transfer triplets.
    pub style: usize,
    /// MultiModality: texts, generations per text, draws per text.
    pub mm_texts: usize,
    pub mm_gens: usize,
    pub mm_draws: usize,
    pub progress: bool,
    /// Sections to run, by key (`text`, `trajectory`, `inbetween`, `text-edit`,
    /// `trajectory-edit`, `style`, `following`, `paths`); empty: all of them.
    #[serde(default)]
    pub sections: Vec<String>,
    /// Text following: generations per label (content or style) and prompt set.
    #[serde(default)]
    pub following: usize,
    /// Sketched paths: seeds per path and text.
    #[serde(default)]
    pub path_seeds: usize,
}

/// The section keys of [`BenchOptions::sections`].
pub const SECTION_KEYS: [&str; 8] =
    ["text", "trajectory", "inbetween", "text-edit", "trajectory-edit", "style", "following", "paths"];

impl BenchOptions {
    /// Whether the section `key` runs.
    pub fn runs(&self, key: &str) -> bool {
        self.sections.is_empty() || self.sections.iter().any(|s| s == key)
    }
    /// Checks the section keys.
    pub fn check_sections(&self) -> Result<()> {
        match self.sections.iter().find(|s| !SECTION_KEYS.contains(&s.as_str())) {
            Some(bad) => {
                Err(EvalError::Data(format!("unknown section '{bad}'; expected one of {}", SECTION_KEYS.join(", "))))
            }
            None => Ok(()),
        }
    }
}

impl BenchOptions {
    /// The protocol's counts (hours on a CPU; meant for a GPU or a long background run).
    pub fn full(seed: u64) -> Self {
        BenchOptions {
            quick: false,
            seed,
            steps: 50,
            text: 512,
            trajectory: 256,
            inbetween: 128,
            edit: 256,
            style: 256,
            mm_texts: 100,
            mm_gens: 30,
            mm_draws: 10,
            progress: true,
            sections: Vec::new(),
            following: 8,
            path_seeds: 4,
        }
    }
    /// Minutes on this CPU: few samples, few Euler steps; figures are noisy (FID on 32 samples).
    pub fn quick(seed: u64) -> Self {
        BenchOptions {
            quick: true,
            seed,
            steps: 10,
            text: 32,
            trajectory: 32,
            inbetween: 16,
            edit: 32,
            style: 32,
            mm_texts: 3,
            mm_gens: 4,
            mm_draws: 3,
            progress: true,
            sections: Vec::new(),
            following: 2,
            path_seeds: 1,
        }
    }
}

/// The state of one run.
struct Ctx<'a> {
    set: &'a EvalSet,
    texts: &'a dyn TextTable,
    ev: &'a Evaluator,
    gen: &'a Model,
    opts: &'a BenchOptions,
    /// Every single test clip's embedding: the real set of FID, decomposed once.
    real: Option<metrics::FidReference>,
    /// Sentence vectors of the train captions and the clip each belongs to (retrieval).
    train_captions: Vec<([f32; HIDDEN], usize)>,
    sampling: BTreeMap<String, (f64, usize)>,
    pb: indicatif::ProgressBar,
}

fn insert(m: &mut BTreeMap<String, f64>, k: &str, v: f64) {
    if v.is_finite() {
        m.insert(k.to_string(), v);
    }
}

fn clamp_frames(n: usize) -> usize {
    n.clamp(MIN_FRAMES, MAX_FRAMES)
}

impl Ctx<'_> {
    fn sentence(&self, s: &str) -> Result<[f32; HIDDEN]> {
        self.texts.sentence(s).ok_or_else(|| EvalError::MissingText(s.to_string()))
    }
    fn tokens(&self, s: &str) -> Result<(Vec<f32>, usize)> {
        self.texts.tokens(s).ok_or_else(|| EvalError::MissingText(s.to_string()))
    }

    /// The training clip whose caption embedding is closest (cosine) to `caption`'s.
    fn retrieve(&self, caption: &str) -> Result<&EvalClip> {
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
    fn generate(&mut self, task: Task, req: &Request) -> Result<Vec<FeatureRow>> {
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

    fn embed(&self, motions: &[&[FeatureRow]]) -> Result<Vec<Vec<f32>>> {
        self.ev.embed_motions(motions)
    }

    fn seed(&self, section: u64, i: usize) -> u64 {
        self.opts.seed.wrapping_mul(1_000_003).wrapping_add(section * 100_000 + i as u64)
    }

    /// Test singles with captions, ordered so that consecutive groups of 32 have distinct keys
    /// (the first `n`; fewer when the split cannot fill them).
    fn pick_captioned(&self, n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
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

    fn fid_real(&self, emb: &[Vec<f32>]) -> f64 {
        self.real.as_ref().and_then(|r| r.fid(emb).ok()).unwrap_or(f64::NAN)
    }

    /// Text-motion figures of one row: FID, R@1/2/3 (when 32 distinct keys fit), MM-Dist,
    /// Diversity.
    fn text_metrics(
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

fn joints_of(rows: &[FeatureRow]) -> Vec<Pose> {
    recover_joints(rows)
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Text generation.
fn text_generation(c: &mut Ctx) -> Result<Section> {
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed(1, 0));
    let picked = c.pick_captioned(c.opts.text, &mut rng);
    let captions: Vec<String> = picked
        .iter()
        .map(|&i| {
            let cs = &c.set.test[i].captions;
            cs[rng.random_range(0..cs.len())].clone()
        })
        .collect();
    let keys: Vec<String> = picked.iter().map(|&i| c.set.test[i].key.clone()).collect();
    let sents: Vec<[f32; HIDDEN]> = captions.iter().map(|s| c.sentence(s)).collect::<Result<_>>()?;
    let text_emb = c.ev.embed_sentences(&sents)?;
    let mut rows = Vec::new();
    // Ground truth.
    let gt: Vec<&[FeatureRow]> = picked.iter().map(|&i| c.set.test[i].features.as_slice()).collect();
    let gt_emb = c.embed(&gt)?;
    let mut m = BTreeMap::new();
    c.text_metrics(&mut m, &text_emb, &gt_emb, &keys, &mut rng);
    rows.push(row("ground truth", picked.len(), m, None));
    // Retrieval.
    let nn: Vec<&EvalClip> = captions.iter().map(|s| c.retrieve(s)).collect::<Result<_>>()?;
    let nn_rows: Vec<&[FeatureRow]> = nn.iter().map(|cl| cl.features.as_slice()).collect();
    let nn_emb = c.embed(&nn_rows)?;
    let mut m = BTreeMap::new();
    c.text_metrics(&mut m, &text_emb, &nn_emb, &keys, &mut rng);
    insert(&mut m, "MultiModality", 0.0);
    rows.push(row(
        "nearest-neighbour retrieval",
        picked.len(),
        m,
        Some("deterministic: one motion per text, MultiModality 0".into()),
    ));
    // Model.
    let mut gen = Vec::new();
    for (k, (&i, cap)) in picked.iter().zip(&captions).enumerate() {
        let req = Request {
            text_tokens: Some(c.tokens(cap)?),
            frames: clamp_frames(c.set.test[i].features.len()),
            steps: c.opts.steps,
            seed: c.seed(1, k),
            ..Default::default()
        };
        gen.push(c.generate(Task::Text, &req)?);
    }
    let g_rows: Vec<&[FeatureRow]> = gen.iter().map(|r| r.as_slice()).collect();
    let g_emb = c.embed(&g_rows)?;
    let mut m = BTreeMap::new();
    c.text_metrics(&mut m, &text_emb, &g_emb, &keys, &mut rng);
    // MultiModality: mm_gens generations of the first mm_texts captions.
    let mut per_text = Vec::new();
    for (t, cap) in captions.iter().take(c.opts.mm_texts).enumerate() {
        let frames = clamp_frames(c.set.test[picked[t]].features.len());
        let mut g = Vec::new();
        for s in 0..c.opts.mm_gens {
            let req = Request {
                text_tokens: Some(c.tokens(cap)?),
                frames,
                steps: c.opts.steps,
                seed: c.seed(2, t * 1000 + s),
                ..Default::default()
            };
            g.push(c.generate(Task::Text, &req)?);
        }
        let r: Vec<&[FeatureRow]> = g.iter().map(|r| r.as_slice()).collect();
        per_text.push(c.embed(&r)?);
    }
    if let Ok(mm) = metrics::multimodality(&per_text, c.opts.mm_draws, &mut rng) {
        insert(&mut m, "MultiModality", mm);
    }
    let note = format!("MultiModality over {} texts x {} generations", per_text.len(), c.opts.mm_gens);
    rows.push(row("model", gen.len(), m, Some(note)));
    Ok(Section {
        name: "Text generation".into(),
        task: "text".into(),
        protocol: "test captions (one per clip, 32 distinct keys per group), ground-truth lengths; FID against all single test clips".into(),
        columns: ["FID", "R@1", "R@2", "R@3", "MM-Dist", "Diversity", "MultiModality"].map(String::from).to_vec(),
        rows,
    })
}

/// Control figures of generated motions against hints.
fn control_metrics(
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

/// The note of the rows sampled with hint projection.
const PROJECTION_NOTE: &str = "same seeds; every Euler step's estimate projected onto the hint (the sampler meets it by construction: the error column checks the projection, FID and foot skating the motion around it)";

/// The note of the rows cleaned up by foot locking.
const FOOT_LOCK_NOTE: &str = "the projected samples after foot locking (motion::footlock: a toe below 5 cm is held at its run's mean ground position, the knee re-solved by IK; legs with a hinted knee, ankle or toe near the run are left alone)";

/// The hint mask of sample `k` of `frames` frames.
type MaskFn<'a> = dyn Fn(usize, usize, &mut ChaCha8Rng) -> Vec<[bool; NUM_JOINTS]> + 'a;

/// Trajectory generation (with text) or in-betweening (with text): hint from the test clip's
/// joints on `mask_of(i, frames)`.
#[allow(clippy::too_many_arguments)]
fn hinted_section(
    c: &mut Ctx,
    section: u64,
    n: usize,
    task: Task,
    name: String,
    protocol: String,
    error_name: &str,
    mask_of: &MaskFn<'_>,
) -> Result<Section> {
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed(section, 0));
    let picked = c.pick_captioned(n, &mut rng);
    let captions: Vec<String> = picked
        .iter()
        .map(|&i| {
            let cs = &c.set.test[i].captions;
            cs[rng.random_range(0..cs.len())].clone()
        })
        .collect();
    let keys: Vec<String> = picked.iter().map(|&i| c.set.test[i].key.clone()).collect();
    let sents: Vec<[f32; HIDDEN]> = captions.iter().map(|s| c.sentence(s)).collect::<Result<_>>()?;
    let text_emb = c.ev.embed_sentences(&sents)?;
    let frames: Vec<usize> =
        picked.iter().map(|&i| clamp_frames(c.set.test[i].features.len()).min(c.set.test[i].features.len())).collect();
    let masks: Vec<Vec<[bool; NUM_JOINTS]>> =
        picked.iter().zip(&frames).enumerate().map(|(k, (_, &f))| mask_of(k, f, &mut rng)).collect();
    let hints: Vec<&[Pose]> = picked.iter().map(|&i| c.set.test[i].joints.as_slice()).collect();
    let score = |c: &Ctx, rows: &[&[FeatureRow]], rng: &mut ChaCha8Rng| -> Result<BTreeMap<String, f64>> {
        let emb = c.embed(rows)?;
        let mut m = BTreeMap::new();
        insert(&mut m, "FID", c.fid_real(&emb));
        if let Ok((r, _)) = metrics::r_precision(&text_emb, &emb, &keys, 32, rng) {
            insert(&mut m, "R@3", r[2]);
        }
        if let Ok(d) = metrics::diversity(&emb, 300, rng) {
            insert(&mut m, "Diversity", d);
        }
        let joints: Vec<Vec<Pose>> = rows.iter().map(|r| joints_of(r)).collect();
        insert(&mut m, "foot skating", mean(joints.iter().map(|j| metrics::foot_skating_ratio(j, FPS))));
        control_metrics(&mut m, &joints, &hints, &masks, if error_name == "error" { "" } else { "keyframe " })?;
        Ok(m)
    };
    let mut rows = Vec::new();
    let gt: Vec<&[FeatureRow]> = picked.iter().map(|&i| c.set.test[i].features.as_slice()).collect();
    rows.push(row("ground truth", gt.len(), score(c, &gt, &mut rng)?, None));
    let nn: Vec<&EvalClip> = captions.iter().map(|s| c.retrieve(s)).collect::<Result<_>>()?;
    let nn_rows: Vec<&[FeatureRow]> = nn.iter().map(|cl| cl.features.as_slice()).collect();
    rows.push(row(
        "nearest-neighbour retrieval",
        nn_rows.len(),
        score(c, &nn_rows, &mut rng)?,
        Some("control error over the frames the retrieved clip covers".into()),
    ));
    let mut gen = Vec::new();
    let mut projected = Vec::new();
    let mut locked = Vec::new();
    for k in 0..picked.len() {
        let i = picked[k];
        let joints = &c.set.test[i].joints;
        let keyframe_task = matches!(task, Task::Inbetween | Task::TextInbetween);
        let mut req = Request {
            text_tokens: Some(c.tokens(&captions[k])?),
            frames: frames[k],
            steps: c.opts.steps,
            seed: c.seed(section, k),
            ..Default::default()
        };
        if keyframe_task {
            req.keyframes = Some((0..frames[k]).filter(|&t| masks[k][t].iter().any(|&b| b)).collect());
            req.keyframe_poses = Some(joints[..frames[k]].to_vec());
            req.source = Some(c.set.test[i].features[..frames[k]].to_vec());
        } else {
            let mut pts = Vec::new();
            for t in 0..frames[k] {
                for j in 0..NUM_JOINTS {
                    if masks[k][t][j] {
                        pts.push(HintPoint { frame: t, joint: j, position: joints[t][j] });
                    }
                }
            }
            req.hint_points = Some(pts);
        }
        gen.push(c.generate(task, &req)?);
        req.hint_projection = true;
        let p = c.generate(task, &req)?;
        // Foot locking is a clean-up of the finished motion: the same projected sample, locked.
        let mut l = p.clone();
        c.gen.lock_feet(&mut l, &req)?;
        projected.push(p);
        locked.push(l);
    }
    let g_rows: Vec<&[FeatureRow]> = gen.iter().map(|r| r.as_slice()).collect();
    rows.push(row("model", g_rows.len(), score(c, &g_rows, &mut rng)?, None));
    let p_rows: Vec<&[FeatureRow]> = projected.iter().map(|r| r.as_slice()).collect();
    rows.push(row("model + hint projection", p_rows.len(), score(c, &p_rows, &mut rng)?, Some(PROJECTION_NOTE.into())));
    let l_rows: Vec<&[FeatureRow]> = locked.iter().map(|r| r.as_slice()).collect();
    rows.push(row(
        "model + hint projection + foot lock",
        l_rows.len(),
        score(c, &l_rows, &mut rng)?,
        Some(FOOT_LOCK_NOTE.into()),
    ));
    let err_cols: Vec<String> = if error_name == "error" {
        ["error", "traj fail 0.2", "traj fail 0.5", "loc fail 0.2", "loc fail 0.5"].map(String::from).to_vec()
    } else {
        vec!["keyframe error".to_string()]
    };
    let mut columns: Vec<String> = ["FID", "R@3", "Diversity", "foot skating"].map(String::from).to_vec();
    columns.extend(err_cols);
    Ok(Section { name, task: task.cli_name().into(), protocol, columns, rows })
}

/// The edit pairs of a section: `n` seeded test pairs of kinds ES, EM, ER, EC whose source and
/// target fit the model's lengths.
fn pick_edits(c: &Ctx, n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..c.set.test_pairs.len())
        .filter(|&k| {
            let p = &c.set.test_pairs[k];
            let src_len =
                p.source_range.map(|r| r[1].saturating_sub(r[0])).unwrap_or(c.set.test[p.source].features.len());
            matches!(p.kind, PairKind::ES | PairKind::EM | PairKind::ER | PairKind::EC)
                && !p.texts.is_empty()
                && (4..=MAX_FRAMES).contains(&src_len)
                && c.set.test[p.target].features.len() >= MIN_FRAMES
        })
        .collect();
    idx.shuffle(rng);
    idx.truncate(n);
    idx
}

fn source_rows(c: &Ctx, k: usize) -> Vec<FeatureRow> {
    let p = &c.set.test_pairs[k];
    let f = &c.set.test[p.source].features;
    match p.source_range {
        Some([a, b]) => f[a.min(f.len())..b.min(f.len())].to_vec(),
        None => f.clone(),
    }
}

fn edit_section(c: &mut Ctx, section: u64, task: Task) -> Result<Section> {
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed(section, 0));
    let picked = pick_edits(c, c.opts.edit, &mut rng);
    if picked.len() < 2 {
        return Err(EvalError::Data(format!("{} usable test edit pairs", picked.len())));
    }
    let targets: Vec<&[FeatureRow]> = picked
        .iter()
        .map(|&k| {
            let f = &c.set.test[c.set.test_pairs[k].target].features;
            &f[..f.len().min(MAX_FRAMES)]
        })
        .collect();
    let sources: Vec<Vec<FeatureRow>> = picked.iter().map(|&k| source_rows(c, k)).collect();
    let t_emb = c.embed(&targets)?;
    let t_ref = metrics::FidReference::new(&t_emb).ok();
    let s_refs: Vec<&[FeatureRow]> = sources.iter().map(|s| s.as_slice()).collect();
    let s_emb = c.embed(&s_refs)?;
    let trajectory = task == Task::TrajectoryEdit;
    // Trajectory edits: the target's pelvis on every frame.
    let masks: Vec<Vec<[bool; NUM_JOINTS]>> = targets.iter().map(|t| data::masks::pelvis(t.len())).collect();
    let hints: Vec<&[Pose]> =
        picked.iter().map(|&k| c.set.test[c.set.test_pairs[k].target].joints.as_slice()).collect();
    let score = |rows: &[&[FeatureRow]], emb: &[Vec<f32>], rng: &mut ChaCha8Rng| -> Result<BTreeMap<String, f64>> {
        let mut m = BTreeMap::new();
        let to_t = metrics::edit_retrieval(emb, &t_emb, 32, rng)?;
        let to_s = metrics::edit_retrieval(emb, &s_emb, 32, rng)?;
        for k in 0..3 {
            insert(&mut m, &format!("->target R@{}", k + 1), to_t.r_at[k]);
        }
        insert(&mut m, "->target AvgR", to_t.avg_rank);
        insert(&mut m, "->source R@1", to_s.r_at[0]);
        insert(&mut m, "->source AvgR", to_s.avg_rank);
        insert(&mut m, "FID", t_ref.as_ref().and_then(|r| r.fid(emb).ok()).unwrap_or(f64::NAN));
        if trajectory {
            let joints: Vec<Vec<Pose>> = rows.iter().map(|r| joints_of(r)).collect();
            control_metrics(&mut m, &joints, &hints, &masks, "")?;
        }
        Ok(m)
    };
    let mut rows = Vec::new();
    rows.push(row("ground truth (target)", targets.len(), score(&targets, &t_emb, &mut rng)?, None));
    rows.push(row("source itself", s_refs.len(), score(&s_refs, &s_emb, &mut rng)?, None));
    let mut gen = Vec::new();
    let mut projected = Vec::new();
    for (n, &k) in picked.iter().enumerate() {
        let p = &c.set.test_pairs[k];
        let frames = clamp_frames(targets[n].len());
        let mut req = Request {
            source: Some(sources[n].clone()),
            frames,
            steps: c.opts.steps,
            seed: c.seed(section, n),
            ..Default::default()
        };
        if trajectory {
            let tj = &c.set.test[p.target].joints;
            req.hint_points =
                Some((0..frames.min(tj.len())).map(|t| HintPoint { frame: t, joint: 0, position: tj[t][0] }).collect());
        } else {
            let text = p.texts[rng.random_range(0..p.texts.len())].clone();
            req.text_tokens = Some(c.tokens(&text)?);
        }
        gen.push(c.generate(task, &req)?);
        if trajectory {
            req.hint_projection = true;
            projected.push(c.generate(task, &req)?);
        }
    }
    let g_rows: Vec<&[FeatureRow]> = gen.iter().map(|r| r.as_slice()).collect();
    let g_emb = c.embed(&g_rows)?;
    rows.push(row("model", g_rows.len(), score(&g_rows, &g_emb, &mut rng)?, None));
    if trajectory {
        let p_rows: Vec<&[FeatureRow]> = projected.iter().map(|r| r.as_slice()).collect();
        let p_emb = c.embed(&p_rows)?;
        rows.push(row(
            "model + hint projection",
            p_rows.len(),
            score(&p_rows, &p_emb, &mut rng)?,
            Some(PROJECTION_NOTE.into()),
        ));
    }
    let mut kinds: BTreeMap<String, usize> = BTreeMap::new();
    for &k in &picked {
        *kinds.entry(c.set.test_pairs[k].kind.to_string()).or_default() += 1;
    }
    let mut columns: Vec<String> =
        ["->target R@1", "->target R@2", "->target R@3", "->target AvgR", "->source R@1", "->source AvgR", "FID"]
            .map(String::from)
            .to_vec();
    if trajectory {
        columns.push("error".into());
    }
    Ok(Section {
        name: if trajectory { "Trajectory editing" } else { "Text editing" }.into(),
        task: task.cli_name().into(),
        protocol: format!(
            "test edit pairs {kinds:?}; retrieval in batches of {} (cosine); FID against the targets{}",
            32.min(picked.len()),
            if trajectory { "; hint: the target's pelvis on every frame" } else { "; one edit text per pair" }
        ),
        columns,
        rows,
    })
}

/// Style transfer: SRA/CRA/TSI/FID of the targets and of the content clips themselves; the
/// model's row only when the checkpoint has a style encoder.
fn style_section(c: &mut Ctx, has_style: bool) -> Result<Section> {
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed(9, 0));
    let mut idx: Vec<usize> = (0..c.set.test_pairs.len())
        .filter(|&k| c.set.test_pairs[k].kind == PairKind::TS && c.set.test_pairs[k].style.is_some())
        .collect();
    idx.shuffle(&mut rng);
    idx.truncate(c.opts.style);
    let columns: Vec<String> = ["SRA", "CRA", "TSI", "FID"].map(String::from).to_vec();
    let mut rows = Vec::new();
    let mut style_real: Option<metrics::FidReference> = None;
    if !idx.is_empty() {
        let want_style: Vec<usize> =
            idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].style.unwrap_or(0)].style.unwrap_or(0)).collect();
        let want_content: Vec<usize> =
            idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].source].content.unwrap_or(0)).collect();
        let styles: HashSet<usize> = want_style.iter().copied().collect();
        let real: Vec<&[FeatureRow]> = c
            .set
            .test
            .iter()
            .filter(|cl| cl.single && cl.style.is_some_and(|s| styles.contains(&s)))
            .map(|cl| cl.features.as_slice())
            .collect();
        let real_ref = metrics::FidReference::new(&c.embed(&real)?).ok();
        style_real = real_ref.clone();
        let score = |rows: &[&[FeatureRow]]| -> Result<BTreeMap<String, f64>> {
            let mut m = BTreeMap::new();
            insert(&mut m, "SRA", metrics::accuracy(&c.ev.classify_style(rows)?, &want_style)?);
            insert(&mut m, "CRA", metrics::accuracy(&c.ev.classify_content(rows)?, &want_content)?);
            let tsi: Vec<f64> = rows
                .iter()
                .zip(&idx)
                .map(|(r, &k)| metrics::tsi(&joints_of(r), &c.set.test[c.set.test_pairs[k].source].joints))
                .collect::<Result<_>>()?;
            insert(&mut m, "TSI", mean(tsi.into_iter()));
            insert(&mut m, "FID", real_ref.as_ref().and_then(|r| r.fid(&c.embed(rows).ok()?).ok()).unwrap_or(f64::NAN));
            Ok(m)
        };
        let targets: Vec<&[FeatureRow]> =
            idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].target].features.as_slice()).collect();
        rows.push(row("ground truth (target)", targets.len(), score(&targets)?, None));
        let sources: Vec<&[FeatureRow]> =
            idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].source].features.as_slice()).collect();
        rows.push(row("source itself", sources.len(), score(&sources)?, None));
    }
    if !has_style {
        rows.push(row("model", 0, BTreeMap::new(), Some("not available: checkpoint has no style encoder".into())));
    } else if !idx.is_empty() {
        // Content clip through the source stream, the style clip's embedding as the style.
        let mut gen = Vec::new();
        let mut refused = None;
        for (n, &k) in idx.iter().enumerate() {
            let p = &c.set.test_pairs[k];
            let content = &c.set.test[p.source].features;
            let content = &content[..content.len().min(MAX_FRAMES)];
            let style_rows = &c.set.test[p.style.unwrap_or(0)].features;
            let emb = c.gen.style_embedding(style_rows)?;
            let req = Request {
                source: Some(content.to_vec()),
                style: Some(emb),
                frames: clamp_frames(content.len()),
                steps: c.opts.steps,
                seed: c.seed(9, n),
                ..Default::default()
            };
            match c.generate(Task::StyleTransfer, &req) {
                Ok(r) => gen.push(r),
                Err(EvalError::Generation(e)) => {
                    refused = Some(e.to_string());
                    break;
                }
                Err(e) => return Err(e),
            }
        }
        match refused {
            Some(why) => rows.push(row("model", 0, BTreeMap::new(), Some(format!("not available: {why}")))),
            None => {
                let g: Vec<&[FeatureRow]> = gen.iter().map(|r| r.as_slice()).collect();
                let want_style: Vec<usize> = idx
                    .iter()
                    .map(|&k| c.set.test[c.set.test_pairs[k].style.unwrap_or(0)].style.unwrap_or(0))
                    .collect();
                let want_content: Vec<usize> =
                    idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].source].content.unwrap_or(0)).collect();
                let mut m = BTreeMap::new();
                insert(&mut m, "SRA", metrics::accuracy(&c.ev.classify_style(&g)?, &want_style)?);
                insert(&mut m, "CRA", metrics::accuracy(&c.ev.classify_content(&g)?, &want_content)?);
                let tsi: Vec<f64> = g
                    .iter()
                    .zip(&idx)
                    .map(|(r, &k)| metrics::tsi(&joints_of(r), &c.set.test[c.set.test_pairs[k].source].joints))
                    .collect::<Result<_>>()?;
                insert(&mut m, "TSI", mean(tsi.into_iter()));
                if let Some(r) = &style_real {
                    insert(&mut m, "FID", r.fid(&c.embed(&g)?).unwrap_or(f64::NAN));
                }
                rows.push(row("model", g.len(), m, None));
            }
        }
    }
    Ok(Section {
        name: "Style transfer".into(),
        task: Task::StyleTransfer.cli_name().into(),
        protocol: format!("{} test TS triplets; SRA: style classifier vs the style clip's label; CRA: content classifier vs the content clip's label; TSI vs the content clip; FID against the test clips of those styles", idx.len()),
        columns,
        rows,
    })
}

/// What a run needs besides the options.
pub struct BenchInputs<'a> {
    pub set: &'a EvalSet,
    pub texts: &'a dyn TextTable,
    pub evaluator: &'a Evaluator,
    pub evaluator_dir: &'a Path,
    pub generator: &'a Model,
    pub checkpoint_dir: &'a Path,
    /// Token states of the following and path sections' prompts (templates, held-out
    /// paraphrases; see [`crate::following::prompts`]), which the data's text cache lacks.
    pub prompts: Option<&'a dyn TextTable>,
}

/// Total samples a run generates (for the progress bar).
pub fn planned_samples(o: &BenchOptions) -> usize {
    // Hinted sections and the trajectory edit run twice: plain and with hint projection.
    let on = |k: &str| o.runs(k) as usize;
    on("text") * (o.text + o.mm_texts * o.mm_gens)
        + on("trajectory") * 4 * o.trajectory
        + on("inbetween") * 6 * o.inbetween
        + on("text-edit") * o.edit
        + on("trajectory-edit") * 2 * o.edit
        + on("style") * o.style
        + on("following") * 2 * o.following * (data::captions::CONTENTS.len() + data::captions::STYLES.len())
        + on("paths") * 5 * o.path_seeds * crate::following::sketch_paths(120).len()
}

/// Runs every section and returns the report.
pub fn run(inp: &BenchInputs, opts: &BenchOptions) -> Result<Report> {
    let t0 = Instant::now();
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
    let pb = if opts.progress {
        let pb = indicatif::ProgressBar::new(planned_samples(opts) as u64);
        pb.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix:>10} [{bar:30}] {pos}/{len} samples ({elapsed}, eta {eta})",
            )
            .expect("template")
            .progress_chars("=> "),
        );
        pb.set_prefix("eval");
        pb
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut c = Ctx {
        set,
        texts: inp.texts,
        ev: inp.evaluator,
        gen: inp.generator,
        opts,
        real,
        train_captions,
        sampling: BTreeMap::new(),
        pb,
    };
    opts.check_sections()?;
    let mut sections = Vec::new();
    if opts.runs("text") {
        sections.push(text_generation(&mut c)?);
    }
    let cj = CONTROL_JOINTS;
    if opts.runs("trajectory") {
        sections.push(hinted_section(
            &mut c,
            3,
            opts.trajectory,
            Task::TextTrajectory,
            "Trajectory generation (pelvis)".into(),
            "text + the test clip's pelvis on 100 % of frames".into(),
            "error",
            &|_, f, _| data::masks::pelvis(f),
        )?);
        sections.push(hinted_section(
            &mut c,
            4,
            opts.trajectory,
            Task::TextTrajectory,
            "Trajectory generation (all joints)".into(),
            format!("text + one control joint of {cj:?} per sample in turn (100 % of frames); figures averaged over the joints"),
            "error",
            &|k, f, _| {
                let mut row = [false; NUM_JOINTS];
                row[cj[k % cj.len()]] = true;
                vec![row; f]
            },
        )?);
    }
    for (s, k) in [(5u64, 1usize), (6, 5), (7, 20)].into_iter().filter(|_| opts.runs("inbetween")) {
        sections.push(hinted_section(
            &mut c,
            s,
            opts.inbetween,
            Task::TextInbetween,
            format!("In-betweening ({k} keyframe{})", if k == 1 { "" } else { "s" }),
            format!("text + all 22 joints of the test clip on {k} random frames"),
            "keyframe error",
            &|_, f, rng| {
                let keys = rand::seq::index::sample(rng, f, k.min(f)).into_vec();
                data::masks::keyframes_at(f, &keys)
            },
        )?);
    }
    if opts.runs("text-edit") {
        sections.push(edit_section(&mut c, 8, Task::TextEdit)?);
    }
    if opts.runs("trajectory-edit") {
        sections.push(edit_section(&mut c, 10, Task::TrajectoryEdit)?);
    }
    if opts.runs("style") {
        let has_style = inp.generator.style_encoder.is_some();
        sections.push(style_section(&mut c, has_style)?);
    }
    let named = |k: &str| opts.sections.iter().any(|s| s == k);
    if inp.prompts.is_none() && (named("following") || named("paths")) {
        return Err(EvalError::Data(
            "the following and paths sections need their prompts encoded (BenchInputs::prompts)".into(),
        ));
    }
    if let Some(texts) = inp.prompts.filter(|_| opts.runs("following") || opts.runs("paths")) {
        let f = crate::following::Following {
            texts,
            per_label: opts.following,
            path_seeds: opts.path_seeds,
            frames: 120,
            steps: opts.steps,
            seed: opts.seed,
        };
        let ev = inp.evaluator;
        let generator = inp.generator;
        let mut gen = |task: Task, req: &Request| c.generate(task, req);
        if opts.runs("following") {
            sections.extend(crate::following::content_sections(&f, set, ev, &mut gen)?);
            sections.extend(crate::following::style_sections(&f, set, ev, &mut gen)?);
        }
        if opts.runs("paths") {
            let lock = |rows: &mut Vec<FeatureRow>, req: &Request| -> Result<()> {
                generator.lock_feet(rows, req).map(|_| ()).map_err(EvalError::from)
            };
            sections.push(crate::following::path_section(&f, set, generator.joint_stats.mean[0][1], &mut gen, &lock)?);
        }
    }
    c.pb.finish_and_clear();
    let aits = c.sampling.iter().map(|(k, (s, n))| (k.clone(), s / *n as f64)).collect();
    let floor = floor_checks(&sections);
    // A training run's f32 weights, or a web model directory's f16 ones.
    let ckpt_w = [mft::checkpoint::WEIGHTS_FILE, generation::bundle::WEB_WEIGHTS]
        .iter()
        .map(|f| inp.checkpoint_dir.join(f))
        .find(|p| p.is_file())
        .unwrap_or_else(|| inp.checkpoint_dir.join(mft::checkpoint::WEIGHTS_FILE));
    let step = generation::bundle::read_run_state(inp.checkpoint_dir).ok().map(|s| s.step);
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    Ok(Report {
        checkpoint: inp.checkpoint_dir.display().to_string(),
        checkpoint_sha256: file_sha256(&ckpt_w)?,
        checkpoint_step: step,
        evaluator: inp.evaluator_dir.display().to_string(),
        evaluator_sha256: file_sha256(&inp.evaluator_dir.join(crate::evaluator::WEIGHTS_FILE))?,
        evaluator_quality: inp.evaluator.config.quality.clone(),
        data_hash: set.data_hash.clone(),
        date: utc_date(now),
        options: opts.clone(),
        sections,
        aits,
        floor,
        seconds: t0.elapsed().as_secs_f64(),
        threads: std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "unset".into()),
    })
}
