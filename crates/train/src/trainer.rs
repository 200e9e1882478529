//! The training loop: one task per batch drawn by the curriculum, rectified-flow loss, AdamW,
//! per-task losses in `losses.csv` with a plot beside it, validation that steers the replay
//! weights, checkpoints every few minutes, resume, and a clean stop on request.
//!
//! Validation metric (the curriculum's `F_i`): the flow loss of task i on a fixed validation
//! batch (`val_items` items drawn once from the validation clips with a seed of the task's
//! own), at fixed flow times σ_k = (k + ½)/val_items and fixed noise. Forward passes only, so it
//! costs a fraction of a training step per task, and with everything fixed it changes only
//! because the weights do. It uses the run's own loss weighting ([`LossWeight`]).

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use candle_nn::VarMap;
use data::curriculum::{Curriculum, CurriculumConfig};
use data::task::Task;
use mft::{flow_loss_and_estimate, flow_loss_weighted, flow_loss_with_weighted, FlowBatch, LossWeight, Mft, MftConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::batch::Batcher;
use crate::checkpoint::{self, SaveParts, TrainState, FORMAT};
use crate::footloss::FootContactLoss;
use crate::optim::{AdamW, AdamWParams};
use crate::plot;
use crate::set::{Selection, TrainSet};
use crate::texts::TextTable;
use crate::{Result, TrainError};

/// Name of the per-step loss log inside the output directory.
pub const LOSSES_CSV: &str = "losses.csv";
/// Name of the validation log inside the output directory.
pub const VALIDATION_CSV: &str = "validation.csv";
/// Name of the foot-contact loss log ([`crate::footloss`]; runs with a foot-contact weight).
pub const FOOT_CSV: &str = "foot_contact.csv";
/// Name of the loss plot inside the output directory.
pub const LOSSES_PNG: &str = "losses.png";

/// How a run is driven.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Checkpoint directory (also holds the CSV logs and the plot).
    pub out_dir: PathBuf,
    pub batch: usize,
    /// Optimiser steps to take in this invocation.
    pub max_steps: Option<u64>,
    /// Wall-clock budget of this invocation, minutes.
    pub max_minutes: Option<f64>,
    /// Wall-clock interval between checkpoints, minutes.
    pub checkpoint_minutes: f64,
    pub seed: u64,
    pub adamw: AdamWParams,
    pub curriculum: CurriculumConfig,
    /// Continue from the checkpoint in `out_dir`.
    pub resume: bool,
    /// Named config the run starts from (recorded in the state).
    pub config_name: Option<String>,
    /// Items of each task's fixed validation batch.
    pub val_items: usize,
    /// Print a log line every this many steps when no progress bar is shown.
    pub log_every: u64,
    /// Draw a progress bar (when stderr is a terminal).
    pub progress: bool,
    /// Style encoder files (weights, config) to record in checkpoints.
    pub style_encoder: Option<(PathBuf, PathBuf)>,
    /// Per-item weighting of the flow loss of a new run (a resumed run keeps its own).
    pub loss_weight: LossWeight,
    /// A new run trains a specialist on these tasks only (no curriculum); empty = the unified
    /// model. A resumed run keeps its own schedule.
    pub specialist: Vec<Task>,
    /// A resumed run continues at this learning rate instead of its own (recorded in the state).
    pub resume_lr: Option<f64>,
    /// Label balance α of the training draw of a new run ([`crate::batch::BalancedPool`]);
    /// a resumed run keeps its own unless `resume_balance` is given.
    pub balance: f64,
    /// A resumed run continues with this balance instead of its own (recorded in the state).
    pub resume_balance: Option<f64>,
    /// A new run starts from the weights of this model directory (a training checkpoint or a
    /// web model) instead of random ones: a fine-tune. The data's statistics must equal the
    /// model's.
    pub init_from: Option<PathBuf>,
    /// The candle device the model, the optimiser and the batches live on (`--device`, opened by
    /// [`mft::device`]); checkpoints are the same files whatever the device.
    pub device: Device,
    /// A resumed run starts AdamW's moments afresh instead of reading `optimizer.safetensors`
    /// (which may then be absent: a checkpoint sent without it is a third of the size).
    pub fresh_optimizer: bool,
    /// Weight of the foot-contact loss ([`crate::footloss`]) next to the flow loss, for a new run
    /// (0: none); a resumed run keeps its own unless `resume_foot_contact` is given.
    pub foot_contact: f64,
    /// A resumed run continues with this foot-contact weight instead of its own (recorded).
    pub resume_foot_contact: Option<f64>,
    /// The foot-contact loss counts only items below this flow time ([`FootContactLoss::below_sigma`]);
    /// a new run's, recorded in the state.
    pub foot_contact_below: Option<f64>,
    /// Weight of the foot-velocity loss ([`crate::footloss`], every frame, every σ) for a new run
    /// (0: none); a resumed run keeps its own.
    pub foot_velocity: f64,
}

