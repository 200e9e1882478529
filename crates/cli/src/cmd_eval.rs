//! `motionlab train-eval` (fit the frozen evaluator on the train split) and `motionlab eval`
//! (score a checkpoint against ground truth and the retrieval baseline; results.json and a
//! Markdown table).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use data::dataset::PreparedSet;
use eval::bench::{self, BenchInputs, BenchOptions};
use eval::evaluator::{fit, self_quality, Evaluator, FitOptions};
use eval::EvalSet;
use generation::Model;
use text::EmbeddingCache;

/// Train the evaluator (motion encoder + text head, style and content classifiers) on the
/// train split of a prepared set and report its quality on the test split.
#[derive(Args, Debug)]
pub struct TrainEvalArgs {
    /// Prepared data directory (`motionlab prepare`); its text_cache.safetensors is read (and
    /// built first when missing).
    #[arg(long, default_value = "data-prepared")]
    pub data: PathBuf,
    /// Output directory (evaluator.safetensors, evaluator.json).
    #[arg(short = 'o', long = "out", default_value = "runs/evaluator")]
    pub out: PathBuf,
    /// Epochs of the contrastive text-motion model.
    #[arg(long)]
    pub contrastive_epochs: Option<usize>,
    /// Epochs of each classifier.
    #[arg(long)]
    pub classifier_epochs: Option<usize>,
    /// Peak learning rate of the classifiers.
    #[arg(long)]
    pub classifier_lr: Option<f64>,
    /// Label balancing of the classifiers' batches: clips drawn ∝ n(label)^-balance (0: none,
    /// 1: every label equally often).
    #[arg(long)]
    pub balance: Option<f64>,
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Hide the progress bars.
    #[arg(long)]
    pub quiet: bool,
}

fn open(data: &Path) -> Result<(EvalSet, EmbeddingCache)> {
    let prepared = PreparedSet::open(data).with_context(|| format!("cannot open prepared data {}", data.display()))?;
    let set = EvalSet::from_prepared(&prepared).context("building the evaluation set")?;
    // Built with the default text encoder when `motionlab train` has not built it yet.
    let cache = crate::cmd_train::text_cache(data, &prepared.texts(), None)?;
    Ok((set, cache))
}

pub fn train_eval(a: TrainEvalArgs) -> Result<()> {
    let (set, cache) = open(&a.data)?;
    let mut opts = FitOptions { seed: a.seed, ..Default::default() };
    if let Some(e) = a.contrastive_epochs {
        opts.contrastive_epochs = e;
    }
    if let Some(e) = a.classifier_epochs {
        opts.classifier_epochs = e;
    }
    if let Some(lr) = a.classifier_lr {
        opts.classifier.lr = lr;
    }
    if let Some(x) = a.balance {
        opts.classifier.balance = x;
    }
    eprintln!("{} train clips, {} test clips; {:?}", set.train.len(), set.test.len(), opts);
    let mut ev = fit(&set, &cache, &opts, !a.quiet)?;
    let q = self_quality(&ev, &set, &cache, a.seed)?;
    ev.set_quality(q.clone());
    ev.save(&a.out).with_context(|| format!("saving {}", a.out.display()))?;
    let r = &ev.config.report;
    println!("evaluator -> {}", a.out.display());
    println!(
        "training: contrastive {} steps {:.0} s (loss {:.3} -> {:.3}), style {} steps {:.0} s, content {} steps {:.0} s, RAYON_NUM_THREADS={}",
        r.contrastive_steps, r.seconds[0], r.contrastive_loss_first, r.contrastive_loss_last_epoch, r.style_steps, r.seconds[1], r.content_steps, r.seconds[2], r.threads
    );
    let rp = q
        .r_precision
        .map(|r| format!("{:.3}/{:.3}/{:.3}", r[0], r[1], r[2]))
        .unwrap_or_else(|| "n/a (fewer than 32 distinct keys)".into());
    println!(
        "test split: text->motion R@1/2/3 {rp} over {} rows (groups of 32), MM-Dist {:.3}, Diversity {:.3}",
        q.r_precision_rows, q.mm_dist, q.diversity
    );
    println!(
        "classifiers: style {:.1} % (train {:.1} %), content {:.1} % (train {:.1} %) on {} labelled test clips",
        q.style_accuracy, q.style_accuracy_train, q.content_accuracy, q.content_accuracy_train, q.labelled_test_clips
    );
    let pct = |v: Option<f64>| v.map(|v| format!("{v:.1} %")).unwrap_or_else(|| "n/a".into());
    println!(
        "classifiers, mean per-label recall on the test clips: style {}, content {}",
        pct(q.style_accuracy_balanced),
        pct(q.content_accuracy_balanced)
    );
    Ok(())
}

