//! The studio's model: the web model directory's manifest, loading its shards, and a stepwise
//! Euler sampler (one step per call, so a page can show progress and cancel between steps).
//!
//! Everything here is plain Rust on the candle CPU device: it runs natively in tests and in
//! wasm32 in the page.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use data::masks::{self, HINT_DIM};
use data::task::{CfgRule, Task};
use mft::sampler::{cfg_editing, cfg_generation, initial_noise, Guidance};
use mft::{Mft, MftConfig, MftInput};
use motion::constraints::JointTarget;
use motion::features::{self, ExtractMode, FeatureRow, JointStats, Stats, FEATURE_DIM};
use motion::{JointMotion, Pose, NUM_JOINTS};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The GPU backend (a child module because it reads a generation's passes and conditions).
#[path = "gpu_backend.rs"]
pub mod gpu_backend;

/// Value of [`Manifest::format`].
pub const FORMAT: &str = "motionlab-web/1";
/// Shortest and longest target (frames at 20 fps): 2 to 9.8 s.
pub const MIN_FRAMES: usize = 40;
pub const MAX_FRAMES: usize = 196;
/// Width of the text token states and instruction vectors (MiniLM).
pub const TEXT_DIM: usize = 384;

/// File roles in a web model directory.
pub const MFT_FILE: &str = "mft.f16.safetensors";
pub const STATS_FILE: &str = "stats.safetensors";
pub const INSTRUCTIONS_FILE: &str = "instructions.safetensors";
pub const MINILM_WEIGHTS: &str = "minilm/model.f16.safetensors";
pub const MINILM_TOKENIZER: &str = "minilm/tokenizer.json";
pub const MINILM_CONFIG: &str = "minilm/config.json";

/// Errors of the studio engine.
#[derive(Debug, thiserror::Error)]
pub enum StudioError {
    #[error("manifest.json: {0}")]
    Manifest(String),
    #[error("{file}: {reason}")]
    File { file: String, reason: String },
    #[error("{what}: {message}")]
    Input { what: &'static str, message: String },
    #[error("model: {0}")]
    Model(#[from] mft::MftError),
    #[error("tensor: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("motion: {0}")]
    Motion(#[from] motion::MotionError),
    #[error("hint: {0}")]
    Mask(#[from] masks::MaskError),
    #[error("share link: {0}")]
    Share(#[from] crate::share::ShareError),
    #[error("cancelled after step {step} of {steps}")]
    Cancelled { step: usize, steps: usize },
    /// A style task on a model whose directory has no style encoder.
    /// A path for a joint the studio does not offer (see [`PATH_JOINTS`]).
    #[error("path joint {name:?} is not offered; choose one of {}", PATH_JOINTS.join(", "))]
    UnknownJoint { name: String },
    /// A path's frame window that is empty or reaches past the target.
    #[error("path window: frames {start}..{end} are not a non-empty window inside the target's {frames} frames")]
    PathWindow { start: usize, end: usize, frames: usize },
    /// In-betweening from a library clip whose poses were not given.
    #[error("keyframe clip {name:?}: its poses are not loaded (load the clip before generating)")]
    NoKeyframeClip { name: String },
    #[error("model {model:?} has no style encoder ({STYLE_ENCODER_FILE} is not in its directory): the style tasks need a model exported from a run trained with `motionlab train --style-encoder DIR`")]
    NoStyleEncoder { model: String },
}

pub type Result<T> = std::result::Result<T, StudioError>;

/// Joints a sketched path may control (names of `motion::skeleton::JOINT_NAMES`): pelvis, head,
/// wrists and feet.
pub const PATH_JOINTS: [&str; 6] = ["pelvis", "head", "left_wrist", "right_wrist", "left_foot", "right_foot"];

/// The joint index of a path joint's name (empty: the pelvis).
pub fn path_joint_index(name: &str) -> Result<usize> {
    let name = if name.is_empty() { "pelvis" } else { name };
    if !PATH_JOINTS.contains(&name) {
        return Err(StudioError::UnknownJoint { name: name.to_string() });
    }
    motion::skeleton::JOINT_NAMES.iter().position(|n| *n == name).ok_or_else(|| StudioError::UnknownJoint { name: name.to_string() })
}

/// Longest library clip accepted for keyframes (poses at 20 fps, 60 s).
pub const MAX_KEYFRAME_CLIP: usize = 1200;

fn bad(what: &'static str, message: impl Into<String>) -> StudioError {
    StudioError::Input { what, message: message.into() }
}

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
}

impl Manifest {
    /// Parses and checks a manifest (format, config, file list).
    pub fn from_json(bytes: &[u8]) -> Result<Manifest> {
        let m: Manifest = serde_json::from_slice(bytes).map_err(|e| StudioError::Manifest(e.to_string()))?;
        if m.format != FORMAT {
            return Err(StudioError::Manifest(format!("format {:?}, this studio reads {FORMAT:?}", m.format)));
        }
        m.config.validate().map_err(|e| StudioError::Manifest(e.to_string()))?;
        for need in [MFT_FILE, STATS_FILE, INSTRUCTIONS_FILE, MINILM_WEIGHTS, MINILM_TOKENIZER, MINILM_CONFIG] {
            if m.file(need).is_none() {
                return Err(StudioError::Manifest(format!("file {need} is not listed")));
            }
        }
        for f in &m.files {
            if f.name.contains("..") || f.name.starts_with('/') || f.sha256.len() != 64 {
                return Err(StudioError::Manifest(format!("bad file entry {:?}", f.name)));
            }
        }
        Ok(m)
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
        let f = self.file(name).ok_or_else(|| StudioError::Manifest(format!("file {name} is not listed")))?;
        if bytes.len() as u64 != f.bytes {
            return Err(StudioError::File { file: name.into(), reason: format!("{} bytes, the manifest says {}", bytes.len(), f.bytes) });
        }
        let got = sha256_hex(bytes);
        if got != f.sha256 {
            return Err(StudioError::File { file: name.into(), reason: format!("sha256 {got}, the manifest says {}", f.sha256) });
        }
        Ok(())
    }
}

/// Lower-case hex sha256.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Converts every tensor of a safetensors buffer to `dtype` and serialises it again.
pub fn convert_safetensors(bytes: &[u8], dtype: DType) -> Result<Vec<u8>> {
    let t = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)?;
    let mut out: Vec<(String, Tensor)> = Vec::with_capacity(t.len());
    for (k, v) in t {
        out.push((k, v.to_dtype(dtype)?));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    safetensors::tensor::serialize(out, None).map_err(|e| StudioError::File { file: "safetensors".into(), reason: e.to_string() })
}

fn take_vec(t: &mut HashMap<String, Tensor>, file: &str, name: &str, n: usize) -> Result<Vec<f32>> {
    let v = t.remove(name).ok_or_else(|| StudioError::File { file: file.into(), reason: format!("tensor `{name}` is missing") })?;
    let v = v.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    if v.len() != n {
        return Err(StudioError::File { file: file.into(), reason: format!("`{name}` has {} values, expected {n}", v.len()) });
    }
    Ok(v)
}

/// Reads `stats.safetensors`: `mean`, `std` (263) and `joint_mean`, `joint_std` (22 × 3).
pub fn parse_stats(bytes: &[u8]) -> Result<(Stats, JointStats)> {
    let mut t = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)?;
    let mean = take_vec(&mut t, STATS_FILE, "mean", FEATURE_DIM)?;
    let std = take_vec(&mut t, STATS_FILE, "std", FEATURE_DIM)?;
    if let Some(i) = std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(StudioError::File { file: STATS_FILE.into(), reason: format!("std[{i}] = {} is not positive", std[i]) });
    }
    let joints = |v: Vec<f32>| -> [[f32; 3]; NUM_JOINTS] { std::array::from_fn(|j| [v[3 * j], v[3 * j + 1], v[3 * j + 2]]) };
    let jm = joints(take_vec(&mut t, STATS_FILE, "joint_mean", NUM_JOINTS * 3)?);
    let js = joints(take_vec(&mut t, STATS_FILE, "joint_std", NUM_JOINTS * 3)?);
    Ok((Stats { mean, std }, JointStats { mean: jm, std: js }))
}

/// Reads `instructions.safetensors`: one 384-d vector per task (keyed by the task's CLI name).
pub fn parse_instructions(bytes: &[u8]) -> Result<HashMap<Task, Vec<f32>>> {
    let mut t = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)?;
    let mut out = HashMap::new();
    for task in Task::ALL {
        out.insert(task, take_vec(&mut t, INSTRUCTIONS_FILE, task.cli_name(), TEXT_DIM)?);
    }
    Ok(out)
}

/// A loaded web model: the MFT (f32 on the CPU), statistics and instruction vectors.
pub struct WebModel {
    pub config: MftConfig,
    pub model: Mft,
    pub stats: Stats,
    pub joint_stats: JointStats,
    pub instructions: HashMap<Task, Vec<f32>>,
    device: Device,
}

impl WebModel {
    /// Builds the model from the contents of the three model files (checked against `manifest`).
    pub fn from_files(manifest: &Manifest, mft_f16: &[u8], stats: &[u8], instructions: &[u8]) -> Result<WebModel> {
        manifest.verify(MFT_FILE, mft_f16)?;
        manifest.verify(STATS_FILE, stats)?;
        manifest.verify(INSTRUCTIONS_FILE, instructions)?;
        let device = Device::Cpu;
        let f32_bytes = convert_safetensors(mft_f16, DType::F32)?;
        let model = mft::checkpoint::inference_model(&manifest.config, &f32_bytes, &device)?;
        let (stats, joint_stats) = parse_stats(stats)?;
        let instructions = parse_instructions(instructions)?;
        Ok(WebModel { config: manifest.config.clone(), model, stats, joint_stats, instructions, device })
    }

    fn instruction(&self, task: Task) -> Result<Tensor> {
        let v = &self.instructions[&task];
        Ok(Tensor::from_vec(v.clone(), (1, TEXT_DIM), &self.device)?)
    }

    fn denormalise(&self, v: &[f32]) -> Vec<FeatureRow> {
        v.chunks_exact(FEATURE_DIM).map(|r| std::array::from_fn(|i| r[i] * self.stats.std[i] + self.stats.mean[i])).collect()
    }

    fn normalise(&self, rows: &[FeatureRow]) -> Vec<f32> {
        rows.iter().flat_map(|r| (0..FEATURE_DIM).map(move |i| (r[i] - self.stats.mean[i]) / self.stats.std[i])).collect()
    }
}

/// What the user asked for.
///
/// The edits that keep the current motion's timing (`masked`, `trajectory-edit`,
/// `text-trajectory-edit`, `style-transfer`) generate as many frames as the current motion has
/// feature frames (its poses less one); `frames` is not used by them.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Recipe {
    /// Task CLI name (`text`, `unconditional`, `text-edit`, `inbetween`, `masked`, `trajectory`,
    /// `trajectory-edit`, `style-transfer`, …).
    pub task: String,
    #[serde(default)]
    pub text: String,
    pub frames: usize,
    pub steps: usize,
    /// Guidance scales: `[]` for the task's default (paper Table 12), `[λ_C]` or `[λ_S, λ_C]`.
    #[serde(default)]
    pub guidance: Vec<f64>,
    pub seed: u64,
    /// Keyframes (in-betweening): frames of the current motion whose poses are pinned.
    #[serde(default)]
    pub keyframes: Vec<usize>,
    /// Frames `[start, end)` of the current motion to regenerate (masked reconstruction).
    #[serde(default)]
    pub range: Option<(usize, usize)>,
    /// Trajectory: (frame, x, z) points on the floor, metres, of the joint `path_joint`; the
    /// height of each point is a placeholder (the dataset's mean height of that joint, or the
    /// current motion's for path edits), not a constraint.
    #[serde(default)]
    pub path: Vec<(usize, f32, f32)>,
    /// The joint the path controls: one of [`PATH_JOINTS`]; empty for the pelvis (recipes
    /// written before other joints were offered).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub path_joint: String,
    /// Frames `[start, end)` of the target the path applies to (its points lie inside); `None`:
    /// the whole target.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_window: Option<(usize, usize)>,
    /// In-betweening: the name of the library clip whose poses are pinned (its poses come as
    /// [`Inputs::source`] and are moved into the model's canonical frame); empty: the current
    /// motion's poses, as they are.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub keyframe_clip: String,
    /// Let the path and keyframes only condition the model, instead of also projecting every
    /// Euler step's estimate onto them (which meets them exactly; see `motion::constraints`).
    #[serde(default)]
    pub no_hint_projection: bool,
    /// Leave foot sliding as the model made it, instead of holding planted feet still
    /// (`motion::footlock`; legs with a pinned knee, ankle or toe near the contact excepted).
    #[serde(default)]
    pub no_foot_lock: bool,
    /// Style tasks: the style label (a name of the model's `style_centroids`), or empty when the
    /// style comes from a clip (`style_clip`).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub style: String,
    /// Style tasks: the file name of the clip whose style embedding is used (when `style` is
    /// empty). The clip itself is not part of the recipe, so a link cannot carry it.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub style_clip: String,
}

/// The inputs of one generation besides the recipe.
#[derive(Default)]
pub struct Inputs {
    /// Text token states (L × 384, row-major) and L.
    pub text_tokens: Option<(Vec<f32>, usize)>,
    /// The current motion (joint positions), for edits, keyframes and range regeneration; for
    /// in-betweening from a library clip (`Recipe::keyframe_clip`), that clip's poses (20 fps,
    /// as imported).
    pub source: Option<Vec<Pose>>,
    /// Style embedding (style_dim values, unit length) for the style tasks; see
    /// [`StyleLibrary::resolve`].
    pub style: Option<Vec<f32>>,
}

struct Pass {
    instruction: Tensor,
    with_source: bool,
    with_conditions: bool,
}

/// A generation in progress: call [`Generation::step`] until it returns true, then
/// [`Generation::finish`].
pub struct Generation {
    passes: Vec<Pass>,
    guidance: Guidance,
    x: Tensor,
    target_mask: Tensor,
    source: Option<(Tensor, Tensor)>,
    text: Option<(Tensor, Tensor)>,
    hint: Option<(Tensor, Tensor)>,
    /// Style embedding (1, style_dim) and its mask (1).
    style: Option<(Tensor, Tensor)>,
    /// Hint projection targets (empty: none).
    targets: Vec<JointTarget>,
    /// Foot locking of the result: the hinted points whose legs it must not move; `None`: off.
    foot_lock: Option<Vec<JointTarget>>,
    /// Path edits of a joint other than the pelvis: (target index, x, z) as drawn in the current
    /// motion's frame. Their canonical positions depend on the estimate's pelvis on that frame
    /// (the root track is scaled when placed back, the body is not), so they are resolved
    /// against each estimate before it is projected.
    drawn: Vec<(usize, f32, f32)>,
    /// Path edits: where the current motion's canonical frame lies in the page's frame (the
    /// result is placed there, so it meets the path as drawn over the current motion).
    frame: Option<TrackFrame>,
    steps: usize,
    done: usize,
}

fn task_by_name(name: &str) -> Result<Task> {
    Task::ALL.into_iter().find(|t| t.cli_name() == name).ok_or_else(|| bad("task", format!("unknown task {name:?}")))
}

impl Generation {
    /// Checks the recipe against the task and prepares the sampler state (seeded noise).
    pub fn new(m: &WebModel, recipe: &Recipe, inputs: &Inputs) -> Result<Generation> {
        let task = task_by_name(&recipe.task)?;
        if task == Task::Reconstruction {
            return Err(bad("task", "reconstruction only reproduces its source; it is not offered by the studio"));
        }
        if recipe.steps == 0 || recipe.steps > 1000 {
            return Err(bad("steps", format!("{} Euler steps; 1 to 1000 allowed", recipe.steps)));
        }
        let dev = &m.device;
        let st = task.streams();
        let source_poses = inputs.source.as_deref();
        let path_edit = matches!(task, Task::TrajectoryEdit | Task::TextTrajectoryEdit);
        // Path edits: the current motion's frame and its canonical positions (what the model sees).
        let mut track: Option<TrackFrame> = None;
        let mut canonical_source: Vec<Pose> = Vec::new();
        // Source features (edits, masked reconstruction).
        let mut frames = recipe.frames;
        let source = if st.source {
            let poses = source_poses.ok_or_else(|| bad("source", format!("task {} needs a current motion", task.cli_name())))?;
            if poses.len() < 5 || poses.len() > MAX_FRAMES + 1 {
                return Err(bad("source", format!("the current motion has {} frames; 5 to {} allowed", poses.len(), MAX_FRAMES + 1)));
            }
            let (rows, canonical) = features::process(poses, ExtractMode::Hml3d)?;
            if path_edit {
                track = Some(TrackFrame::between(poses, &canonical));
                canonical_source = canonical;
            }
            let ts = rows.len();
            let mut data = m.normalise(&rows);
            let mut mask = vec![1f32; ts];
            if task == Task::MaskedReconstruction {
                let (a, b) = recipe.range.ok_or_else(|| bad("range", "regenerating needs a frame range"))?;
                if a >= b || b > ts {
                    return Err(bad("range", format!("frames {a}..{b} are not inside the motion's {ts} frames")));
                }
                for f in a..b {
                    mask[f] = 0.0;
                    data[f * FEATURE_DIM..(f + 1) * FEATURE_DIM].fill(0.0);
                }
            }
            // Edits that keep the current motion's timing generate its length.
            if matches!(task, Task::MaskedReconstruction | Task::TrajectoryEdit | Task::TextTrajectoryEdit | Task::StyleTransfer) {
                frames = ts;
            }
            Some((Tensor::from_vec(data, (1, ts, FEATURE_DIM), dev)?, Tensor::from_vec(mask, (1, ts), dev)?))
        } else {
            None
        };
        if !(MIN_FRAMES..=MAX_FRAMES).contains(&frames) {
            return Err(bad("frames", format!("{frames} frames; {MIN_FRAMES} to {MAX_FRAMES} (2 to 9.8 s at 20 fps)")));
        }
        let text = if st.text {
            let (tok, l) = inputs.text_tokens.as_ref().ok_or_else(|| bad("text", "this task needs a text"))?;
            if *l == 0 || *l > m.config.max_text_tokens || tok.len() != l * TEXT_DIM {
                return Err(bad("text", format!("{} token values for {l} tokens", tok.len())));
            }
            Some((Tensor::from_vec(tok.clone(), (1, *l, TEXT_DIM), dev)?, Tensor::ones((1, *l), DType::F32, dev)?))
        } else {
            None
        };
        let mut targets = Vec::new();
        let mut drawn = Vec::new();
        let hint = if st.hint {
            let mut mask = vec![[false; NUM_JOINTS]; frames];
            let mut poses: Vec<Pose> = vec![[[0f32; 3]; NUM_JOINTS]; frames];
            if matches!(task, Task::Inbetween | Task::TextInbetween) {
                // A library clip is moved into the canonical frame (retargeted, at the origin,
                // facing +Z), where the model's own motions live.
                let clip_canonical;
                let src: &[Pose] = if recipe.keyframe_clip.is_empty() {
                    source_poses.ok_or_else(|| bad("keyframes", "in-betweening pins poses of the current motion; there is none"))?
                } else {
                    let clip = source_poses.ok_or_else(|| StudioError::NoKeyframeClip { name: recipe.keyframe_clip.clone() })?;
                    if clip.len() < 2 || clip.len() > MAX_KEYFRAME_CLIP {
                        return Err(bad("keyframe clip", format!("{:?} has {} frames; 2 to {MAX_KEYFRAME_CLIP} allowed", recipe.keyframe_clip, clip.len())));
                    }
                    clip_canonical = features::process(clip, ExtractMode::Hml3d)?.1;
                    &clip_canonical
                };
                if recipe.keyframes.is_empty() {
                    return Err(bad("keyframes", "pin at least one frame"));
                }
                for &k in &recipe.keyframes {
                    if k >= frames || k >= src.len() {
                        return Err(bad("keyframes", format!("keyframe {k} is outside the target ({frames} frames) or the current motion ({} frames)", src.len())));
                    }
                    mask[k] = [true; NUM_JOINTS];
                    poses[k] = src[k];
                    targets.extend((0..NUM_JOINTS).map(|j| JointTarget::at(k, j, src[k][j])));
                }
            } else {
                let j = path_joint_index(&recipe.path_joint)?;
                if recipe.path.len() < 2 {
                    return Err(bad("path", format!("draw a {} path of at least two points", motion::skeleton::JOINT_NAMES[j])));
                }
                let (w0, w1) = recipe.path_window.unwrap_or((0, frames));
                if w0 >= w1 || w1 > frames {
                    return Err(StudioError::PathWindow { start: w0, end: w1, frames });
                }
                // A path edit keeps the current motion's height of the joint as the placeholder.
                let height = |f: usize| canonical_source.get(f).map(|p| p[j][1]).unwrap_or(m.joint_stats.mean[j][1]);
                for &(f, x, z) in &recipe.path {
                    if f >= frames || !x.is_finite() || !z.is_finite() || x.abs() > 100.0 || z.abs() > 100.0 {
                        return Err(bad("path", format!("point ({f}, {x}, {z}) is outside the clip ({frames} frames) or the 100 m floor")));
                    }
                    if !(w0..w1).contains(&f) {
                        return Err(bad("path", format!("point ({f}, {x}, {z}) is outside the path window {w0}..{w1}")));
                    }
                    // Drawn over the current motion: into its canonical frame (a joint other
                    // than the pelvis relative to the current motion's pelvis on that frame).
                    let (px, pz) = (x, z);
                    let (x, z) = match (&track, j) {
                        (Some(t), 0) => t.to_canonical(x, z),
                        (Some(t), _) => {
                            drawn.push((targets.len(), px, pz));
                            t.joint_to_canonical(x, z, canonical_source.get(f).map(|p| (p[0][0], p[0][2])).unwrap_or((0.0, 0.0)))
                        }
                        (None, _) => (x, z),
                    };
                    mask[f][j] = true;
                    poses[f][j] = [x, height(f), z];
                    // A floor path: the height is the hint's placeholder, not a constraint.
                    targets.push(JointTarget { frame: f, joint: j, position: poses[f][j], height: false });
                }
            }
            let (rows, valid) = masks::build_hint(&poses, &mask, &m.joint_stats.mean, &m.joint_stats.std)?;
            let data: Vec<f32> = rows.iter().flatten().copied().collect();
            let v: Vec<f32> = valid.iter().map(|&b| b as u8 as f32).collect();
            Some((Tensor::from_vec(data, (1, frames, HINT_DIM), dev)?, Tensor::from_vec(v, (1, frames), dev)?))
        } else {
            None
        };
        let style = if st.style {
            let e = inputs.style.as_ref().ok_or_else(|| bad("style", format!("task {} needs a style: choose a style label or drop a BVH as the style clip", task.cli_name())))?;
            if e.len() != m.config.style_dim || e.iter().any(|v| !v.is_finite()) {
                return Err(bad("style", format!("the style embedding has {} values, the model takes {} finite ones", e.len(), m.config.style_dim)));
            }
            Some((Tensor::from_vec(e.clone(), (1, e.len()), dev)?, Tensor::ones(1, DType::F32, dev)?))
        } else {
            None
        };
        let g = &recipe.guidance;
        let guidance = match task.default_cfg() {
            CfgRule::None => Guidance::None,
            CfgRule::Generation { condition } => Guidance::Generation { lambda_c: g.first().copied().unwrap_or(condition as f64) },
            CfgRule::Editing { source, condition } => match g.as_slice() {
                [] => Guidance::Editing { lambda_s: source as f64, lambda_c: condition as f64 },
                [s] => Guidance::Editing { lambda_s: *s, lambda_c: *s },
                [s, c, ..] => Guidance::Editing { lambda_s: *s, lambda_c: *c },
            },
        };
        if g.iter().any(|v| !v.is_finite() || v.abs() > 100.0) {
            return Err(bad("guidance", "scales must be finite, at most 100"));
        }
        let instr = m.instruction(task)?;
        let passes = match guidance {
            Guidance::None => vec![Pass { instruction: instr, with_source: true, with_conditions: true }],
            Guidance::Generation { .. } => vec![
                Pass { instruction: m.instruction(Task::Unconditional)?, with_source: false, with_conditions: false },
                Pass { instruction: instr, with_source: true, with_conditions: true },
            ],
            Guidance::Editing { .. } => vec![
                Pass { instruction: m.instruction(Task::Unconditional)?, with_source: false, with_conditions: false },
                Pass { instruction: m.instruction(Task::Reconstruction)?, with_source: true, with_conditions: false },
                Pass { instruction: instr, with_source: true, with_conditions: true },
            ],
        };
        let x = initial_noise(recipe.seed, 1, frames, FEATURE_DIM, dev)?;
        Ok(Generation {
            passes,
            guidance,
            x,
            target_mask: Tensor::ones((1, frames), DType::F32, dev)?,
            source,
            text,
            hint,
            style,
            foot_lock: if recipe.no_foot_lock { None } else { Some(targets.clone()) },
            targets: if recipe.no_hint_projection { Vec::new() } else { targets },
            drawn: if recipe.no_hint_projection { Vec::new() } else { drawn },
            frame: track,
            steps: recipe.steps,
            done: 0,
        })
    }

    /// Euler steps done and in all.
    pub fn progress(&self) -> (usize, usize) {
        (self.done, self.steps)
    }

    /// One Euler step `x ← x − (1/N)·v̂(x, σ)`; returns true when the last step is done.
    pub fn step(&mut self, m: &WebModel) -> Result<bool> {
        if self.done >= self.steps {
            return Ok(true);
        }
        let dt = 1.0 / self.steps as f64;
        let sigma = 1.0 - self.done as f64 * dt;
        let dev = self.x.device().clone();
        let mut v = Vec::with_capacity(self.passes.len());
        for p in &self.passes {
            let input = MftInput {
                target: self.x.clone(),
                target_mask: self.target_mask.clone(),
                sigma: Tensor::full(sigma as f32, 1, &dev)?,
                instruction: p.instruction.clone(),
                source: if p.with_source { self.source.clone() } else { None },
                text: if p.with_conditions { self.text.clone() } else { None },
                hint: if p.with_conditions { self.hint.clone() } else { None },
                style: if p.with_conditions { self.style.clone() } else { None },
            };
            v.push(m.model.forward(&input)?);
        }
        let mut v = match self.guidance {
            Guidance::None => v[0].clone(),
            Guidance::Generation { lambda_c } => cfg_generation(&v[0], &v[1], lambda_c)?,
            Guidance::Editing { lambda_s, lambda_c } => cfg_editing(&v[0], &v[1], &v[2], lambda_s, lambda_c)?,
        };
        if !self.targets.is_empty() {
            // Hint projection: follow the denoised estimate moved onto the targets.
            let x0 = (&self.x - (&v * sigma)?)?;
            let x0 = self.project(m, &x0)?;
            v = ((&self.x - x0)? / sigma)?;
        }
        self.x = (&self.x - (v * dt)?)?;
        self.done += 1;
        Ok(self.done == self.steps)
    }

    /// A normalised estimate (1, frames, 263) moved onto the hint projection targets.
    fn project(&self, m: &WebModel, x: &Tensor) -> Result<Tensor> {
        let mut rows = m.denormalise(&x.flatten_all()?.to_vec1::<f32>()?);
        self.project_rows(&mut rows)?;
        Ok(Tensor::from_vec(m.normalise(&rows), x.dims(), x.device())?)
    }

    /// Moves denormalised rows onto the targets; drawn targets of a path edit are first put
    /// where [`TrackFrame::place`] takes them to the drawn point, given the rows' pelvis track
    /// (which projecting a joint other than the pelvis leaves as it is).
    fn project_rows(&self, rows: &mut [FeatureRow]) -> Result<()> {
        let mut targets = std::borrow::Cow::Borrowed(&self.targets);
        if let (Some(t), false) = (&self.frame, self.drawn.is_empty()) {
            let roots: Vec<(f32, f32)> = features::recover_joints(rows).iter().map(|p| (p[0][0], p[0][2])).collect();
            let ts = targets.to_mut();
            for &(i, x, z) in &self.drawn {
                let root = roots.get(ts[i].frame).copied().unwrap_or((0.0, 0.0));
                let (cx, cz) = t.joint_to_canonical(x, z, root);
                ts[i].position[0] = cx;
                ts[i].position[2] = cz;
            }
        }
        motion::constraints::project_onto_targets(rows, &targets).map_err(|e| bad("hint", e.to_string()))?;
        Ok(())
    }

    /// The raw sample at σ = 0 (1, frames, 263), normalised.
    pub fn sample(&self) -> &Tensor {
        &self.x
    }

    /// Denormalises and recovers joint positions (frames poses at 20 fps).
    pub fn finish(&self, m: &WebModel) -> Result<JointMotion> {
        if self.done < self.steps {
            return Err(StudioError::Cancelled { step: self.done, steps: self.steps });
        }
        let v = self.x.squeeze(0)?.flatten_all()?.to_vec1::<f32>()?;
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(bad("sample", format!("non-finite value at entry {i}")));
        }
        let mut rows = m.denormalise(&v);
        // The stepwise sampler already landed on the targets; a whole-loop (GPU) sample has not
        // been projected during its steps, so it is projected once here.
        self.project_rows(&mut rows)?;
        if let Some(keep) = &self.foot_lock {
            motion::footlock::lock_feet(&mut rows, keep, &motion::footlock::FootLock::default()).map_err(|e| bad("foot lock", e.to_string()))?;
        }
        let mut poses = features::recover_joints(&rows);
        if let Some(t) = &self.frame {
            poses.iter_mut().for_each(|p| t.place(p));
        }
        Ok(JointMotion::new(motion::FPS, poses))
    }
}

