//! The model bundle: everything a generation needs besides the request, and its two encodings.
//!
//! | file | training checkpoint (`motionlab train`) | web model directory (`motionlab export-web`) |
//! | --- | --- | --- |
//! | MFT config | `config.json` | `manifest.json`'s `config` |
//! | MFT weights | `model.safetensors` (f32) | [`WEB_WEIGHTS`] (int8 matrices, widened to f32 on load) |
//! | statistics | [`STATS_FILE`]: `mean`, `std` (263), `joint_mean`, `joint_std` (22 × 3) | the same file |
//! | instruction vectors | [`INSTRUCTIONS_FILE`]: one 384-d vector per task, keyed by its CLI name | the same file |
//! | style encoder (optional) | [`STYLE_ENCODER_FILE`], [`STYLE_ENCODER_CONFIG`] | the same files |
//! | run state | [`STATE_FILE`] (tasks the run excluded, step) | — |
//! | integrity | — | [`MANIFEST_FILE`]: size and sha256 of every file |
//!
//! Both load into one [`Model`]. The page passes the files' bytes ([`Model::from_web_files`]);
//! natively [`Model::load`] reads either directory.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use data::task::Task;
use mft::{Mft, MftConfig};
use motion::features::{FeatureRow, JointStats, Stats, FEATURE_DIM};
use motion::NUM_JOINTS;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::{GenerationError, Result};

/// Value of [`Manifest::format`].
pub const WEB_FORMAT: &str = "motionlab-web/1";
/// The manifest of a web model directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// The compact MFT weights of a web model directory (`mft::checkpoint::compact_weights`: int8
/// matrices, widened on load).
pub const WEB_WEIGHTS: &str = "mft.quant.safetensors";
/// The f16 weights file of web model directories exported before the compact one; still read.
pub const LEGACY_WEB_WEIGHTS: &str = "mft.f16.safetensors";
/// Normalisation statistics (both encodings).
pub const STATS_FILE: &str = "stats.safetensors";
/// Instruction vectors (both encodings).
pub const INSTRUCTIONS_FILE: &str = "instructions.safetensors";
/// The style encoder's weights, with its input statistics `stats.{mean,std}`.
pub const STYLE_ENCODER_FILE: &str = "style_encoder.safetensors";
/// The style encoder's config ([`mft::StyleEncoderConfig`] as JSON).
pub const STYLE_ENCODER_CONFIG: &str = "style_encoder.json";
/// Per-style-label centroids: one unit vector per label name.
pub const STYLE_CENTROIDS_FILE: &str = "style_centroids.safetensors";
/// The page's text encoder files of a web model directory.
pub const MINILM_WEIGHTS: &str = "minilm/model.quant.safetensors";
pub const MINILM_TOKENIZER: &str = "minilm/tokenizer.json";
pub const MINILM_CONFIG: &str = "minilm/config.json";
/// The run state of a training checkpoint (written last, so a directory whose state parses is
/// complete).
pub const STATE_FILE: &str = "train_state.json";
/// Value of the run state's `format`.
pub const TRAIN_FORMAT: &str = "motionlab-train/1";
/// Width of the text token states and instruction vectors (MiniLM).
pub const TEXT_DIM: usize = text::HIDDEN;

/// One file of the web model directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ManifestFile {
    /// Path relative to the directory (`/`-separated).
    pub name: String,
    pub bytes: u64,
    pub sha256: String,
}

/// `manifest.json` of a web model directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    /// Directory name (`web/models/<name>`).
    pub name: String,
    pub config: MftConfig,
    /// Whether the weights were trained (false: a randomly initialised model for testing).
    pub trained: bool,
    /// Where the weights came from (checkpoint directory or `random:<config>:<seed>`).
    pub origin: String,
    pub files: Vec<ManifestFile>,
    /// What the model follows of text, as measured (`motionlab notes`); the page shows it next to
    /// the text box. Absent in a directory nobody measured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub text_following: Option<TextFollowing>,
}

