//! Training checkpoints: one directory holding everything needed to resume training or to
//! generate.
//!
//! | file | content |
//! | --- | --- |
//! | `config.json`, `model.safetensors` | the MFT ([`mft::checkpoint`]) |
//! | `optimizer.safetensors` | AdamW moments `m.NAME`, `v.NAME` and `step` |
//! | `stats.safetensors` | `mean` (263), `std` (263), `joint_mean` (22, 3), `joint_std` (22, 3) |
//! | `instructions.safetensors` | one 384-d instruction vector per task, keyed by the task's CLI name |
//! | `style_encoder.safetensors`, `style_encoder.json` | the style encoder, when the run used one |
//! | `train_state.json` | [`TrainState`]: format tag, step, samples, curriculum, data manifest hash |
//!
//! `train_state.json` is written last, so a directory whose state file parses is complete.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use data::curriculum::Curriculum;
use data::task::Task;
use mft::MftConfig;
use motion::features::{JointStats, Stats, FEATURE_DIM};
use motion::NUM_JOINTS;

use crate::optim::{AdamW, AdamWParams};
use crate::texts::TextTable;
use crate::{Result, TrainError};

/// Value of [`TrainState::format`].
pub use generation::bundle::TRAIN_FORMAT as FORMAT;
pub use generation::bundle::{INSTRUCTIONS_FILE, STATE_FILE, STATS_FILE};
pub use generation::bundle::{STYLE_ENCODER_CONFIG as STYLE_CONFIG_FILE, STYLE_ENCODER_FILE as STYLE_WEIGHTS_FILE};
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";

/// Everything about a run that is not a tensor.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainState {
    pub format: String,
    /// Optimiser steps taken.
    pub step: u64,
    /// Training samples seen (the curriculum's clock).
    pub samples_seen: u64,
    /// Training wall time over all sessions, seconds.
    pub elapsed_s: f64,
    /// Named config the run started from, if any.
    pub config_name: Option<String>,
    pub batch: usize,
    pub seed: u64,
    pub adamw: AdamWParams,
    pub curriculum: Curriculum,
    /// Hash of the prepared data's manifest the run trains on.
    pub manifest_hash: String,
    /// Tasks the data could not serve (excluded from the schedule).
    pub excluded_tasks: Vec<Task>,
    /// Per-item weighting of the flow loss (absent in older states: uniform).
    #[serde(default)]
    pub loss_weight: mft::LossWeight,
    /// Label balance α of the training draw ([`crate::batch::BalancedPool`]; absent in older
    /// states: 1, every clip equally likely).
    #[serde(default = "uniform_draw")]
    pub balance: f64,
    /// The run's initial weights came from this model directory (a fine-tune), if any.
    #[serde(default)]
    pub init_from: Option<String>,
    /// Weight of the foot-contact loss next to the flow loss (absent in older states: 0).
    #[serde(default)]
    pub foot_contact: f64,
    /// The foot-contact loss counts only items below this flow time (absent: every item).
    #[serde(default)]
    pub foot_contact_below: Option<f64>,
    /// Weight of the foot-velocity loss next to the flow loss (absent in older states: 0).
    #[serde(default)]
    pub foot_velocity: f64,
}

fn uniform_draw() -> f64 {
    1.0
}

fn write_safetensors(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    let tmp = path.with_extension("safetensors.tmp");
    candle_core::safetensors::save(tensors, &tmp)?;
    std::fs::rename(&tmp, path).map_err(|e| TrainError::io(path, e))
}

fn read_safetensors(path: &Path, device: &Device) -> Result<HashMap<String, Tensor>> {
    if !path.exists() {
        return Err(TrainError::checkpoint(path, "file is missing"));
    }
    candle_core::safetensors::load(path, device).map_err(|e| TrainError::checkpoint(path, e.to_string()))
}

/// Tensors of the normalisation statistics.
pub fn stats_tensors(stats: &Stats, joints: &JointStats, device: &Device) -> Result<HashMap<String, Tensor>> {
    let flat = |a: &[[f32; 3]; NUM_JOINTS]| a.iter().flatten().copied().collect::<Vec<f32>>();
    Ok(HashMap::from([
        ("mean".to_string(), Tensor::from_vec(stats.mean.clone(), FEATURE_DIM, device)?),
        ("std".to_string(), Tensor::from_vec(stats.std.clone(), FEATURE_DIM, device)?),
        ("joint_mean".to_string(), Tensor::from_vec(flat(&joints.mean), (NUM_JOINTS, 3), device)?),
        ("joint_std".to_string(), Tensor::from_vec(flat(&joints.std), (NUM_JOINTS, 3), device)?),
    ]))
}

/// Reads `stats.safetensors` of a checkpoint.
pub fn load_stats(dir: &Path) -> Result<(Stats, JointStats)> {
    Ok(generation::bundle::load_stats(dir)?)
}

/// The instruction vector of every task, from the text table.
pub fn instruction_tensors(texts: &dyn TextTable, device: &Device) -> Result<HashMap<String, Tensor>> {
    let mut out = HashMap::new();
    for t in Task::ALL {
        let v = texts.sentence(t.instruction()).ok_or_else(|| TrainError::MissingText(t.instruction().to_string()))?;
        out.insert(t.cli_name().to_string(), Tensor::from_vec(v.to_vec(), v.len(), device)?);
    }
    Ok(out)
}

