//! Generation and editing with a trained checkpoint: builds the conditions of one task from
//! user inputs, runs the Euler sampler with the task's guidance, and returns denormalised
//! features.
//!
//! # Hint JSON (`--hint`)
//!
//! Joint positions with a mask, given as the list of controlled (frame, joint) points; every
//! point not listed is unconstrained:
//!
//! ```json
//! { "points": [
//!     { "frame": 0,   "joint": "pelvis",      "position": [0.0, 0.95, 0.0] },
//!     { "frame": 60,  "joint": 0,             "position": [0.0, 0.95, 2.0] },
//!     { "frame": 119, "joint": "right_wrist", "position": [0.3, 1.6, 3.1] } ] }
//! ```
//!
//! `frame` is a 0-based target frame (20 fps) and must lie inside the generated clip; `joint` is
//! an index 0..21 or a joint name of the 22-joint skeleton (`pelvis`, `left_hip`, …, `head`,
//! `left_wrist`, `right_wrist`); `position` is global (x, y, z) in metres, Y up, in the frame the
//! model generates in: the clip starts with the pelvis above the origin, facing +Z. An optional
//! `"frames": N` must equal the requested length.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use data::masks::{self, HINT_DIM};
use data::task::{CfgRule, Task};
use mft::sampler::{sample, sample_corrected, Guidance, SampleRequest, StackMode};
use motion::constraints::JointTarget;
use mft::{Mft, MftConfig};
use motion::features::{FeatureRow, JointStats, Stats, FEATURE_DIM};
use motion::skeleton::JOINT_NAMES;
use motion::{Pose, NUM_JOINTS};
use text::HIDDEN;

use crate::checkpoint;
use crate::set::STYLE_DIM;
use crate::{Result, TrainError};

/// Shortest and longest target (feature frames) the model generates.
pub const MIN_FRAMES: usize = 40;
pub const MAX_FRAMES: usize = 196;

/// One controlled point of a hint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HintPoint {
    pub frame: usize,
    pub joint: usize,
    pub position: [f32; 3],
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct HintFile {
    frames: Option<usize>,
    points: Vec<HintFilePoint>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct HintFilePoint {
    frame: usize,
    joint: serde_json::Value,
    position: [f32; 3],
}

/// Parses the hint JSON format (see the module doc). `frames` is the requested target length.
pub fn parse_hint_json(text: &str, frames: usize) -> Result<Vec<HintPoint>> {
    let bad = |m: String| TrainError::invalid("hint", m);
    let f: HintFile = serde_json::from_str(text).map_err(|e| bad(format!("not a hint file: {e}")))?;
    if let Some(n) = f.frames {
        if n != frames {
            return Err(bad(format!("the hint is for {n} frames but {frames} are generated")));
        }
    }
    if f.points.is_empty() {
        return Err(bad("no points".into()));
    }
    let mut out = Vec::with_capacity(f.points.len());
    for (i, p) in f.points.iter().enumerate() {
        let joint = match &p.joint {
            serde_json::Value::Number(n) => n.as_u64().map(|v| v as usize).filter(|&v| v < NUM_JOINTS),
            serde_json::Value::String(s) => JOINT_NAMES.iter().position(|n| n.eq_ignore_ascii_case(s)),
            _ => None,
        }
        .ok_or_else(|| bad(format!("point {i}: joint {} is not an index 0..21 or a joint name ({})", p.joint, JOINT_NAMES.join(", "))))?;
        if p.frame >= frames {
            return Err(bad(format!("point {i}: frame {} is outside the clip (frames 0..{})", p.frame, frames - 1)));
        }
        if p.position.iter().any(|v| !v.is_finite() || v.abs() > 1000.0) {
            return Err(bad(format!("point {i}: position {:?} is not a finite position within 1 km", p.position)));
        }
        out.push(HintPoint { frame: p.frame, joint, position: p.position });
    }
    Ok(out)
}

/// Parses `--keyframes`: comma-separated 0-based frames.
pub fn parse_keyframes(s: &str) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        out.push(part.parse::<usize>().map_err(|_| TrainError::invalid("keyframes", format!("{part:?} is not a frame number")))?);
    }
    if out.is_empty() {
        return Err(TrainError::invalid("keyframes", "no frames given"));
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// Parses `--guidance S[,S]`.
pub fn parse_guidance(s: &str) -> Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|_| TrainError::invalid("guidance", format!("{p:?} is not a number"))))
        .collect::<Result<_>>()?;
    if v.is_empty() || v.len() > 2 || v.iter().any(|x| !x.is_finite() || x.abs() > 100.0) {
        return Err(TrainError::invalid("guidance", format!("{s:?}: give one or two finite scales")));
    }
    Ok(v)
}