/// The contents a model's text generations are recognised as, in a user's words: from
/// `motionlab eval`'s per-content text following (the evaluator's content classifier).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TextFollowing {
    /// Contents recognised in most generations ("walking forward").
    pub well: Vec<String>,
    /// Contents rarely recognised: the model mostly makes something else of them.
    pub poorly: Vec<String>,
    /// How it was measured: the command, the samples, the thresholds.
    pub measured: String,
}

/// At most this many contents per list, and this many characters per entry (a manifest is read
/// by the page from the network).
const MAX_FOLLOWING_ENTRIES: usize = 64;
const MAX_FOLLOWING_CHARS: usize = 400;

impl TextFollowing {
    fn check(&self) -> Result<()> {
        let too_long = |v: &str| v.chars().count() > MAX_FOLLOWING_CHARS;
        if self.well.len() > MAX_FOLLOWING_ENTRIES
            || self.poorly.len() > MAX_FOLLOWING_ENTRIES
            || self.well.iter().chain(&self.poorly).any(|v| too_long(v))
            || too_long(&self.measured)
        {
            return Err(GenerationError::Manifest(format!(
                "text_following: at most {MAX_FOLLOWING_ENTRIES} entries per list and {MAX_FOLLOWING_CHARS} characters per entry"
            )));
        }
        Ok(())
    }
}

impl Manifest {
    /// Parses and checks a manifest: format, config, file entries, and the model's three files
    /// listed.
    pub fn from_json(bytes: &[u8]) -> Result<Manifest> {
        let m: Manifest = serde_json::from_slice(bytes).map_err(|e| GenerationError::Manifest(e.to_string()))?;
        if m.format != WEB_FORMAT {
            return Err(GenerationError::Manifest(format!("format {:?}, expected {WEB_FORMAT:?}", m.format)));
        }
        m.config.validate().map_err(|e| GenerationError::Manifest(e.to_string()))?;
        for f in &m.files {
            if f.name.contains("..") || f.name.starts_with('/') || f.sha256.len() != 64 {
                return Err(GenerationError::Manifest(format!("bad file entry {:?}", f.name)));
            }
        }
        m.require(&[STATS_FILE, INSTRUCTIONS_FILE])?;
        m.require(&[m.weights_file()])?;
        if let Some(t) = &m.text_following {
            t.check()?;
        }
        Ok(m)
    }

    /// The MFT weights file the directory lists: [`WEB_WEIGHTS`], or [`LEGACY_WEB_WEIGHTS`] in a
    /// directory exported before it.
    pub fn weights_file(&self) -> &'static str {
        if self.file(WEB_WEIGHTS).is_none() && self.file(LEGACY_WEB_WEIGHTS).is_some() {
            LEGACY_WEB_WEIGHTS
        } else {
            WEB_WEIGHTS
        }
    }

    /// Checks that every file of `names` is listed.
    pub fn require(&self, names: &[&str]) -> Result<()> {
        match names.iter().find(|n| self.file(n).is_none()) {
            Some(n) => Err(GenerationError::Manifest(format!("file {n} is not listed"))),
            None => Ok(()),
        }
    }

    /// Checks that the page's text encoder files are listed.
    pub fn require_text_encoder(&self) -> Result<()> {
        self.require(&[MINILM_WEIGHTS, MINILM_TOKENIZER, MINILM_CONFIG])
    }

    pub fn file(&self, name: &str) -> Option<&ManifestFile> {
        self.files.iter().find(|f| f.name == name)
    }

    /// Whether the directory has a style encoder (the style tasks need one).
    pub fn has_style_encoder(&self) -> bool {
        self.file(STYLE_ENCODER_FILE).is_some() && self.file(STYLE_ENCODER_CONFIG).is_some()
    }

    /// Total bytes of all listed files.
    pub fn total_bytes(&self) -> u64 {
        self.files.iter().map(|f| f.bytes).sum()
    }

    /// Checks `bytes` against the size and sha256 listed for `name`.
    pub fn verify(&self, name: &str, bytes: &[u8]) -> Result<()> {
        let f = self.file(name).ok_or_else(|| GenerationError::Manifest(format!("file {name} is not listed")))?;
        if bytes.len() as u64 != f.bytes {
            return Err(GenerationError::file(
                name,
                format!("{} bytes, the manifest says {} (damaged or replaced file)", bytes.len(), f.bytes),
            ));
        }
        let got = sha256_hex(bytes);
        if got != f.sha256 {
            return Err(GenerationError::file(
                name,
                format!("sha256 {got}, the manifest says {} (damaged or replaced file)", f.sha256),
            ));
        }
        Ok(())
    }
}