/// Reads `instructions.safetensors`: task → 384-d vector.
pub fn load_instructions(dir: &Path) -> Result<HashMap<Task, Vec<f32>>> {
    Ok(generation::bundle::load_instructions(dir)?)
}

/// What [`save`] writes.
pub struct SaveParts<'a> {
    pub config: &'a MftConfig,
    pub varmap: &'a VarMap,
    pub optimizer: &'a AdamW,
    pub stats: &'a Stats,
    pub joint_stats: &'a JointStats,
    pub texts: &'a dyn TextTable,
    pub state: &'a TrainState,
    /// Style encoder files to copy into the checkpoint (weights, config).
    pub style_encoder: Option<(&'a Path, &'a Path)>,
}

/// Writes a complete checkpoint into `dir` (created if needed); the state file goes last.
pub fn save(dir: &Path, parts: &SaveParts) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    let cpu = Device::Cpu;
    mft::checkpoint::save(dir, parts.config, parts.varmap)?;
    let opt: HashMap<String, Tensor> = parts.optimizer.state_tensors()?.into_iter().collect();
    write_safetensors(&dir.join(OPTIMIZER_FILE), &opt)?;
    write_safetensors(&dir.join(STATS_FILE), &stats_tensors(parts.stats, parts.joint_stats, &cpu)?)?;
    write_safetensors(&dir.join(INSTRUCTIONS_FILE), &instruction_tensors(parts.texts, &cpu)?)?;
    if let Some((w, c)) = parts.style_encoder {
        for (from, name) in [(w, STYLE_WEIGHTS_FILE), (c, STYLE_CONFIG_FILE)] {
            let to = dir.join(name);
            if from != to {
                std::fs::copy(from, &to).map_err(|e| TrainError::io(from, e))?;
            }
        }
    }
    let json = serde_json::to_string_pretty(parts.state).expect("state serialises");
    let path = dir.join(STATE_FILE);
    let tmp = dir.join(format!("{STATE_FILE}.tmp"));
    std::fs::write(&tmp, json).map_err(|e| TrainError::io(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| TrainError::io(&path, e))
}

/// Reads and checks `train_state.json`: a directory without it, or with another format, is not
/// a training checkpoint of this project.
pub fn read_state(dir: &Path) -> Result<TrainState> {
    let path = dir.join(STATE_FILE);
    if !dir.is_dir() {
        return Err(TrainError::checkpoint(dir, "not a directory"));
    }
    let s = std::fs::read_to_string(&path).map_err(|_| {
        TrainError::checkpoint(dir, format!("no {STATE_FILE}: not a checkpoint written by `motionlab train`"))
    })?;
    let v: serde_json::Value =
        serde_json::from_str(&s).map_err(|e| TrainError::checkpoint(&path, format!("not JSON: {e}")))?;
    let format = v.get("format").and_then(|f| f.as_str()).unwrap_or("<none>");
    if format != FORMAT {
        return Err(TrainError::checkpoint(
            &path,
            format!("format {format:?}, expected {FORMAT:?} (a checkpoint of another format)"),
        ));
    }
    serde_json::from_value(v).map_err(|e| TrainError::checkpoint(&path, format!("malformed state: {e}")))
}

/// Restores the optimiser state of a checkpoint.
pub fn load_optimizer(dir: &Path, opt: &mut AdamW) -> Result<()> {
    let path = dir.join(OPTIMIZER_FILE);
    let t = read_safetensors(&path, &Device::Cpu)?;
    opt.load_state(t).map_err(|e| TrainError::checkpoint(&path, e.to_string()))
}

/// Paths of a checkpoint's style encoder, if it has one.
pub fn style_encoder_files(dir: &Path) -> Option<(PathBuf, PathBuf)> {
    generation::bundle::style_encoder_files(dir)
}

/// Loads the weights of a model directory (a training checkpoint, or a web model directory with
/// its f16 weights widened) into `varmap`, the initial weights of a fine-tune. The directory's
/// config must equal `config`, and its normalisation statistics must equal `stats` (the data the
/// fine-tune trains on), else the weights would read features on another scale.
pub fn init_weights(varmap: &VarMap, config: &MftConfig, dir: &Path, stats: &Stats) -> Result<()> {
    let (found, wpath) = generation::bundle::weights_of(dir)?;
    // A checkpoint may start a model that adds zero-started condition paths (mft-s → mft-s-cond);
    // those keep their zeros, so the fine-tune starts from exactly the checkpoint's function.
    let keep = if found != *config && found.extends_to(config) {
        config.zero_started_parameters().into_iter().filter(|p| !found.zero_started_parameters().contains(p)).collect()
    } else {
        mft::checkpoint::check_config(&found, config)?;
        Vec::new()
    };
    let bytes = std::fs::read(&wpath).map_err(|e| TrainError::io(&wpath, e))?;
    let tensors = mft::checkpoint::parse_weights_widened(&bytes, &Device::Cpu)?;
    mft::checkpoint::load_into_varmap_keeping(varmap, tensors, &keep)?;
    let (theirs, _) = load_stats(dir)?;
    let worst = stats
        .mean
        .iter()
        .zip(&theirs.mean)
        .chain(stats.std.iter().zip(&theirs.std))
        .map(|(a, b)| (a - b).abs() / b.abs().max(1e-3))
        .fold(0f32, f32::max);
    if worst > 1e-3 {
        return Err(TrainError::checkpoint(
            dir.join(STATS_FILE),
            format!("its statistics differ from the training data's (worst relative difference {worst:.2e}): the model was trained on other data"),
        ));
    }
    Ok(())
}