impl TrainOptions {
    /// Defaults: batch 32, checkpoints every 5 minutes, seed 0, AdamW lr 1e-4, the CPU.
    pub fn new(out_dir: impl Into<PathBuf>) -> Self {
        TrainOptions {
            out_dir: out_dir.into(),
            batch: 32,
            max_steps: None,
            max_minutes: None,
            checkpoint_minutes: 5.0,
            seed: 0,
            adamw: AdamWParams::default(),
            curriculum: CurriculumConfig::default(),
            resume: false,
            config_name: None,
            val_items: 16,
            log_every: 25,
            progress: true,
            style_encoder: None,
            loss_weight: LossWeight::Uniform,
            specialist: Vec::new(),
            resume_lr: None,
            balance: 1.0,
            resume_balance: None,
            init_from: None,
            device: Device::Cpu,
            fresh_optimizer: false,
            foot_contact: 0.0,
            resume_foot_contact: None,
            foot_contact_below: None,
            foot_velocity: 0.0,
        }
    }
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    Steps,
    Minutes,
    /// The stop flag was raised (Ctrl-C).
    Interrupted,
}

/// What a run did.
#[derive(Clone, Debug)]
pub struct TrainSummary {
    pub start_step: u64,
    pub end_step: u64,
    pub samples_seen: u64,
    /// Wall time of this invocation's training steps (validation and checkpoints included).
    pub seconds: f64,
    /// Training samples per second in this invocation.
    pub samples_per_s: f64,
    pub stopped_by: StopReason,
    pub checkpoint: PathBuf,
    /// Mean training loss per task in this invocation.
    pub mean_loss: HashMap<Task, f64>,
}

/// One row of `losses.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct LossRow {
    pub step: u64,
    pub samples: u64,
    pub elapsed_s: f64,
    pub phase: String,
    pub task: Task,
    pub loss: f64,
}

/// One row of `validation.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct ValRow {
    pub step: u64,
    pub samples: u64,
    pub task: Task,
    pub metric: f64,
    pub weight: f64,
}

struct ValItem {
    task: Task,
    batch: FlowBatch,
    sigma: Tensor,
    eps: Tensor,
}

/// Builds the fixed validation batches of every task `batcher` can serve.
fn build_validation(batcher: &Batcher, items: usize, device: &Device) -> Result<Vec<ValItem>> {
    let mut out = Vec::new();
    if items == 0 {
        return Ok(out);
    }
    for task in batcher.available_tasks() {
        let mut rng = ChaCha8Rng::seed_from_u64(0x7A11_DA7A ^ task.index() as u64);
        let batch = batcher.batch(task, items, &mut rng)?;
        let (b, t, c) = batch.x0.dims3()?;
        let sigma: Vec<f32> = (0..b).map(|k| (k as f32 + 0.5) / b as f32).collect();
        let sigma = Tensor::from_vec(sigma, b, device)?;
        let eps = Tensor::from_vec(mft::sampler::standard_normals(&mut rng, b * t * c), (b, t, c), device)?;
        out.push(ValItem { task, batch, sigma, eps });
    }
    Ok(out)
}