/// Lower-case hex sha256.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

fn take_vec(t: &mut HashMap<String, Tensor>, file: &str, name: &str, n: usize) -> Result<Vec<f32>> {
    let v = t.remove(name).ok_or_else(|| GenerationError::file(file, format!("tensor `{name}` is missing")))?;
    let v = v.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    if v.len() != n {
        return Err(GenerationError::file(file, format!("`{name}` has {} values, expected {n}", v.len())));
    }
    Ok(v)
}

fn load_buffer(bytes: &[u8], file: &str) -> Result<HashMap<String, Tensor>> {
    candle_core::safetensors::load_buffer(bytes, &Device::Cpu).map_err(|e| GenerationError::file(file, e.to_string()))
}

/// Reads [`STATS_FILE`]: `mean`, `std` (263) and `joint_mean`, `joint_std` (22 × 3).
pub fn parse_stats(bytes: &[u8]) -> Result<(Stats, JointStats)> {
    let mut t = load_buffer(bytes, STATS_FILE)?;
    let mean = take_vec(&mut t, STATS_FILE, "mean", FEATURE_DIM)?;
    let std = take_vec(&mut t, STATS_FILE, "std", FEATURE_DIM)?;
    if let Some(i) = std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(GenerationError::file(STATS_FILE, format!("std[{i}] = {} is not positive", std[i])));
    }
    let joints =
        |v: Vec<f32>| -> [[f32; 3]; NUM_JOINTS] { std::array::from_fn(|j| [v[3 * j], v[3 * j + 1], v[3 * j + 2]]) };
    let jm = joints(take_vec(&mut t, STATS_FILE, "joint_mean", NUM_JOINTS * 3)?);
    let js = joints(take_vec(&mut t, STATS_FILE, "joint_std", NUM_JOINTS * 3)?);
    Ok((Stats { mean, std }, JointStats { mean: jm, std: js }))
}

/// Reads [`INSTRUCTIONS_FILE`]: one 384-d vector per task (keyed by the task's CLI name).
pub fn parse_instructions(bytes: &[u8]) -> Result<HashMap<Task, Vec<f32>>> {
    let mut t = load_buffer(bytes, INSTRUCTIONS_FILE)?;
    let mut out = HashMap::new();
    for task in Task::ALL {
        out.insert(task, take_vec(&mut t, INSTRUCTIONS_FILE, task.cli_name(), TEXT_DIM)?);
    }
    Ok(out)
}

/// Builds the style encoder from its config JSON and weights (f16 or f32, strictly checked).
pub fn parse_style_encoder(config_json: &[u8], weights: &[u8]) -> Result<mft::StyleEncoder> {
    let bad = |e: String| GenerationError::file(STYLE_ENCODER_CONFIG, e);
    let s = std::str::from_utf8(config_json).map_err(|e| bad(e.to_string()))?;
    let cfg = mft::StyleEncoderConfig::from_json(s).map_err(|e| bad(e.to_string()))?;
    mft::StyleEncoder::from_safetensors(&cfg, weights, &Device::Cpu)
        .map_err(|e| GenerationError::file(STYLE_ENCODER_FILE, e.to_string()))
}

/// Reads [`STYLE_CENTROIDS_FILE`]: (label name, vector of `dim` values), sorted by name.
pub fn parse_style_centroids(bytes: &[u8], dim: usize) -> Result<Vec<(String, Vec<f32>)>> {
    let mut t = load_buffer(bytes, STYLE_CENTROIDS_FILE)?;
    let mut names: Vec<String> = t.keys().cloned().collect();
    names.sort();
    let mut out = Vec::with_capacity(names.len());
    for n in names {
        let v = take_vec(&mut t, STYLE_CENTROIDS_FILE, &n, dim)?;
        out.push((n, v));
    }
    Ok(out)
}

