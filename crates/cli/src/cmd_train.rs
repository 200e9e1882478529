//! `motionlab train`: trains the MFT on a prepared data directory with the Motion Curriculum.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use clap::Args;
use data::curriculum::CurriculumConfig;
use data::dataset::PreparedSet;
use data::task::Task;
use mft::MftConfig;
use text::EmbeddingCache;
use train::set::TrainSet;
use train::trainer::{train, TrainOptions};

/// File name of the text embedding cache inside the data directory.
pub use data::dataset::TEXT_CACHE;

/// glibc malloc settings that stop large tensors being returned to the OS every step
/// (TOOLCHAIN §12: 15-20 % faster training steps).
const MALLOC_TUNABLES: &str =
    "glibc.malloc.mmap_threshold=4294967295:glibc.malloc.trim_threshold=4294967295:glibc.malloc.top_pad=1073741824";

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Prepared data directory (output of `motionlab prepare`).
    #[arg(long)]
    pub data: PathBuf,
    /// Model size: a named config (mft-tiny, mft-s, mft-l) or a JSON config file. With
    /// --resume it defaults to the checkpoint's config and must match it when given.
    #[arg(long)]
    pub config: Option<String>,
    /// Checkpoint directory (weights, optimizer, stats, state, losses.csv, losses.png).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    /// Continue the run whose checkpoint is in the output directory.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many minutes of training in this invocation.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Stop after this many optimiser steps in this invocation.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Items per batch (one task per batch) [default: 32, or the checkpoint's with --resume].
    #[arg(long)]
    pub batch: Option<usize>,
    /// Minutes between checkpoints.
    #[arg(long, default_value_t = 5.0)]
    pub checkpoint_minutes: f64,
    /// AdamW learning rate [default: 1e-4]. With --resume: the checkpoint's, or this one from
    /// here on when given (e.g. a lower rate for the last hours of a run).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Seed of the initial weights and of every batch.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Multiplies every curriculum boundary (1.0 = the official 1000 + 7 x 200 virtual epochs
    /// of 23 384 samples). Ignored with --resume (the checkpoint's schedule continues).
    #[arg(long, default_value_t = 1.0)]
    pub schedule_scale: f64,
    /// Validation interval in unscaled virtual epochs (the official 25).
    #[arg(long, default_value_t = 25.0)]
    pub eval_every: f64,
    /// Items of each task's fixed validation batch.
    #[arg(long, default_value_t = 16)]
    pub val_items: usize,
    /// Installed MiniLM directory (default: .cache/minilm of the workspace), used once to build
    /// the text embedding cache of the data directory.
    #[arg(long)]
    pub text_encoder: Option<PathBuf>,
    /// Per-item weighting of the flow loss: `uniform` (the paper's velocity MSE), `sigma-floor:F`
    /// (weight σ²/max(σ, F)², see mft::flow), or `auto` = sigma-floor:0.2 for a data-head config
    /// and uniform for a velocity head. Ignored with --resume (the run keeps its own).
    #[arg(long, default_value = "auto")]
    pub loss_weight: String,
    /// Style encoder directory (`motionlab train-style`): every clip is embedded once and the
    /// style tasks (style generation, style transfer) are trained; the checkpoint keeps a copy
    /// (and of its style_centroids.safetensors, for export-web).
    /// With --resume the checkpoint's own copy is used when this is not given.
    #[arg(long)]
    pub style_encoder: Option<PathBuf>,
    /// Train a specialist on these tasks only (comma-separated task names, e.g. `text`), without
    /// the curriculum, for the unified-against-specialist comparison. A new run only.
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<Task>,
    /// Train without the curriculum: every task from the first step, drawn by replay weight
    /// with the same 5 % unconditional and 5 % reconstruction batches (the curriculum ablation).
    /// A new run only.
    #[arg(long)]
    pub no_curriculum: bool,
    /// Label balance of the clip draw, 0 to 1: 0 draws every content label equally often (then
    /// every style within it), 1 every clip equally often (so a 400-take content is drawn 400
    /// times as often as a 1-take kick). With --resume: the checkpoint's, or this one from here on.
    /// [default: 0 for a new run]
    #[arg(long)]
    pub balance: Option<f64>,
    /// Start a new run from the weights of this model directory (a training checkpoint or a web
    /// model such as web/models/default) instead of random ones: a fine-tune. Its config and
    /// statistics must match the run's.
    #[arg(long, conflicts_with = "resume")]
    pub init: Option<PathBuf>,
    /// A new run's zero-started condition paths (mft-s-cond's `align.hint`, `pool.text`) learn at
    /// this many times --lr while the rest of the model keeps --lr (recorded in the state, so a
    /// resumed run keeps it).
    #[arg(long, conflicts_with = "resume")]
    pub zero_started_lr_scale: Option<f64>,
    /// Weight of the foot-contact loss: the squared speed (m/s)² of the predicted ankles and toes
    /// where the real motion's feet are planted, added to the flow loss (train::footloss; 0:
    /// none). With --resume: the checkpoint's, or this one from here on. [default: 0 for a new run]
    #[arg(long)]
    pub foot_contact: Option<f64>,
    /// The foot-contact loss counts only items whose flow time σ lies below this, weighted
    /// (1 − σ/S)² (a new run; default: every item, weight 1).
    #[arg(long, conflicts_with = "resume")]
    pub foot_contact_below: Option<f64>,
    /// Weight of the foot-velocity loss: the squared error (m/s)² of the predicted ankles' and
    /// toes' velocity against the real motion's, on every frame and at every flow time, added to
    /// the flow loss (train::footloss; a new run; 0: none).
    #[arg(long, conflicts_with = "resume")]
    pub foot_velocity: Option<f64>,
    /// Do not re-run the process with the glibc malloc tunables set.
    #[arg(long)]
    pub no_malloc_tuning: bool,
    /// Where the model trains: cpu, or cuda / cuda:N (a binary built with `--features cuda`,
    /// scripts/build-cuda.sh). Checkpoints are the same files on either, so a run may move.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// With --resume: start AdamW's moments afresh instead of reading optimizer.safetensors
    /// (a checkpoint may then be sent without it, a third of the size).
    #[arg(long, requires = "resume")]
    pub fresh_optimizer: bool,
}