/// Score a checkpoint on the test split against ground truth and the nearest-neighbour
/// retrieval baseline: text generation, trajectory (pelvis, all joints), in-betweening (1, 5, 20
/// keyframes), text editing, trajectory editing, style transfer, sampling time per sample.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Checkpoint directory written by `motionlab train`.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// Evaluator directory written by `motionlab train-eval`.
    #[arg(long, default_value = "runs/evaluator")]
    pub evaluator: PathBuf,
    /// Prepared data directory.
    #[arg(long, default_value = "data-prepared")]
    pub data: PathBuf,
    /// Few samples and 10 Euler steps: minutes on a CPU (figures are noisy).
    #[arg(long)]
    pub quick: bool,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Euler steps (default: 50, or 10 with --quick).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Run only these sections (comma-separated: text, trajectory, inbetween, text-edit,
    /// trajectory-edit, style) [default: all].
    #[arg(long, value_delimiter = ',')]
    pub sections: Vec<String>,
    /// Text-generation samples (default: 512, or 32 with --quick).
    #[arg(long)]
    pub text_samples: Option<usize>,
    /// Results as JSON.
    #[arg(short = 'o', long = "out", default_value = "results.json")]
    pub out: PathBuf,
    /// Also write the Markdown table here (e.g. RESULTS.md).
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Text following: generations per content or style and prompt set (default: 8, or 2 with --quick).
    #[arg(long)]
    pub following_samples: Option<usize>,
    /// Sketched paths: seeds per path and text (default: 4, or 1 with --quick).
    #[arg(long)]
    pub path_seeds: Option<usize>,
    /// Text following: λ_C of its text generations, to compare guidance scales (default: the
    /// task's, `data::Task::default_cfg`).
    #[arg(long)]
    pub text_guidance: Option<f64>,
    /// The hinted generations (trajectory, in-betweening, sketched paths): their λ_C, to
    /// compare guidance scales (default: each task's, `data::Task::default_cfg`).
    #[arg(long)]
    pub hint_guidance: Option<f64>,
    /// Installed MiniLM directory for the following and paths prompts (default: .cache/minilm).
    #[arg(long)]
    pub text_encoder: Option<PathBuf>,
    /// Where the model samples: cpu, or cuda / cuda:N (a binary built with `--features cuda`).
    /// The CUDA device is opened and checked; sampling on it waits for `generation::Model` to
    /// hold its tensors on a device other than the CPU (docs/GPU.md).
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

pub fn eval(a: EvalArgs) -> Result<()> {
    let (choice, _device) = mft::device::open(&a.device)?;
    if choice.is_cuda() {
        bail!(
            "--device {choice}: the GPU is there, but `motionlab eval` samples through generation::Model, whose \
             tensors live on the CPU (generation::bundle fixes its device); run eval with --device cpu (docs/GPU.md)"
        );
    }
    let gen = Model::load(&a.checkpoint).with_context(|| format!("--checkpoint {}", a.checkpoint.display()))?;
    let ev = Evaluator::load(&a.evaluator).with_context(|| format!("--evaluator {}", a.evaluator.display()))?;
    let (set, cache) = open(&a.data)?;
    if ev.config.data_hash != set.data_hash {
        eprintln!(
            "warning: the evaluator was trained on data with manifest hash {}, this data has {}",
            ev.config.data_hash, set.data_hash
        );
    }
    let mut opts = if a.quick { BenchOptions::quick(a.seed) } else { BenchOptions::full(a.seed) };
    if let Some(s) = a.steps {
        opts.steps = s;
    }
    if let Some(n) = a.text_samples {
        opts.text = n;
    }
    opts.sections = a.sections.clone();
    if let Some(n) = a.following_samples {
        opts.following = n;
    }
    if let Some(n) = a.path_seeds {
        opts.path_seeds = n;
    }
    opts.text_guidance = a.text_guidance;
    opts.hint_guidance = a.hint_guidance;
    opts.check_sections()?;
    opts.progress = !a.quiet;
    eprintln!(
        "evaluating {} ({} samples planned, {} steps)",
        a.checkpoint.display(),
        bench::planned_samples(&opts),
        opts.steps
    );
    // The following and paths sections ask in words the data's text cache does not hold.
    let prompts = if opts.runs("following") || opts.runs("paths") {
        let dir = a.text_encoder.clone().unwrap_or_else(text::weights::default_dir);
        let encoder = text::TextEncoder::load(&dir).with_context(|| {
            format!("cannot load the text encoder from {} (run `motionlab text-encoder` first)", dir.display())
        })?;
        let mut table = text::table::MemoryTextTable::new();
        for p in eval::following::prompts() {
            let e = encoder.encode(&p).with_context(|| format!("encoding {p:?}"))?;
            let tokens = e.tokens.flatten_all()?.to_vec1::<f32>()?;
            let sentence: [f32; text::HIDDEN] = e.sentence.as_slice().try_into().context("sentence vector width")?;
            table.insert(&p, tokens, sentence);
        }
        Some(table)
    } else {
        None
    };
    let inputs = BenchInputs {
        set: &set,
        texts: &cache,
        evaluator: &ev,
        evaluator_dir: &a.evaluator,
        generator: &gen,
        checkpoint_dir: &a.checkpoint,
        prompts: prompts.as_ref().map(|p| p as &dyn text::table::TextTable),
    };
    let report = bench::run(&inputs, &opts)?;
    let json = serde_json::to_string_pretty(&report)?;
    std::fs::write(&a.out, json).with_context(|| format!("cannot write {}", a.out.display()))?;
    let md = bench::markdown(&report);
    if let Some(p) = &a.markdown {
        std::fs::write(p, &md).with_context(|| format!("cannot write {}", p.display()))?;
    }
    println!("{md}");
    println!(
        "results -> {}{}",
        a.out.display(),
        a.markdown.as_ref().map(|p| format!(", {}", p.display())).unwrap_or_default()
    );
    Ok(())
}