/// The unit style embedding of a clip given as raw (denormalised) feature rows; the encoder
/// normalises with its own statistics. It is the `style` input of the style tasks.
pub fn style_embedding(enc: &mft::StyleEncoder, rows: &[FeatureRow]) -> Result<Vec<f32>> {
    if enc.config().feature_dim != FEATURE_DIM {
        return Err(GenerationError::input(
            "style encoder",
            format!("takes {} features per frame, clips have {FEATURE_DIM}", enc.config().feature_dim),
        ));
    }
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    Ok(enc.embed_rows(&flat)?)
}

/// A loaded model bundle: the MFT (f32 on the candle CPU device), statistics, instruction
/// vectors, and what the run knew about itself.
pub struct Model {
    pub config: MftConfig,
    pub model: Mft,
    pub stats: Stats,
    pub joint_stats: JointStats,
    pub instructions: HashMap<Task, Vec<f32>>,
    /// The bundle's style encoder, when it has one and it was loaded.
    pub style_encoder: Option<mft::StyleEncoder>,
    /// Tasks the run could not train (no data for them); empty for a web model.
    pub excluded_tasks: Vec<Task>,
    device: Device,
}

impl Model {
    /// A model from loaded parts (on the candle CPU device), without style encoder or excluded
    /// tasks.
    pub fn new(
        config: MftConfig,
        model: Mft,
        stats: Stats,
        joint_stats: JointStats,
        instructions: HashMap<Task, Vec<f32>>,
    ) -> Model {
        Model {
            config,
            model,
            stats,
            joint_stats,
            instructions,
            style_encoder: None,
            excluded_tasks: Vec::new(),
            device: Device::Cpu,
        }
    }

    /// A model from its parts: MFT weights (f32, or f16/bf16/compact widened to f32), and the contents
    /// of [`STATS_FILE`] and [`INSTRUCTIONS_FILE`].
    pub fn from_parts(config: &MftConfig, weights: &[u8], stats: &[u8], instructions: &[u8]) -> Result<Model> {
        let model = mft::checkpoint::inference_model_widened(config, weights, &Device::Cpu)?;
        let (stats, joint_stats) = parse_stats(stats)?;
        let instructions = parse_instructions(instructions)?;
        Ok(Model::new(config.clone(), model, stats, joint_stats, instructions))
    }

    /// The web model from the contents of its three model files, each checked against `manifest`.
    pub fn from_web_files(manifest: &Manifest, mft: &[u8], stats: &[u8], instructions: &[u8]) -> Result<Model> {
        manifest.verify(manifest.weights_file(), mft)?;
        manifest.verify(STATS_FILE, stats)?;
        manifest.verify(INSTRUCTIONS_FILE, instructions)?;
        Model::from_parts(&manifest.config, mft, stats, instructions)
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The instruction vector of a task as (1, 384).
    pub fn instruction(&self, task: Task) -> Result<Tensor> {
        let v = self.instructions.get(&task).ok_or_else(|| {
            GenerationError::input("instruction", format!("the model has no instruction vector for task {task}"))
        })?;
        Ok(Tensor::from_vec(v.clone(), (1, TEXT_DIM), &self.device)?)
    }

    /// Raw feature rows → normalised values, row-major.
    pub fn normalise(&self, rows: &[FeatureRow]) -> Vec<f32> {
        let mut rows = rows.to_vec();
        self.stats.normalize(&mut rows);
        rows.into_iter().flatten().collect()
    }

    /// Normalised values, row-major → raw feature rows.
    pub fn denormalise(&self, v: &[f32]) -> Vec<FeatureRow> {
        let mut rows: Vec<FeatureRow> = v.chunks_exact(FEATURE_DIM).map(|r| std::array::from_fn(|i| r[i])).collect();
        self.stats.denormalize(&mut rows);
        rows
    }

    /// The style embedding of a motion (raw feature rows) with the bundle's style encoder.
    pub fn style_embedding(&self, rows: &[FeatureRow]) -> Result<Vec<f32>> {
        let enc = self.style_encoder.as_ref().ok_or_else(|| {
            GenerationError::input(
                "style",
                "this model has no style encoder (style_encoder.safetensors): the style tasks need a run trained with `motionlab train --style-encoder DIR`",
            )
        })?;
        style_embedding(enc, rows)
    }
}

#[cfg(not(target_arch = "wasm32"))]
pub use native::*;

/// Reading bundles from directories.
#[cfg(not(target_arch = "wasm32"))]
mod native {
    use std::path::{Path, PathBuf};