/// The inputs of one generation.
#[derive(Clone, Debug, Default)]
pub struct Request {
    /// Token states (L × 384) of the text, when the task uses text.
    pub text_tokens: Option<(Vec<f32>, usize)>,
    /// Source motion as raw (denormalised) feature rows.
    pub source: Option<Vec<FeatureRow>>,
    /// Controlled points (trajectory tasks).
    pub hint_points: Option<Vec<HintPoint>>,
    /// Keyframe frames (in-between tasks); poses come from `keyframe_poses`.
    pub keyframes: Option<Vec<usize>>,
    /// Poses the keyframes take their positions from (one per target frame at least up to the
    /// last keyframe), usually the joints recovered from a given motion.
    pub keyframe_poses: Option<Vec<Pose>>,
    /// Style embedding (STYLE_DIM).
    pub style: Option<Vec<f32>>,
    pub frames: usize,
    pub steps: usize,
    /// Guidance scales: one (λ_C, or both for edits) or two (λ_S, λ_C); `None`: Table 12.
    pub guidance: Option<Vec<f64>>,
    pub seed: u64,
    /// Hint projection: after every Euler step, move the denoised estimate onto the hint's
    /// points and keyframes ([`motion::constraints`]), so the result meets them exactly. Off,
    /// the hint only conditions the model (the paper's setting).
    pub hint_projection: bool,
    /// Foot locking after sampling ([`motion::footlock`]): planted feet are held still, legs
    /// with a hinted knee, ankle or toe near the contact excepted.
    pub foot_lock: bool,
}

/// The manifest of a web model directory (`motionlab export-web`).
pub const WEB_MANIFEST: &str = "manifest.json";
/// The format string of a web model directory's manifest.
pub const WEB_FORMAT: &str = "motionlab-web/1";
/// The f16 MFT weights of a web model directory.
pub const WEB_WEIGHTS: &str = "mft.f16.safetensors";

/// A loaded checkpoint ready to sample.
pub struct Generator {
    pub config: MftConfig,
    pub model: Mft,
    pub stats: Stats,
    pub joint_stats: JointStats,
    pub instructions: HashMap<Task, Vec<f32>>,
    /// The checkpoint's style encoder (`style_encoder.{safetensors,json}`), if the run had one.
    pub style_encoder: Option<mft::StyleEncoder>,
    /// Tasks the run could not train (no data for them).
    pub excluded_tasks: Vec<Task>,
    device: Device,
}

impl Generator {
    /// Loads a checkpoint written by the trainer, or a web model directory written by
    /// `motionlab export-web` (its f16 weights widened to f32, every file checked against the
    /// manifest's sha256); anything else is refused with the reason.
    pub fn load(dir: &Path) -> Result<Self> {
        if !dir.join(checkpoint::STATE_FILE).exists() && dir.join(WEB_MANIFEST).exists() {
            return Self::load_web(dir);
        }
        let state = checkpoint::read_state(dir)?;
        let device = Device::Cpu;
        let config = mft::checkpoint::read_config(dir)?;
        let wpath = dir.join(mft::checkpoint::WEIGHTS_FILE);
        let bytes = std::fs::read(&wpath).map_err(|e| TrainError::io(&wpath, e))?;
        let model = mft::checkpoint::inference_model(&config, &bytes, &device)?;
        let (stats, joint_stats) = checkpoint::load_stats(dir)?;
        let instructions = checkpoint::load_instructions(dir)?;
        let style_encoder = match checkpoint::style_encoder_files(dir) {
            Some((w, c)) => Some(crate::style::load_encoder_files(&w, &c, &device)?),
            None => None,
        };
        Ok(Generator { config, model, stats, joint_stats, instructions, style_encoder, excluded_tasks: state.excluded_tasks, device })
    }