/// Re-executes the current command with `GLIBC_TUNABLES` set when it is not (it must be set
/// before the process starts). Returns `Some(exit code)` when the child ran.
fn reexec_with_tunables(disabled: bool) -> Result<Option<i32>> {
    if disabled || !cfg!(target_os = "linux") || std::env::var_os("GLIBC_TUNABLES").is_some() {
        return Ok(None);
    }
    let exe = std::env::current_exe().context("cannot find the motionlab executable")?;
    // Ctrl-C reaches the child too (same process group); the parent only waits for it.
    ctrlc::set_handler(|| {}).context("cannot install the Ctrl-C handler")?;
    let status = std::process::Command::new(exe)
        .args(std::env::args_os().skip(1))
        .env("GLIBC_TUNABLES", MALLOC_TUNABLES)
        .status()
        .context("cannot re-run motionlab with GLIBC_TUNABLES")?;
    Ok(Some(status.code().unwrap_or(1)))
}

/// Parses `--loss-weight` for a config.
pub fn parse_loss_weight(spec: &str, config: &MftConfig) -> Result<mft::LossWeight> {
    let w = match spec {
        "auto" => match config.prediction {
            mft::Prediction::Data => mft::LossWeight::SigmaFloor(0.2),
            mft::Prediction::Velocity => mft::LossWeight::Uniform,
        },
        "uniform" => mft::LossWeight::Uniform,
        other => match other.strip_prefix("sigma-floor:").map(str::parse::<f64>) {
            Some(Ok(f)) => mft::LossWeight::SigmaFloor(f),
            _ => bail!("--loss-weight {other:?}: expected auto, uniform or sigma-floor:F (e.g. sigma-floor:0.2)"),
        },
    };
    w.validate().with_context(|| format!("--loss-weight {spec:?}"))?;
    Ok(w)
}