    use super::*;

    fn read(path: &Path) -> Result<Vec<u8>> {
        std::fs::read(path).map_err(|e| GenerationError::Io { path: path.display().to_string(), source: e })
    }

    fn bad(path: &Path, reason: impl Into<String>) -> GenerationError {
        GenerationError::file(path.display().to_string(), reason)
    }

    /// What generation reads of a training checkpoint's run state ([`STATE_FILE`]).
    #[derive(Clone, Debug, PartialEq, Deserialize)]
    pub struct RunState {
        pub format: String,
        /// Optimiser steps taken.
        pub step: u64,
        /// Tasks the data could not serve (excluded from the schedule).
        pub excluded_tasks: Vec<Task>,
    }

    /// Reads and checks a checkpoint's [`STATE_FILE`]: a directory without it, or with another
    /// format, is not a training checkpoint of this project.
    pub fn read_run_state(dir: &Path) -> Result<RunState> {
        if !dir.is_dir() {
            return Err(bad(dir, "not a directory"));
        }
        let path = dir.join(STATE_FILE);
        let s = std::fs::read_to_string(&path)
            .map_err(|_| bad(dir, format!("no {STATE_FILE}: not a checkpoint written by `motionlab train`")))?;
        let v: serde_json::Value = serde_json::from_str(&s).map_err(|e| bad(&path, format!("not JSON: {e}")))?;
        let format = v.get("format").and_then(|f| f.as_str()).unwrap_or("<none>");
        if format != TRAIN_FORMAT {
            return Err(bad(
                &path,
                format!("format {format:?}, expected {TRAIN_FORMAT:?} (a checkpoint of another format)"),
            ));
        }
        serde_json::from_value(v).map_err(|e| bad(&path, format!("malformed state: {e}")))
    }

    /// Reads a bundle's [`STATS_FILE`].
    pub fn load_stats(dir: &Path) -> Result<(Stats, JointStats)> {
        let path = dir.join(STATS_FILE);
        parse_stats(&read(&path)?).map_err(|e| bad(&path, e.to_string()))
    }

    /// Reads a bundle's [`INSTRUCTIONS_FILE`].
    pub fn load_instructions(dir: &Path) -> Result<HashMap<Task, Vec<f32>>> {
        let path = dir.join(INSTRUCTIONS_FILE);
        parse_instructions(&read(&path)?).map_err(|e| bad(&path, e.to_string()))
    }

    /// Paths of a bundle's style encoder (weights, config), if it has one.
    pub fn style_encoder_files(dir: &Path) -> Option<(PathBuf, PathBuf)> {
        let w = dir.join(STYLE_ENCODER_FILE);
        let c = dir.join(STYLE_ENCODER_CONFIG);
        (w.exists() && c.exists()).then_some((w, c))
    }

    /// Loads a style encoder from its weights and config files.
    pub fn load_style_encoder_files(weights: &Path, config: &Path) -> Result<mft::StyleEncoder> {
        let c = read(config)?;
        let w = read(weights)?;
        parse_style_encoder(&c, &w).map_err(|e| match e {
            GenerationError::File { file, reason } if file == STYLE_ENCODER_FILE => bad(weights, reason),
            GenerationError::File { reason, .. } => bad(config, reason),
            e => e,
        })
    }