/// Where a motion's canonical frame (features: first pelvis above the origin, facing +Z, root
/// track scaled to the reference skeleton) lies on the floor of the motion's own frame: a yaw,
/// a root-track scale and the first pelvis position. Maps drawn path points into the canonical
/// frame and generated poses back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackFrame {
    /// First pelvis (x, z) in the motion's frame.
    origin: (f32, f32),
    /// Yaw as a unit complex number `cos + i·sin` acting on `x + i·z` (motion → canonical).
    rot: (f32, f32),
    /// Root-track scale (motion → canonical).
    scale: f32,
}

impl TrackFrame {
    /// The frame of `poses` given their canonical positions (`features::process`).
    pub fn between(poses: &[Pose], canonical: &[Pose]) -> TrackFrame {
        let dir = |p: &Pose| features::facing_direction(p).map(|d| (d[0], d[2]));
        let rot = match (poses.first().and_then(dir), canonical.first().and_then(dir)) {
            // rot = f_canonical / f_motion (both unit).
            (Some((a, b)), Some((c, d))) => (c * a + d * b, d * a - c * b),
            _ => (1.0, 0.0),
        };
        let origin = poses.first().map(|p| (p[0][0], p[0][2])).unwrap_or((0.0, 0.0));
        let mut t = TrackFrame { origin, rot, scale: 1.0 };
        // Least-squares root-track scale of the rotated track onto the canonical one.
        let (mut uu, mut ug) = (0f64, 0f64);
        for (p, g) in poses.iter().zip(canonical) {
            let (ux, uz) = t.to_canonical(p[0][0], p[0][2]);
            uu += (ux * ux + uz * uz) as f64;
            ug += (ux * g[0][0] + uz * g[0][2]) as f64;
        }
        if uu > 1e-2 && ug > 0.0 {
            t.scale = ((ug / uu) as f32).clamp(0.5, 2.0);
        }
        t
    }