/// A named config or a JSON file.
pub fn resolve_config(spec: &str) -> Result<(MftConfig, Option<String>)> {
    if MftConfig::NAMES.contains(&spec) {
        return Ok((MftConfig::named(spec)?, Some(spec.to_string())));
    }
    let path = Path::new(spec);
    if !path.exists() {
        bail!("--config {spec:?}: neither a named config ({}) nor an existing JSON file", MftConfig::NAMES.join(", "));
    }
    let s = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok((MftConfig::from_json(&s).with_context(|| format!("{}", path.display()))?, None))
}

/// Loads the data directory's text cache, building it when missing or incomplete.
pub fn text_cache(data: &Path, texts: &[String], encoder_dir: Option<&Path>) -> Result<EmbeddingCache> {
    let path = data.join(TEXT_CACHE);
    let dir = encoder_dir.map(Path::to_path_buf).unwrap_or_else(text::weights::default_dir);
    EmbeddingCache::load_or_build(&path, texts, &dir, &mut |m| eprintln!("{m}")).with_context(|| {
        format!(
            "text cache {} (the text encoder is read from {}; run `motionlab text-encoder` first)",
            path.display(),
            dir.display()
        )
    })
}

/// Loads the style encoder (`--style-encoder`, or the checkpoint's own on `--resume`), fills
/// `set.style_embeddings` with the embedding of every clip, and returns the encoder's files.
fn style_embeddings(a: &TrainArgs, set: &mut TrainSet) -> Result<Option<(PathBuf, PathBuf)>> {
    let own = if a.resume { train::checkpoint::style_encoder_files(&a.out) } else { None };
    let files = match (&a.style_encoder, own) {
        (Some(dir), own) => {
            let (w, c) =
                train::style::encoder_files(dir).with_context(|| format!("--style-encoder {}", dir.display()))?;
            if let Some((ow, oc)) = own {
                let same =
                    |x: &Path, y: &Path| std::fs::read(x).ok().zip(std::fs::read(y).ok()).is_some_and(|(p, q)| p == q);
                if !(same(&w, &ow) && same(&c, &oc)) {
                    bail!(
                        "--style-encoder {}: the checkpoint in {} was trained with another style encoder",
                        dir.display(),
                        a.out.display()
                    );
                }
            }
            (w, c)
        }
        (None, Some(own)) => own,
        (None, None) => return Ok(None),
    };
    let enc = train::style::load_encoder_files(&files.0, &files.1, &candle_core::Device::Cpu)?;
    // The per-label centroids travel with the checkpoint too (export-web ships them).
    if let Some(dir) = &a.style_encoder {
        let (from, to) = (dir.join(train::style::CENTROIDS_FILE), a.out.join(train::style::CENTROIDS_FILE));
        if from.is_file() && from != to {
            std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
            std::fs::copy(&from, &to).with_context(|| format!("cannot copy {} to {}", from.display(), to.display()))?;
        }
    }
    let t0 = std::time::Instant::now();
    let emb = train::style::embed_set(&enc, set, &mut |_, _| {})?;
    eprintln!(
        "style embeddings of {} clips from {} in {:.1} s",
        emb.len(),
        files.0.display(),
        t0.elapsed().as_secs_f64()
    );
    set.style_embeddings = Some(emb);
    set.validate()?;
    Ok(Some(files))
}