    fn load_web(dir: &Path) -> Result<Self> {
        use sha2::{Digest, Sha256};
        let device = Device::Cpu;
        let mpath = dir.join(WEB_MANIFEST);
        let bad = |m: String| TrainError::checkpoint(&mpath, m);
        let text = std::fs::read(&mpath).map_err(|e| TrainError::io(&mpath, e))?;
        let manifest: serde_json::Value = serde_json::from_slice(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
        let format = manifest.get("format").and_then(|f| f.as_str()).unwrap_or("");
        if format != WEB_FORMAT {
            return Err(bad(format!("format {format:?}, expected {WEB_FORMAT:?}")));
        }
        let config: MftConfig = serde_json::from_value(manifest.get("config").cloned().unwrap_or_default())
            .map_err(|e| bad(format!("config: {e}")))?;
        config.validate()?;
        let files = manifest.get("files").and_then(|f| f.as_array()).ok_or_else(|| bad("no files list".into()))?;
        // Reads a listed file and checks its size and sha256.
        let read_listed = |name: &str| -> Result<Vec<u8>> {
            let entry = files
                .iter()
                .find(|f| f.get("name").and_then(|n| n.as_str()) == Some(name))
                .ok_or_else(|| bad(format!("does not list {name}")))?;
            let path = dir.join(name);
            let bytes = std::fs::read(&path).map_err(|e| TrainError::io(&path, e))?;
            let want = entry.get("sha256").and_then(|h| h.as_str()).unwrap_or("");
            let got: String = Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
            if got != want {
                return Err(TrainError::checkpoint(&path, format!("sha256 {got} differs from the manifest's {want} (damaged or replaced file)")));
            }
            Ok(bytes)
        };
        let model = mft::checkpoint::inference_model_widened(&config, &read_listed(WEB_WEIGHTS)?, &device)?;
        read_listed(checkpoint::STATS_FILE)?;
        read_listed(checkpoint::INSTRUCTIONS_FILE)?;
        let (stats, joint_stats) = checkpoint::load_stats(dir)?;
        let instructions = checkpoint::load_instructions(dir)?;
        let style_encoder = match checkpoint::style_encoder_files(dir) {
            Some((w, c)) => Some(crate::style::load_encoder_files(&w, &c, &device)?),
            None => None,
        };
        Ok(Generator { config, model, stats, joint_stats, instructions, style_encoder, excluded_tasks: Vec::new(), device })
    }

    /// The style embedding of a motion (raw, denormalised feature rows) with the checkpoint's
    /// style encoder, for the style tasks' `Request::style`.
    pub fn style_embedding(&self, rows: &[FeatureRow]) -> Result<Vec<f32>> {
        let enc = self.style_encoder.as_ref().ok_or_else(|| {
            TrainError::invalid(
                "style",
                "this checkpoint has no style encoder (style_encoder.safetensors): the style tasks need a run trained with `motionlab train --style-encoder DIR`",
            )
        })?;
        let flat: Vec<f32> = rows.iter().flatten().copied().collect();
        Ok(enc.embed_rows(&flat)?)
    }

    fn instruction(&self, task: Task) -> Result<Tensor> {
        let v = self.instructions.get(&task).ok_or_else(|| TrainError::MissingText(task.instruction().to_string()))?;
        Ok(Tensor::from_vec(v.clone(), (1, HIDDEN), &self.device)?)
    }

    fn normalise(&self, rows: &[FeatureRow]) -> Vec<f32> {
        rows.iter()
            .flat_map(|r| (0..FEATURE_DIM).map(move |i| (r[i] - self.stats.mean[i]) / self.stats.std[i]))
            .collect()
    }

    /// Checks the request against the task and builds the sampler's inputs.
    pub fn build(&self, task: Task, req: &Request) -> Result<SampleRequest> {
        let bad = |what: &'static str, m: String| TrainError::invalid(what, m);
        let st = task.streams();
        if !(MIN_FRAMES..=MAX_FRAMES).contains(&req.frames) {
            return Err(bad("frames", format!("{} frames is out of range: {MIN_FRAMES} to {MAX_FRAMES} (2 to 9.8 s at 20 fps)", req.frames)));
        }
        if req.steps == 0 || req.steps > 1000 {
            return Err(bad("steps", format!("{} Euler steps; 1 to 1000 allowed", req.steps)));
        }
        // Which inputs the task takes, and which it does not.
        let needs = |present: bool, needed: bool, what: &'static str, flag: &str| -> Result<()> {
            match (present, needed) {
                (false, true) => Err(bad(what, format!("task {task} needs {flag}"))),
                (true, false) => Err(bad(what, format!("task {task} does not use {flag}"))),
                _ => Ok(()),
            }
        };
        needs(req.text_tokens.is_some(), st.text, "text", "--text")?;
        needs(req.style.is_some(), st.style, "style", "--style")?;
        if st.style && self.excluded_tasks.contains(&task) {
            return Err(bad("style", format!("task {task} was not trained in this checkpoint (its run had no style embeddings; train with --style-encoder DIR)")));
        }
        let keyframe_task = matches!(task, Task::Inbetween | Task::TextInbetween);
        let trajectory_task = st.hint && !keyframe_task;
        needs(req.hint_points.is_some(), trajectory_task, "hint", "--hint")?;
        needs(req.keyframes.is_some(), keyframe_task, "keyframes", "--keyframes")?;
        // The source stream (edits, reconstruction) or keyframe poses need a source motion.
        let wants_source = st.source || keyframe_task;
        if req.source.is_none() && wants_source {
            return Err(bad("source", format!("task {task} needs --source MOTION")));
        }
        if req.source.is_some() && !wants_source {
            return Err(bad("source", format!("task {task} does not use --source")));
        }

        let frames = req.frames;
        let dev = &self.device;
        let source = match (&req.source, st.source) {
            (Some(rows), true) => {
                if rows.len() < 4 || rows.len() > MAX_FRAMES {
                    return Err(bad("source", format!("the source has {} frames; 4 to {MAX_FRAMES} allowed (trim it first)", rows.len())));
                }
                let ts = rows.len();
                let data = Tensor::from_vec(self.normalise(rows), (1, ts, FEATURE_DIM), dev)?;
                Some((data, Tensor::ones((1, ts), candle_core::DType::F32, dev)?))
            }
            _ => None,
        };
        let text = match &req.text_tokens {
            Some((tok, l)) => {
                if *l == 0 || tok.len() != l * HIDDEN {
                    return Err(bad("text", format!("{} token values for {l} tokens", tok.len())));
                }
                Some((Tensor::from_vec(tok.clone(), (1, *l, HIDDEN), dev)?, Tensor::ones((1, *l), candle_core::DType::F32, dev)?))
            }
            None => None,
        };
        let hint = if st.hint {
            let mut mask = vec![[false; NUM_JOINTS]; frames];
            let mut poses = vec![[[0f32; 3]; NUM_JOINTS]; frames];
            if let Some(points) = &req.hint_points {
                for p in points {
                    if p.frame >= frames {
                        return Err(bad("hint", format!("frame {} is outside the clip (frames 0..{})", p.frame, frames - 1)));
                    }
                    mask[p.frame][p.joint] = true;
                    poses[p.frame][p.joint] = p.position;
                }
            }
            if let Some(keys) = &req.keyframes {
                let src = req.keyframe_poses.as_ref().ok_or_else(|| bad("keyframes", "keyframes need poses (--source MOTION)".into()))?;
                for &k in keys {
                    if k >= frames {
                        return Err(bad("keyframes", format!("keyframe {k} is outside the clip (frames 0..{})", frames - 1)));
                    }
                    if k >= src.len() {
                        return Err(bad("keyframes", format!("keyframe {k} is beyond the source motion's {} frames", src.len())));
                    }
                    mask[k] = [true; NUM_JOINTS];
                    poses[k] = src[k];
                }
            }
            let (rows, valid) = masks::build_hint(&poses, &mask, &self.joint_stats.mean, &self.joint_stats.std)?;
            let data: Vec<f32> = rows.iter().flatten().copied().collect();
            let m: Vec<f32> = valid.iter().map(|&v| if v { 1.0 } else { 0.0 }).collect();
            Some((Tensor::from_vec(data, (1, frames, HINT_DIM), dev)?, Tensor::from_vec(m, (1, frames), dev)?))
        } else {
            None
        };
        let style = match &req.style {
            Some(e) => {
                if e.len() != STYLE_DIM {
                    return Err(bad("style", format!("style embedding has {} values, expected {STYLE_DIM}", e.len())));
                }
                Some((Tensor::from_vec(e.clone(), (1, STYLE_DIM), dev)?, Tensor::ones(1, candle_core::DType::F32, dev)?))
            }
            None => None,
        };
        let guidance = match (task.default_cfg(), &req.guidance) {
            (CfgRule::None, None) => Guidance::None,
            (CfgRule::None, Some(_)) => return Err(bad("guidance", format!("task {task} runs without guidance"))),
            (CfgRule::Generation { condition }, None) => Guidance::Generation { lambda_c: condition as f64 },
            (CfgRule::Generation { .. }, Some(g)) => {
                if g.len() != 1 {
                    return Err(bad("guidance", format!("task {task} takes one scale (λ_C), got {}", g.len())));
                }
                Guidance::Generation { lambda_c: g[0] }
            }
            (CfgRule::Editing { source, condition }, None) => Guidance::Editing { lambda_s: source as f64, lambda_c: condition as f64 },
            (CfgRule::Editing { .. }, Some(g)) => match g.as_slice() {
                [s] => Guidance::Editing { lambda_s: *s, lambda_c: *s },
                [s, c] => Guidance::Editing { lambda_s: *s, lambda_c: *c },
                _ => return Err(bad("guidance", "give λ_S,λ_C".into())),
            },
        };
        Ok(SampleRequest {
            frames,
            steps: req.steps,
            guidance,
            seed: req.seed,
            target_mask: None,
            instruction: self.instruction(task)?,
            uncond_instruction: Some(self.instruction(Task::Unconditional)?),
            source_instruction: Some(self.instruction(Task::Reconstruction)?),
            source,
            text,
            hint,
            style,
            stack: StackMode::Masked,
        })
    }