    /// A floor point of the motion's frame in the canonical frame.
    pub fn to_canonical(&self, x: f32, z: f32) -> (f32, f32) {
        let (dx, dz) = (x - self.origin.0, z - self.origin.1);
        let (c, s) = self.rot;
        (self.scale * (c * dx - s * dz), self.scale * (s * dx + c * dz))
    }

    /// A floor point of a joint other than the pelvis in the canonical frame, such that
    /// [`Self::place`] puts it back where it was drawn when the pelvis of that frame is at
    /// `root` (canonical x, z): the root track is scaled, the body is not. Exact for a scale of
    /// one; otherwise off by the pelvis's move times `1 − 1/scale`, so a generation resolves it
    /// against each estimate's pelvis.
    pub fn joint_to_canonical(&self, x: f32, z: f32, root: (f32, f32)) -> (f32, f32) {
        let (cx, cz) = self.to_canonical(x, z);
        let k = 1.0 - 1.0 / self.scale;
        (cx / self.scale + root.0 * k, cz / self.scale + root.1 * k)
    }

    /// A canonical floor point in the motion's frame.
    pub fn from_canonical(&self, x: f32, z: f32) -> (f32, f32) {
        let (x, z) = (x / self.scale, z / self.scale);
        let (c, s) = self.rot;
        (self.origin.0 + c * x + s * z, self.origin.1 - s * x + c * z)
    }