pub fn run(a: TrainArgs) -> Result<()> {
    if let Some(code) = reexec_with_tunables(a.no_malloc_tuning)? {
        if code != 0 {
            std::process::exit(code);
        }
        return Ok(());
    }
    if a.minutes.is_none() && a.steps.is_none() {
        bail!("give a budget: --minutes M and/or --steps N");
    }
    if let Some(m) = a.minutes {
        if !(m.is_finite() && m > 0.0) {
            bail!("--minutes {m}: must be positive");
        }
    }
    // Before the data is read: a GPU that is not there is said at once.
    let (_, device) = mft::device::open(&a.device)?;
    let (config, config_name) = match (&a.config, a.resume) {
        (Some(spec), _) => resolve_config(spec)?,
        (None, true) => {
            let c = mft::checkpoint::read_config(&a.out).with_context(|| format!("--resume: {}", a.out.display()))?;
            let name = train::checkpoint::read_state(&a.out)?.config_name;
            (c, name)
        }
        (None, false) => bail!("--config is required (mft-tiny, mft-s, mft-l or a JSON file)"),
    };
    let prepared =
        PreparedSet::open(&a.data).with_context(|| format!("cannot open prepared data {}", a.data.display()))?;
    let mut p = TrainSet::from_prepared(&prepared)?;
    drop(prepared);
    let texts = text_cache(&a.data, &p.set.all_texts(), a.text_encoder.as_deref())?;
    let style_files = style_embeddings(&a, &mut p.set)?;
    let excluded_style = p.set.style_embeddings.is_none();

    let mut opts = TrainOptions::new(&a.out);
    // A resumed run keeps its batch size, its schedule and its loss weighting unless told otherwise.
    let resumed = if a.resume { Some(train::checkpoint::read_state(&a.out)?) } else { None };
    opts.batch = a.batch.or(resumed.as_ref().map(|s| s.batch)).unwrap_or(32);
    opts.max_steps = a.steps;
    opts.max_minutes = a.minutes;
    opts.checkpoint_minutes = a.checkpoint_minutes;
    opts.seed = a.seed;
    if let Some(lr) = a.lr {
        if !(lr.is_finite() && lr > 0.0 && lr < 1.0) {
            bail!("--lr {lr}: must be in (0, 1)");
        }
    }
    opts.adamw.lr = a.lr.unwrap_or(1e-4);
    opts.resume_lr = if a.resume { a.lr } else { None };
    if let Some(b) = a.balance {
        if !(0.0..=1.0).contains(&b) {
            bail!("--balance {b}: must be in [0, 1] (0 = every content equally often, 1 = every clip)");
        }
    }
    opts.balance = a.balance.unwrap_or(0.0);
    opts.resume_balance = if a.resume { a.balance } else { None };
    if let Some(w) = a.foot_contact {
        if !(w.is_finite() && (0.0..=100.0).contains(&w)) {
            bail!("--foot-contact {w}: must be in [0, 100]");
        }
    }
    opts.foot_contact = a.foot_contact.unwrap_or(0.0);
    if let Some(s) = a.foot_contact_below {
        if !(s.is_finite() && s > 0.0 && s <= 1.0) {
            bail!("--foot-contact-below {s}: must be in (0, 1]");
        }
    }
    opts.foot_contact_below = a.foot_contact_below;
    if let Some(w) = a.foot_velocity {
        if !(w.is_finite() && (0.0..=100.0).contains(&w)) {
            bail!("--foot-velocity {w}: must be in [0, 100]");
        }
    }
    opts.foot_velocity = a.foot_velocity.unwrap_or(0.0);
    opts.resume_foot_contact = if a.resume { a.foot_contact } else { None };
    opts.init_from = a.init.clone();
    if let Some(k) = a.zero_started_lr_scale {
        if !(k.is_finite() && k > 0.0 && k <= 1e3) {
            bail!("--zero-started-lr-scale {k}: must be in (0, 1000]");
        }
        let names = config.zero_started_parameters();
        if names.is_empty() {
            bail!("--zero-started-lr-scale: this config has no zero-started condition paths (try mft-s-cond)");
        }
        opts.adamw.lr_scale = names.into_iter().map(|n| (n.to_string(), k)).collect();
    }
    opts.device = device;
    opts.fresh_optimizer = a.fresh_optimizer;
    opts.curriculum =
        CurriculumConfig { schedule_scale: a.schedule_scale, eval_every_epochs: a.eval_every, ..Default::default() };
    opts.resume = a.resume;
    opts.config_name = config_name.clone();
    opts.val_items = a.val_items;
    opts.style_encoder = style_files;
    opts.loss_weight = parse_loss_weight(&a.loss_weight, &config)?;
    if a.resume && !a.tasks.is_empty() {
        bail!("--tasks applies to a new run; a resumed run keeps its own schedule");
    }
    opts.specialist = a.tasks.clone();
    if a.no_curriculum {
        if a.resume || !a.tasks.is_empty() {
            bail!("--no-curriculum applies to a new unified run (not with --resume or --tasks)");
        }
        opts.curriculum.pretrain_epochs = 0.0;
        opts.curriculum.stage_epochs = 0.0;
    }
    if let Some(s) = &resumed {
        opts.curriculum = s.curriculum.config.clone();
        opts.loss_weight = s.loss_weight;
    }

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || {
            if stop.swap(true, Ordering::SeqCst) {
                eprintln!("\nsecond Ctrl-C: exiting without a checkpoint");
                std::process::exit(130);
            }
            eprintln!("\nCtrl-C: finishing this step and saving a checkpoint (Ctrl-C again to abort)");
        })
        .context("cannot install the Ctrl-C handler")?;
    }
    eprintln!(
        "training {}{} ({} parameters) on {} clips / {} pairs ({} train clips), batch {}, schedule scale {}, loss weight {:?}, device {}{}",
        config_name.as_deref().unwrap_or("custom config"),
        if a.tasks.is_empty() { String::new() } else { format!(" as a specialist on {:?}", a.tasks.iter().map(|t| t.cli_name()).collect::<Vec<_>>()) },
        config.parameter_count(),
        p.set.clips.len(),
        p.set.pairs.len(),
        p.train.clips.len(),
        opts.batch,
        opts.curriculum.schedule_scale,
        opts.loss_weight,
        mft::device::describe(&opts.device),
        if excluded_style { "; no style embeddings: style tasks excluded" } else { "" }
    );
    let s = train(&p.set, &texts, &p.train, &p.val, &config, &opts, &stop)?;
    let mut losses: Vec<_> = s.mean_loss.iter().collect();
    losses.sort_by_key(|(t, _)| t.index());
    println!(
        "steps {} -> {} ({:?}), {} samples seen, {:.1} s, {:.2} samples/s; checkpoint {}",
        s.start_step,
        s.end_step,
        s.stopped_by,
        s.samples_seen,
        s.seconds,
        s.samples_per_s,
        s.checkpoint.display()
    );
    for (t, l) in losses {
        println!("  mean loss {t}: {l:.4}");
    }
    Ok(())
}

