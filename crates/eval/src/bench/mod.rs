//! The benchmark run: generates with a checkpoint through `generation::Model` on the
//! test split, scores ground truth, the nearest-neighbour retrieval baseline and the model with
//! the frozen evaluator, checks the floor of the results table, and renders it as Markdown.
//!
//! Sections (DESIGN.md "Protocols"): text generation (FID, R@1/2/3, MM-Dist, Diversity,
//! MultiModality), trajectory generation with text (pelvis, and each control joint in turn as
//! "all"; 100 % density), in-betweening with text (1, 5, 20 keyframes), text editing and
//! trajectory editing (generated → target and → source retrieval, FID to targets, control
//! error), style transfer (SRA, CRA, TSI, FID), and the sampling time per sample.
//!
//! The submodules: `report` (the tables, the floor checks, the Markdown), `ctx` (the state
//! of one run, the sections' seed streams, the helpers the sections share) and one per kind of
//! section: `text_gen` (text generation; not `text`, which names the text crate), `hinted`
//! (trajectory generation and in-betweening), `edit` (text and trajectory editing) and `style`.

use std::path::Path;
use std::time::Instant;

use data::task::Task;
use generation::{Model, Request};
use motion::features::FeatureRow;
use text::table::TextTable;

use crate::evaluator::Evaluator;
use crate::set::EvalSet;
use crate::{EvalError, Result};

mod ctx;
pub(crate) use ctx::{joints_locked, joints_of};
mod edit;
mod hinted;
mod report;
mod style;
mod text_gen;

use ctx::Ctx;
use edit::edit_section;
use hinted::{hinted_section, HintedSection, INBETWEEN};
pub use report::{file_sha256, floor_checks, markdown, utc_date, FloorCheck, Report, Row, Section};
use style::style_section;
use text_gen::text_generation;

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
    /// Text following: λ_C of its text generations (`None`: the task's default,
    /// `data::Task::default_cfg`).
    #[serde(default)]
    pub text_guidance: Option<f64>,
    /// The hinted generations (trajectory, in-betweening, the sketched paths): their λ_C
    /// (`None`: the task's default, `data::Task::default_cfg`).
    #[serde(default)]
    pub hint_guidance: Option<f64>,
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
            text_guidance: None,
            hint_guidance: None,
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
            text_guidance: None,
            hint_guidance: None,
        }
    }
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
    let _ = ctx::take_fit_tally(); // a fresh tally of this run's rigid fits
    let set = inp.set;
    let mut c = Ctx::new(inp, opts)?;
    opts.check_sections()?;
    let mut sections = Vec::new();
    if opts.runs("text") {
        sections.push(text_generation(&mut c)?);
    }
    if opts.runs("trajectory") {
        sections.push(hinted_section(&mut c, &HintedSection::trajectory_pelvis(opts.trajectory))?);
        sections.push(hinted_section(&mut c, &HintedSection::trajectory_all_joints(opts.trajectory))?);
    }
    for (keyframes, seed) in INBETWEEN.into_iter().filter(|_| opts.runs("inbetween")) {
        sections.push(hinted_section(&mut c, &HintedSection::inbetween(opts.inbetween, keyframes, seed))?);
    }
    if opts.runs("text-edit") {
        sections.push(edit_section(&mut c, Task::TextEdit)?);
    }
    if opts.runs("trajectory-edit") {
        sections.push(edit_section(&mut c, Task::TrajectoryEdit)?);
    }
    if opts.runs("style") {
        let has_style = inp.generator.style_encoder.is_some();
        sections.push(style_section(&mut c, has_style)?);
    }
    sections.extend(prompted_sections(&mut c, inp)?);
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
        rigid_fit: ctx::take_fit_tally(),
    })
}

/// The sections on the prompts of [`BenchInputs::prompts`]: text following and sketched paths
/// ([`crate::following`]), sampled through the run's generator; none without prompts, unless
/// the options name them (an error).
fn prompted_sections(c: &mut Ctx, inp: &BenchInputs) -> Result<Vec<Section>> {
    let opts = c.opts;
    let named = |k: &str| opts.sections.iter().any(|s| s == k);
    if inp.prompts.is_none() && (named("following") || named("paths")) {
        return Err(EvalError::Data(
            "the following and paths sections need their prompts encoded (BenchInputs::prompts)".into(),
        ));
    }
    let mut sections = Vec::new();
    if let Some(texts) = inp.prompts.filter(|_| opts.runs("following") || opts.runs("paths")) {
        let f = crate::following::Following {
            texts,
            per_label: opts.following,
            path_seeds: opts.path_seeds,
            frames: 120,
            steps: opts.steps,
            seed: opts.seed,
            text_guidance: opts.text_guidance,
            hint_guidance: opts.hint_guidance,
        };
        let ev = inp.evaluator;
        let generator = inp.generator;
        let mut gen = |task: Task, req: &Request| c.generate(task, req);
        if opts.runs("following") {
            sections.extend(crate::following::content_sections(&f, inp.set, ev, &mut gen)?);
            sections.extend(crate::following::style_sections(&f, inp.set, ev, &mut gen)?);
        }
        if opts.runs("paths") {
            let lock = |rows: &mut Vec<FeatureRow>, req: &Request| -> Result<()> {
                generator.lock_feet(rows, req).map(|_| ()).map_err(EvalError::from)
            };
            sections.push(crate::following::path_section(
                &f,
                inp.set,
                generator.joint_stats.mean[0][1],
                &mut gen,
                &lock,
            )?);
        }
    }
    Ok(sections)
}