fn read_loss_rows(path: &Path, upto_step: u64) -> Vec<LossRow> {
    let Ok(s) = std::fs::read_to_string(path) else { return Vec::new() };
    s.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != 6 {
                return None;
            }
            Some(LossRow {
                step: f[0].parse().ok()?,
                samples: f[1].parse().ok()?,
                elapsed_s: f[2].parse().ok()?,
                phase: f[3].to_string(),
                task: f[4].parse().ok()?,
                loss: f[5].parse().ok()?,
            })
        })
        .filter(|r| r.step <= upto_step)
        .collect()
}

fn read_val_rows(path: &Path, upto_step: u64) -> Vec<ValRow> {
    let Ok(s) = std::fs::read_to_string(path) else { return Vec::new() };
    s.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != 5 {
                return None;
            }
            Some(ValRow {
                step: f[0].parse().ok()?,
                samples: f[1].parse().ok()?,
                task: f[2].parse().ok()?,
                metric: f[3].parse().ok()?,
                weight: f[4].parse().ok()?,
            })
        })
        .filter(|r| r.step <= upto_step)
        .collect()
}

fn write_loss_csv(path: &Path, rows: &[LossRow]) -> Result<std::fs::File> {
    let mut f = std::fs::File::create(path).map_err(|e| TrainError::io(path, e))?;
    let mut s = String::from("step,samples,elapsed_s,phase,task,loss\n");
    for r in rows {
        s.push_str(&loss_line(r));
    }
    f.write_all(s.as_bytes()).map_err(|e| TrainError::io(path, e))?;
    Ok(f)
}

fn loss_line(r: &LossRow) -> String {
    format!("{},{},{:.3},{},{},{:.6}\n", r.step, r.samples, r.elapsed_s, r.phase, r.task.cli_name(), r.loss)
}

fn val_line(r: &ValRow) -> String {
    format!("{},{},{},{:.6},{:.6}\n", r.step, r.samples, r.task.cli_name(), r.metric, r.weight)
}

fn write_val_csv(path: &Path, rows: &[ValRow]) -> Result<std::fs::File> {
    let mut f = std::fs::File::create(path).map_err(|e| TrainError::io(path, e))?;
    let mut s = String::from("step,samples,task,metric,weight\n");
    for r in rows {
        s.push_str(&val_line(r));
    }
    f.write_all(s.as_bytes()).map_err(|e| TrainError::io(path, e))?;
    Ok(f)
}

fn vars_of(varmap: &VarMap) -> HashMap<String, Var> {
    varmap.data().lock().expect("varmap lock").clone()
}

/// Phase label without commas (it goes into a CSV column).
fn phase_key(c: &Curriculum, samples: u64) -> String {
    phase_label(c, samples).replace(',', ";")
}

/// The schedule's phase, or the specialist's tasks.
fn phase_label(c: &Curriculum, samples: u64) -> String {
    if c.is_specialist() {
        let names: Vec<&str> = c.only.iter().map(|t| t.cli_name()).collect();
        return format!("specialist ({})", names.join("+"));
    }
    c.phase_at(samples).label()
}