#[derive(Args)]
pub struct AverageArgs {
    /// Checkpoint A (a run directory or a web model directory); the output keeps its config,
    /// statistics, instructions and style encoder.
    pub a: PathBuf,
    /// Checkpoint B: the same model, or the same model without A's zero-started condition paths.
    pub b: PathBuf,
    /// The weight of A, 0 to 1.
    #[arg(long, default_value_t = 0.5)]
    pub weight: f64,
    /// Output checkpoint directory (weights, config and A's companions; no optimizer state).
    #[arg(short, long)]
    pub output: PathBuf,
}

pub fn average(a: AverageArgs) -> Result<()> {
    let r = train::average::average(&a.a, &a.b, a.weight, &a.output)
        .with_context(|| format!("averaging {} and {}", a.a.display(), a.b.display()))?;
    let zero = if r.zero_started.is_empty() {
        String::new()
    } else {
        format!(
            ", {} of A's tensors mixed with zero (B lacks them: {})",
            r.zero_started.len(),
            r.zero_started.join(", ")
        )
    };
    eprintln!(
        "{} tensors = {} x {} + {} x {}{zero} -> {}",
        r.mixed,
        a.weight,
        a.a.display(),
        1.0 - a.weight,
        a.b.display(),
        a.output.display()
    );
    Ok(())
}