    /// The hint's controlled points and keyframe poses as joint targets (checked by `build`).
    fn joint_targets(&self, req: &Request) -> Vec<JointTarget> {
        let mut out: Vec<JointTarget> = req
            .hint_points
            .iter()
            .flatten()
            .map(|p| JointTarget::at(p.frame, p.joint, p.position))
            .collect();
        if let (Some(keys), Some(poses)) = (&req.keyframes, &req.keyframe_poses) {
            for &k in keys.iter().filter(|&&k| k < poses.len()) {
                out.extend((0..NUM_JOINTS).map(|j| JointTarget::at(k, j, poses[k][j])));
            }
        }
        out
    }

    /// Generates one motion: denormalised feature rows `(frames, 263)`.
    pub fn generate(&self, task: Task, req: &Request, on_step: &mut dyn FnMut(usize, usize) -> bool) -> Result<Vec<FeatureRow>> {
        let sreq = self.build(task, req)?;
        let targets = if req.hint_projection { self.joint_targets(req) } else { Vec::new() };
        let x = if targets.is_empty() {
            sample(&self.model, &sreq, on_step)?
        } else {
            // x̂₀ (1, T, 263) normalised → raw rows → projected → normalised again.
            let mut project = |x0: &Tensor, _sigma: f64| -> mft::Result<Tensor> {
                let v = x0.flatten_all()?.to_vec1::<f32>()?;
                let mut rows: Vec<FeatureRow> = v
                    .chunks_exact(FEATURE_DIM)
                    .map(|r| std::array::from_fn(|i| r[i] * self.stats.std[i] + self.stats.mean[i]))
                    .collect();
                motion::constraints::project_onto_targets(&mut rows, &targets)
                    .map_err(|e| mft::MftError::Input { what: "hint projection", message: e.to_string() })?;
                Tensor::from_vec(self.normalise(&rows), x0.dims(), x0.device()).map_err(Into::into)
            };
            sample_corrected(&self.model, &sreq, on_step, Some(&mut project))?
        };
        let v = x.squeeze(0)?.flatten_all()?.to_vec1::<f32>()?;
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(TrainError::invalid("sample", format!("non-finite value at entry {i}")));
        }
        let mut rows: Vec<FeatureRow> = v
            .chunks_exact(FEATURE_DIM)
            .map(|r| std::array::from_fn(|i| r[i] * self.stats.std[i] + self.stats.mean[i]))
            .collect();
        if req.foot_lock {
            self.lock_feet(&mut rows, req)?;
        }
        Ok(rows)
    }

    /// Foot locking of generated rows with the default settings, leaving the legs `req`'s hint
    /// constrains alone (what `Request::foot_lock` applies after sampling).
    pub fn lock_feet(&self, rows: &mut [FeatureRow], req: &Request) -> Result<motion::footlock::FootLockReport> {
        motion::footlock::lock_feet(rows, &self.joint_targets(req), &motion::footlock::FootLock::default())
            .map_err(|e| TrainError::invalid("foot lock", e.to_string()))
    }
}