    /// Moves a canonical pose into the motion's frame: the pelvis by [`Self::from_canonical`],
    /// the other joints rigidly with it (rotated, not scaled); heights are kept.
    pub fn place(&self, p: &mut Pose) {
        let root = p[0];
        let (rx, rz) = self.from_canonical(root[0], root[2]);
        let (c, s) = self.rot;
        for v in p.iter_mut() {
            let (dx, dz) = (v[0] - root[0], v[2] - root[2]);
            v[0] = rx + c * dx + s * dz;
            v[2] = rz - s * dx + c * dz;
        }
    }
}

/// Web model file of the style encoder: f16 weights with its input statistics `stats.{mean,std}`.
pub const STYLE_ENCODER_FILE: &str = "style_encoder.safetensors";
/// Web model file of the style encoder's config ([`mft::StyleEncoderConfig`] as JSON).
pub const STYLE_ENCODER_CONFIG: &str = "style_encoder.json";
/// Web model file of the per-style-label centroids: one unit 256-d vector per label name.
pub const STYLE_CENTROIDS_FILE: &str = "style_centroids.safetensors";

/// Loads the style encoder of a web model directory (f16 or f32 weights, strictly checked).
pub fn load_style_encoder(config_json: &[u8], weights: &[u8]) -> Result<mft::StyleEncoder> {
    let s = std::str::from_utf8(config_json)
        .map_err(|e| StudioError::File { file: STYLE_ENCODER_CONFIG.into(), reason: e.to_string() })?;
    let cfg = mft::StyleEncoderConfig::from_json(s)
        .map_err(|e| StudioError::File { file: STYLE_ENCODER_CONFIG.into(), reason: e.to_string() })?;
    Ok(mft::StyleEncoder::from_safetensors(&cfg, weights, &Device::Cpu)?)
}