    /// Reads a web model directory's manifest.
    pub fn read_manifest(dir: &Path) -> Result<Manifest> {
        let path = dir.join(MANIFEST_FILE);
        Manifest::from_json(&read(&path)?).map_err(|e| bad(&path, e.to_string()))
    }

    /// The MFT config and weights file of a model directory, either encoding (what a fine-tune
    /// starts from).
    pub fn weights_of(dir: &Path) -> Result<(MftConfig, PathBuf)> {
        let ckpt = dir.join(mft::checkpoint::WEIGHTS_FILE);
        if ckpt.is_file() {
            Ok((mft::checkpoint::read_config(dir)?, ckpt))
        } else if dir.join(MANIFEST_FILE).is_file() {
            let m = read_manifest(dir)?;
            Ok((m.config.clone(), dir.join(m.weights_file())))
        } else {
            Err(bad(dir, "neither a training checkpoint (model.safetensors) nor a web model (manifest.json)"))
        }
    }

    impl Model {
        /// Loads a checkpoint written by the trainer, or a web model directory written by
        /// `motionlab export-web` (every file checked against the manifest's sha256); anything
        /// else is refused with the reason. The style encoder is loaded when the directory has one.
        pub fn load(dir: &Path) -> Result<Model> {
            let web = !dir.join(STATE_FILE).exists() && dir.join(MANIFEST_FILE).exists();
            let mut m = if web { Self::load_web(dir)? } else { Self::load_checkpoint(dir)? };
            if let Some((w, c)) = style_encoder_files(dir) {
                m.style_encoder = Some(load_style_encoder_files(&w, &c)?);
            }
            Ok(m)
        }

        fn load_checkpoint(dir: &Path) -> Result<Model> {
            let state = read_run_state(dir)?;
            let config = mft::checkpoint::read_config(dir)?;
            let weights = read(&dir.join(mft::checkpoint::WEIGHTS_FILE))?;
            let stats = read(&dir.join(STATS_FILE))?;
            let instructions = read(&dir.join(INSTRUCTIONS_FILE))?;
            let mut m = Model::from_parts(&config, &weights, &stats, &instructions)?;
            m.excluded_tasks = state.excluded_tasks;
            Ok(m)
        }

        fn load_web(dir: &Path) -> Result<Model> {
            let manifest = read_manifest(dir)?;
            let f = |n: &str| read(&dir.join(n));
            Model::from_web_files(&manifest, &f(manifest.weights_file())?, &f(STATS_FILE)?, &f(INSTRUCTIONS_FILE)?)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped default's manifest, with `text_following` replaced by `t` (`None`: removed).
    fn default_manifest_with(t: Option<serde_json::Value>) -> Vec<u8> {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../web/models/default");
        let mut v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join(MANIFEST_FILE)).unwrap()).unwrap();
        match t {
            Some(t) => v["text_following"] = t,
            None => {
                v.as_object_mut().unwrap().remove("text_following");
            }
        }
        serde_json::to_vec(&v).unwrap()
    }

    #[test]
    fn text_following_is_optional_and_bounded() {
        assert!(Manifest::from_json(&default_manifest_with(None)).unwrap().text_following.is_none());
        let ok = serde_json::json!({ "well": ["walking forward"], "poorly": ["kicking"], "measured": "eval" });
        let m = Manifest::from_json(&default_manifest_with(Some(ok))).unwrap();
        assert_eq!(m.text_following.unwrap().poorly, ["kicking"]);
        let long = serde_json::json!({ "well": ["x".repeat(MAX_FOLLOWING_CHARS + 1)], "poorly": [], "measured": "" });
        let e = Manifest::from_json(&default_manifest_with(Some(long))).unwrap_err().to_string();
        assert!(e.contains("text_following"), "{e}");
        let many = serde_json::json!({ "well": vec!["a"; MAX_FOLLOWING_ENTRIES + 1], "poorly": [], "measured": "" });
        assert!(Manifest::from_json(&default_manifest_with(Some(many))).is_err());
        let wrong = serde_json::json!({ "well": "walking", "poorly": [], "measured": "" });
        assert!(Manifest::from_json(&default_manifest_with(Some(wrong))).is_err());
    }
}