/// Trains (or resumes) a model on `set`, drawing batches from `train_sel` and validating on
/// `val_sel` (the training selection serves the tasks the validation one cannot).
/// Returns when the step or time budget is spent or `stop` is raised; a checkpoint is always
/// written before returning.
pub fn train(
    set: &TrainSet,
    texts: &dyn TextTable,
    train_sel: &Selection,
    val_sel: &Selection,
    config: &MftConfig,
    opts: &TrainOptions,
    stop: &AtomicBool,
) -> Result<TrainSummary> {
    let device = opts.device.clone();
    if opts.batch == 0 || opts.batch > 4096 {
        return Err(TrainError::invalid("batch", format!("{} (1 to 4096 allowed)", opts.batch)));
    }
    if opts.max_steps.is_none() && opts.max_minutes.is_none() {
        return Err(TrainError::invalid("budget", "give a step count or a time budget"));
    }
    let balance = if opts.resume {
        match opts.resume_balance {
            Some(b) => b,
            None => checkpoint::read_state(&opts.out_dir)?.balance,
        }
    } else {
        opts.balance
    };
    let batcher = Batcher::balanced(set, texts, &device, train_sel, balance)?;
    // Validation batches are drawn uniformly, whatever the training balance, so that runs with
    // different balances are compared on the same items.
    let val_batcher = Batcher::with_selection(set, texts, &device, val_sel).ok();
    let available = batcher.available_tasks();
    let excluded: Vec<Task> = Task::ALL.into_iter().filter(|t| !available.contains(t)).collect();
    for must in [Task::Unconditional, Task::Reconstruction, Task::MaskedReconstruction] {
        if !available.contains(&must) {
            return Err(TrainError::Data(format!("the training clips cannot serve task {must}")));
        }
    }

    let dir = &opts.out_dir;
    let (varmap, model, mut opt, mut state) = if opts.resume {
        let mut state = checkpoint::read_state(dir)?;
        // A shard of the run's data (or the whole set a shard run was cut from) resumes it.
        let related = set.shard_of.as_deref() == Some(state.manifest_hash.as_str());
        if state.manifest_hash != set.manifest_hash && !related {
            return Err(TrainError::checkpoint(
                dir,
                format!(
                    "trained on data with manifest hash {}, but this data has {}",
                    state.manifest_hash, set.manifest_hash
                ),
            ));
        }
        let found = mft::checkpoint::read_config(dir)?;
        mft::checkpoint::check_config(&found, config)?;
        let loaded = mft::checkpoint::load(dir, &device)?;
        if let Some(lr) = opts.resume_lr {
            state.adamw.lr = lr;
        }
        state.balance = balance;
        if let Some(w) = opts.resume_foot_contact {
            state.foot_contact = w;
        }
        let mut opt = AdamW::new(&vars_of(&loaded.varmap), state.adamw.clone())?;
        if !opts.fresh_optimizer {
            checkpoint::load_optimizer(dir, &mut opt)?;
        }
        (loaded.varmap, loaded.model, opt, state)
    } else {
        if dir.join(checkpoint::STATE_FILE).exists() {
            return Err(TrainError::checkpoint(
                dir,
                "already holds a checkpoint: pass --resume to continue it, or choose another directory",
            ));
        }
        config.validate()?;
        opts.loss_weight.validate()?;
        let varmap = VarMap::new();
        let model = Mft::init_seeded(&varmap, config, opts.seed, &device)?;
        if let Some(from) = &opts.init_from {
            checkpoint::init_weights(&varmap, config, from, &set.stats)?;
        }
        let opt = AdamW::new(&vars_of(&varmap), opts.adamw.clone())?;
        let mut curriculum = Curriculum::new(opts.curriculum.clone())?;
        curriculum.exclude(&excluded);
        if let Some(t) = opts.specialist.iter().find(|t| excluded.contains(t)) {
            return Err(TrainError::Data(format!("the training data cannot serve the specialist's task {t}")));
        }
        curriculum.specialise(&opts.specialist);
        let state = TrainState {
            format: FORMAT.to_string(),
            step: 0,
            samples_seen: 0,
            elapsed_s: 0.0,
            config_name: opts.config_name.clone(),
            batch: opts.batch,
            seed: opts.seed,
            adamw: opts.adamw.clone(),
            curriculum,
            manifest_hash: set.manifest_hash.clone(),
            excluded_tasks: excluded.clone(),
            loss_weight: opts.loss_weight,
            balance,
            init_from: opts.init_from.as_ref().map(|p| p.display().to_string()),
            foot_contact: opts.foot_contact,
            foot_contact_below: opts.foot_contact_below,
            foot_velocity: opts.foot_velocity,
        };
        (varmap, model, opt, state)
    };
    if opts.resume {
        // A resumed run follows what the data serves now: tasks it gained (style embeddings
        // added with --style-encoder) join the schedule, tasks it lost leave it.
        let regained: Vec<Task> = state.curriculum.excluded.iter().copied().filter(|t| available.contains(t)).collect();
        for t in &regained {
            state.curriculum.excluded.remove(t);
        }
        state.curriculum.exclude(&excluded);
        state.excluded_tasks = excluded.clone();
        // The batch size may change between invocations; the state records the latest.
        state.batch = opts.batch;
    }
    std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;

    // Logs: keep the rows up to the checkpoint's step (a crash may have left later ones).
    let mut loss_rows = read_loss_rows(&dir.join(LOSSES_CSV), state.step);
    let mut val_rows = read_val_rows(&dir.join(VALIDATION_CSV), state.step);
    if !opts.resume {
        loss_rows.clear();
        val_rows.clear();
    }
    let mut loss_file = write_loss_csv(&dir.join(LOSSES_CSV), &loss_rows)?;
    let mut val_file = write_val_csv(&dir.join(VALIDATION_CSV), &val_rows)?;

    let validation = {
        let mut v = match &val_batcher {
            Some(vb) => build_validation(vb, opts.val_items, &device)?,
            None => Vec::new(),
        };
        let have: Vec<Task> = v.iter().map(|i| i.task).collect();
        let missing: Vec<ValItem> = build_validation(&batcher, opts.val_items, &device)?
            .into_iter()
            .filter(|i| !have.contains(&i.task))
            .collect();
        v.extend(missing);
        v
    };

    let save_now = |opt: &AdamW, state: &TrainState, loss_rows: &[LossRow], val_rows: &[ValRow]| -> Result<()> {
        let style = opts.style_encoder.as_ref().map(|(w, c)| (w.as_path(), c.as_path()));
        checkpoint::save(
            dir,
            &SaveParts {
                config,
                varmap: &varmap,
                optimizer: opt,
                stats: &set.stats,
                joint_stats: &set.joint_stats,
                texts,
                state,
                style_encoder: style,
            },
        )?;
        plot::plot_losses(&dir.join(LOSSES_PNG), loss_rows, val_rows)
    };
    if !opts.resume {
        save_now(&opt, &state, &loss_rows, &val_rows)?;
    }

    let start = Instant::now();
    let start_step = state.step;
    let start_samples = state.samples_seen;
    let elapsed_before = state.elapsed_s;
    let mut last_ckpt = Instant::now();
    let budget_s = opts.max_minutes.map(|m| m * 60.0);
    let bar = progress_bar(opts);
    for (what, w) in [("foot contact weight", state.foot_contact), ("foot velocity weight", state.foot_velocity)] {
        if !(w.is_finite() && w >= 0.0) {
            return Err(TrainError::invalid(what, format!("{w} (0 or more)")));
        }
    }
    let foot = if state.foot_contact > 0.0 || state.foot_velocity > 0.0 {
        Some(FootContactLoss::new(
            &set.stats,
            state.foot_contact,
            state.foot_contact_below,
            state.foot_velocity,
            motion::FPS as f64,
            &device,
        )?)
    } else {
        None
    };
    let (mut foot_sum, mut vel_sum, mut foot_n) = (0f64, 0f64, 0u64);
    let mut foot_file = match &foot {
        Some(_) => {
            let path = dir.join(FOOT_CSV);
            let new = !path.exists();
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .map_err(|e| TrainError::io(&path, e))?;
            if new {
                writeln!(f, "step,foot_speed_sq,foot_velocity_err_sq").map_err(|e| TrainError::io(&path, e))?;
            }
            Some(f)
        }
        None => None,
    };
    let mut sums: HashMap<Task, (f64, usize)> = HashMap::new();
    let stopped_by;
    loop {
        let done_steps = state.step - start_step;
        if stop.load(Ordering::SeqCst) {
            stopped_by = StopReason::Interrupted;
            break;
        }
        if opts.max_steps.is_some_and(|n| done_steps >= n) {
            stopped_by = StopReason::Steps;
            break;
        }
        if budget_s.is_some_and(|b| start.elapsed().as_secs_f64() >= b) {
            stopped_by = StopReason::Minutes;
            break;
        }
        // One generator per step: resuming at step k draws exactly what step k would have drawn.
        let mut rng = ChaCha8Rng::seed_from_u64(state.seed);
        rng.set_stream(state.step);
        let task = state.curriculum.draw(state.samples_seen, &mut rng);
        let batch = batcher.batch(task, opts.batch, &mut rng)?;
        let (loss, foot_v) = match &foot {
            Some(f) => {
                let (flow, x0_hat, sigma) = flow_loss_and_estimate(&model, &batch, &mut rng, state.loss_weight)?;
                let flow_v = flow.to_scalar::<f32>()? as f64;
                let mut loss = flow;
                let mut foot_v = (0f64, 0f64);
                if f.weight > 0.0 {
                    let speed_sq = f.speed_sq(&x0_hat, &batch.x0, &batch.target_mask, &sigma)?;
                    foot_v.0 = speed_sq.to_scalar::<f32>()? as f64;
                    loss = (loss + (speed_sq * f.weight)?)?;
                }
                if f.velocity_weight > 0.0 {
                    let err_sq = f.velocity_err_sq(&x0_hat, &batch.x0, &batch.target_mask)?;
                    foot_v.1 = err_sq.to_scalar::<f32>()? as f64;
                    loss = (loss + (err_sq * f.velocity_weight)?)?;
                }
                (loss, Some((flow_v, foot_v)))
            }
            None => (flow_loss_weighted(&model, &batch, &mut rng, state.loss_weight)?, None),
        };
        let grads = loss.backward()?;
        opt.step(&grads)?;
        let mut loss_v = loss.to_scalar::<f32>()? as f64;
        if let Some((flow_v, (v, e))) = foot_v {
            // losses.csv keeps the flow loss, comparable across runs; the foot terms go to their own log.
            loss_v = flow_v;
            foot_sum += v;
            vel_sum += e;
            foot_n += 1;
            if let Some(f) = foot_file.as_mut() {
                writeln!(f, "{},{v:.6},{e:.6}", state.step + 1).map_err(|e| TrainError::io(dir.join(FOOT_CSV), e))?;
            }
        }
        if !loss_v.is_finite() {
            return Err(TrainError::invalid(
                "loss",
                format!("non-finite training loss {loss_v} at step {} (task {task})", state.step + 1),
            ));
        }
        let before = state.samples_seen;
        state.step += 1;
        state.samples_seen += batch.x0.dim(0)? as u64;
        state.elapsed_s = elapsed_before + start.elapsed().as_secs_f64();
        let e = sums.entry(task).or_insert((0.0, 0));
        e.0 += loss_v;
        e.1 += 1;
        let row = LossRow {
            step: state.step,
            samples: state.samples_seen,
            elapsed_s: state.elapsed_s,
            phase: phase_key(&state.curriculum, before),
            task,
            loss: loss_v,
        };
        loss_file.write_all(loss_line(&row).as_bytes()).map_err(|e| TrainError::io(dir.join(LOSSES_CSV), e))?;
        loss_rows.push(row);

        if state.curriculum.config.eval_due(before, state.samples_seen) {
            let tasks = state.curriculum.tasks_to_validate(state.samples_seen);
            let mut metrics = Vec::new();
            for item in validation.iter().filter(|i| tasks.contains(&i.task)) {
                let m = flow_loss_with_weighted(&model, &item.batch, &item.sigma, &item.eps, state.loss_weight)?
                    .to_scalar::<f32>()? as f64;
                state.curriculum.replay.record(item.task, m);
                metrics.push((item.task, m));
            }
            let weights = state.curriculum.replay.weights(&metrics.iter().map(|(t, _)| *t).collect::<Vec<_>>());
            for ((task, m), w) in metrics.into_iter().zip(weights) {
                let r = ValRow { step: state.step, samples: state.samples_seen, task, metric: m, weight: w };
                val_file.write_all(val_line(&r).as_bytes()).map_err(|e| TrainError::io(dir.join(VALIDATION_CSV), e))?;
                val_rows.push(r);
            }
        }

        let elapsed = start.elapsed().as_secs_f64();
        let steps_now = state.step - start_step;
        let sps = (state.samples_seen - start_samples) as f64 / elapsed.max(1e-9);
        let msg = format!(
            "step {} | {:.2} steps/s | {:.1} samples/s | {} | {} loss {:.4}{}",
            state.step,
            steps_now as f64 / elapsed.max(1e-9),
            sps,
            phase_label(&state.curriculum, state.samples_seen),
            task,
            loss_v,
            if foot_n > 0 {
                // Only the terms this run uses (rms, mean of this invocation).
                let rms = |sum: f64| (sum / foot_n as f64).sqrt();
                let mut m = String::new();
                if state.foot_contact > 0.0 {
                    m += &format!(" | planted feet {:.3} m/s", rms(foot_sum));
                }
                if state.foot_velocity > 0.0 {
                    m += &format!(" | foot velocity error {:.3} m/s", rms(vel_sum));
                }
                m + " (rms, mean of this invocation)"
            } else {
                String::new()
            }
        );
        match &bar {
            Some(b) => {
                b.set_message(msg);
                match (opts.max_steps, budget_s) {
                    (Some(_), _) => b.set_position(steps_now),
                    (None, Some(_)) => b.set_position(elapsed as u64),
                    _ => {}
                }
            }
            None => {
                if opts.log_every > 0 && state.step % opts.log_every == 0 {
                    let eta = match (opts.max_steps, budget_s) {
                        (Some(n), _) => (n.saturating_sub(steps_now)) as f64 * elapsed / steps_now.max(1) as f64,
                        (None, Some(b)) => (b - elapsed).max(0.0),
                        _ => 0.0,
                    };
                    eprintln!("{msg} | eta {:.0} s", eta);
                }
            }
        }
        if last_ckpt.elapsed().as_secs_f64() >= opts.checkpoint_minutes * 60.0 {
            save_now(&opt, &state, &loss_rows, &val_rows)?;
            last_ckpt = Instant::now();
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    state.elapsed_s = elapsed_before + start.elapsed().as_secs_f64();
    save_now(&opt, &state, &loss_rows, &val_rows)?;
    let seconds = start.elapsed().as_secs_f64();
    Ok(TrainSummary {
        start_step,
        end_step: state.step,
        samples_seen: state.samples_seen,
        seconds,
        samples_per_s: (state.samples_seen - start_samples) as f64 / seconds.max(1e-9),
        stopped_by,
        checkpoint: dir.clone(),
        mean_loss: sums.into_iter().map(|(t, (s, n))| (t, s / n as f64)).collect(),
    })
}

fn progress_bar(opts: &TrainOptions) -> Option<indicatif::ProgressBar> {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    if !opts.progress || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        return None;
    }
    let (len, unit) = match (opts.max_steps, opts.max_minutes) {
        (Some(n), _) => (n, "steps"),
        (None, Some(m)) => ((m * 60.0).ceil() as u64, "s"),
        _ => return None,
    };
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    let style = ProgressStyle::with_template(&format!(
        "[{{elapsed_precise}}] {{bar:30}} {{pos}}/{{len}} {unit} (eta {{eta}}) {{msg}}"
    ))
    .expect("valid template");
    bar.set_style(style);
    Some(bar)
}