/// The unit style embedding of a clip given as raw (not normalised) feature rows, e.g. the rows
/// of a dropped BVH; the encoder normalises with its own statistics. It is the `style` input
/// of the style tasks.
pub fn style_embedding(enc: &mft::StyleEncoder, rows: &[FeatureRow]) -> Result<Vec<f32>> {
    if enc.config().feature_dim != FEATURE_DIM {
        return Err(bad("style encoder", format!("takes {} features per frame, clips have {FEATURE_DIM}", enc.config().feature_dim)));
    }
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    Ok(enc.embed_rows(&flat)?)
}

/// Reads `style_centroids.safetensors`: (label name, unit vector of `dim` values), sorted by name.
pub fn parse_style_centroids(bytes: &[u8], dim: usize) -> Result<Vec<(String, Vec<f32>)>> {
    let t = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)?;
    let mut names: Vec<String> = t.keys().cloned().collect();
    names.sort();
    let mut t = t;
    let mut out = Vec::with_capacity(names.len());
    for n in names {
        let v = take_vec(&mut t, STYLE_CENTROIDS_FILE, &n, dim)?;
        out.push((n, v));
    }
    if out.is_empty() {
        return Err(StudioError::File { file: STYLE_CENTROIDS_FILE.into(), reason: "no centroids".into() });
    }
    Ok(out)
}

/// The style side of a web model directory: its style encoder (the style of a dropped clip)
/// and the per-label centroids (a style picked by name).
pub struct StyleLibrary {
    encoder: mft::StyleEncoder,
    /// (label, unit vector), sorted by label.
    labels: Vec<(String, Vec<f32>)>,
}

impl StyleLibrary {
    /// Loads the style encoder (`style_encoder.json`, `style_encoder.safetensors`) and, when the
    /// manifest lists them, the centroids; every file is checked against the manifest. A
    /// directory without a style encoder is [`StudioError::NoStyleEncoder`].
    pub fn from_files(manifest: &Manifest, config_json: &[u8], weights: &[u8], centroids: Option<&[u8]>) -> Result<StyleLibrary> {
        if !manifest.has_style_encoder() {
            return Err(StudioError::NoStyleEncoder { model: manifest.name.clone() });
        }
        manifest.verify(STYLE_ENCODER_CONFIG, config_json)?;
        manifest.verify(STYLE_ENCODER_FILE, weights)?;
        let encoder = load_style_encoder(config_json, weights)?;
        let dim = encoder.config().embed_dim;
        if dim != manifest.config.style_dim {
            return Err(StudioError::File { file: STYLE_ENCODER_CONFIG.into(), reason: format!("embeds into {dim} values, the model takes {}", manifest.config.style_dim) });
        }
        let labels = match (manifest.file(STYLE_CENTROIDS_FILE), centroids) {
            (None, _) => Vec::new(),
            (Some(_), None) => return Err(StudioError::File { file: STYLE_CENTROIDS_FILE.into(), reason: "listed in the manifest but not given".into() }),
            (Some(_), Some(b)) => {
                manifest.verify(STYLE_CENTROIDS_FILE, b)?;
                parse_style_centroids(b, dim)?
            }
        };
        Ok(StyleLibrary { encoder, labels })
    }

    /// The style labels, sorted.
    pub fn labels(&self) -> Vec<String> {
        self.labels.iter().map(|(n, _)| n.clone()).collect()
    }

    /// The centroid of a style label.
    pub fn label_embedding(&self, label: &str) -> Result<Vec<f32>> {
        self.labels.iter().find(|(n, _)| n == label).map(|(_, v)| v.clone()).ok_or_else(|| {
            let names = self.labels();
            bad("style", format!("unknown style label {label:?}; this model has {}", if names.is_empty() { "none".into() } else { names.join(", ") }))
        })
    }

    /// The style embedding of a clip of joint positions (20 fps, e.g. a dropped BVH); a clip
    /// longer than the encoder's window is embedded by its central window.
    pub fn clip_embedding(&self, poses: &[Pose]) -> Result<Vec<f32>> {
        if poses.len() < 5 {
            return Err(bad("style clip", format!("{} frames; a style clip needs at least 5", poses.len())));
        }
        // A 60 s clip at most is read (the encoder uses its central window anyway).
        let keep = poses.len().min(1200);
        let start = (poses.len() - keep) / 2;
        let rows = features::extract_features(&poses[start..start + keep], ExtractMode::Hml3d)?;
        style_embedding(&self.encoder, &rows)
    }

    /// The style input of a recipe: `None` for tasks without a style stream; the centroid of
    /// `recipe.style` when it names a label; else `clip` (the embedding of the clip named
    /// `recipe.style_clip`). `library` is `None` when the model has no style encoder
    /// ([`StudioError::NoStyleEncoder`] for a style task).
    pub fn resolve(library: Option<&StyleLibrary>, model_name: &str, recipe: &Recipe, clip: Option<&[f32]>) -> Result<Option<Vec<f32>>> {
        let task = task_by_name(&recipe.task)?;
        if !task.streams().style {
            return Ok(None);
        }
        let lib = library.ok_or_else(|| StudioError::NoStyleEncoder { model: model_name.to_string() })?;
        if !recipe.style.is_empty() {
            return lib.label_embedding(&recipe.style).map(Some);
        }
        if recipe.style_clip.is_empty() {
            return Err(bad("style", "choose a style label or drop a BVH as the style clip"));
        }
        match clip {
            Some(e) => Ok(Some(e.to_vec())),
            None => Err(bad("style", format!("the style clip {:?} is not loaded (a link cannot carry it): drop it again", recipe.style_clip))),
        }
    }
}
