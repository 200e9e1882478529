//! `motionlab generate`: one motion from a trained checkpoint, for any task.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use data::task::Task;
use generation::{parse_guidance, parse_hint_json, parse_keyframes, parse_range, Model, PathMode, Request, MAX_FRAMES};
use motion::features::{extract_features, recover_joints, ExtractMode};
use text::TextEncoder;

use crate::cmd_motion::{load_motion, save_motion, save_options, OUTPUT_FORMATS};

/// Generate or edit a motion with the default model or a checkpoint written by `motionlab train`.
///
/// Tasks and their inputs: text (--text); trajectory (--hint); inbetween (--source, --keyframes:
/// the keyframe poses are taken from the source motion); style (--style); text-edit (--source,
/// --text); trajectory-edit (--source, --hint); style-transfer (--source, --style);
/// text-inbetween (--text, --source, --keyframes); text-trajectory (--text, --hint);
/// text-trajectory-edit (--source, --text, --hint); masked and reconstruction (--source);
/// unconditional (nothing).
///
/// Hint JSON: {"points": [{"frame": 0, "joint": "pelvis", "position": [0.0, 0.95, 0.0]}, ...]}
/// with 0-based target frames (20 fps), joint index 0..21 or name (pelvis, left_hip, right_hip,
/// spine1, left_knee, right_knee, spine2, left_ankle, right_ankle, spine3, left_foot,
/// right_foot, neck, left_collar, right_collar, head, left_shoulder, right_shoulder,
/// left_elbow, right_elbow, left_wrist, right_wrist), global positions in metres (Y up; the
/// clip starts with the pelvis above the origin facing +Z). Listed points are controlled, all
/// others free; an optional "frames": N must equal --frames.
#[derive(Args, Debug)]
pub struct GenerateArgs {
    /// unconditional, masked, reconstruction, text, trajectory, inbetween, style, text-edit,
    /// trajectory-edit, style-transfer, text-inbetween, text-trajectory, text-trajectory-edit.
    #[arg(long)]
    pub task: String,
    /// Caption (text tasks) or edit text (text edits).
    #[arg(long)]
    pub text: Option<String>,
    /// Source motion (.bvh, .json, .npy; .amc with --asf): the clip to edit, or the poses of
    /// the keyframes.
    #[arg(long)]
    pub source: Option<PathBuf>,
    /// Skeleton for an .amc source.
    #[arg(long)]
    pub asf: Option<PathBuf>,
    /// Trajectory hint: joint positions with a mask as JSON (see above).
    #[arg(long)]
    pub hint: Option<PathBuf>,
    /// Keyframes for in-betweening: comma-separated 0-based frames, e.g. 0,40,80,119.
    #[arg(long)]
    pub keyframes: Option<String>,
    /// Masked reconstruction (`--task masked`): the source frames START-END (20 fps, END
    /// exclusive) to regenerate; the rest of the source stays as it is.
    #[arg(long)]
    pub range: Option<String>,
    /// Motion whose style to use (style, style-transfer).
    #[arg(long)]
    pub style: Option<PathBuf>,
    /// Target length in frames at 20 fps, 40 to 196 (default: the source's length, else 120).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Euler steps.
    #[arg(long, default_value_t = 50)]
    pub steps: usize,
    /// Guidance: λ_C for generation tasks, "λ_S,λ_C" (or one value for both) for edits;
    /// default: the paper's Table 12, but λ_C 1 for in-betweening (docs/ABLATIONS.md §8).
    #[arg(long)]
    pub guidance: Option<String>,
    /// Seed of the initial noise: one seed gives one motion.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Let the hint only condition the model (the paper's setting) instead of also projecting
    /// every Euler step's estimate onto the hint's points and keyframes, which meets them exactly.
    #[arg(long)]
    pub no_hint_projection: bool,
    /// Leave foot sliding as the model made it instead of holding planted feet still (foot
    /// locking, which never moves a hinted knee, ankle or toe).
    #[arg(long)]
    pub no_foot_lock: bool,
    /// How a pelvis path is followed (trajectory and text-trajectory tasks): `model` generates
    /// with the path as the hint (projected onto it unless --no-hint-projection); `warp`
    /// generates from the text alone ("a person walks" without one) and carries that motion's
    /// own gait along the path by arc length (motion::pathwarp), so it steps instead of gliding;
    /// `auto` (the default) warps when the hint holds pelvis points only and the hint is
    /// projected, which is where the warp measured better (RESULTS.md "Sketched paths").
    #[arg(long, default_value = "auto", value_parser = ["auto", "model", "warp"])]
    pub path_mode: String,
    /// Checkpoint directory written by `motionlab train`, or a web model directory
    /// (`motionlab export-web`) [default: the shipped web/models/default].
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Installed MiniLM directory (default: .cache/minilm of the workspace).
    #[arg(long)]
    pub text_encoder: Option<PathBuf>,
    /// Output file: .bvh, .glb (glTF 2.0: skin, animation and a mannequin mesh), .json or .npy
    /// (joint positions).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    /// Frame rate of the output: for a .glb 20 (the motion's own), 30 or 60; for a .bvh with
    /// --rig any rate from 1 to 240 (default: the rig file's own).
    #[arg(long)]
    pub fps: Option<String>,
    /// Write the .bvh on this BVH file's own skeleton (names, hierarchy, offsets, channels, unit,
    /// up axis): the rig a `--source` clip came from, or any humanoid rig.
    #[arg(long)]
    pub rig: Option<PathBuf>,
}

pub fn run(a: GenerateArgs) -> Result<()> {
    let task: Task = a.task.parse()?;
    let ext = a.out.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if !matches!(ext.as_str(), "bvh" | "glb" | "json" | "npy") {
        bail!("-o {}: the output must end in {OUTPUT_FORMATS}", a.out.display());
    }
    let save = save_options(a.fps.as_deref(), a.rig.as_deref(), &a.out)?;
    let checkpoint =
        a.checkpoint.clone().unwrap_or_else(|| crate::cmd_studio::workspace_root().join("web/models/default"));
    let g = Model::load(&checkpoint).with_context(|| format!("--checkpoint {}", checkpoint.display()))?;

    let source_rows = match &a.source {
        Some(p) => {
            let m = load_motion(p, a.asf.as_deref())?;
            let rows = extract_features(&m.poses, ExtractMode::Hml3d)
                .with_context(|| format!("features of {}", p.display()))?;
            if rows.len() > MAX_FRAMES {
                bail!(
                    "--source {}: {} frames at 20 fps, at most {MAX_FRAMES} can be used (trim it first)",
                    p.display(),
                    rows.len()
                );
            }
            Some(rows)
        }
        None => None,
    };
    let style = match &a.style {
        Some(p) => {
            let m = load_motion(p, None)?;
            let rows = extract_features(&m.poses, ExtractMode::Hml3d)
                .with_context(|| format!("features of {}", p.display()))?;
            Some(g.style_embedding(&rows).with_context(|| format!("--style {}", p.display()))?)
        }
        None => None,
    };
    let frames = a.frames.unwrap_or_else(|| source_rows.as_ref().map(|r| r.len()).unwrap_or(120));
    let hint_points = match &a.hint {
        Some(p) => {
            let s = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
            Some(parse_hint_json(&s, frames).with_context(|| format!("--hint {}", p.display()))?)
        }
        None => None,
    };
    let keyframes = a.keyframes.as_deref().map(parse_keyframes).transpose()?;
    let encode = |t: &str| -> Result<(Vec<f32>, usize)> {
        let dir = a.text_encoder.clone().unwrap_or_else(text::weights::default_dir);
        let enc = TextEncoder::load(&dir).with_context(|| {
            format!("cannot load the text encoder from {} (run `motionlab text-encoder`)", dir.display())
        })?;
        let e = enc.encode(t)?;
        Ok((e.tokens.flatten_all()?.to_vec1::<f32>()?, e.ids.len()))
    };
    let text_tokens = match &a.text {
        Some(t) if t.trim().is_empty() => bail!("--text is empty"),
        Some(t) => Some(encode(t)?),
        None => None,
    };
    let path_mode: PathMode = a.path_mode.parse()?;
    // A pelvis path without text is warped with the motion of PATH_WALK_TEXT.
    let pelvis_path = hint_points.as_ref().is_some_and(|p| !p.is_empty() && p.iter().all(|p| p.joint == 0));
    let path_text_tokens = if task == Task::Trajectory && path_mode != PathMode::Model && pelvis_path {
        Some(encode(generation::PATH_WALK_TEXT)?)
    } else {
        None
    };
    let keyframe_task = matches!(task, Task::Inbetween | Task::TextInbetween);
    let req = Request {
        text_tokens,
        keyframe_poses: if keyframe_task { source_rows.as_ref().map(|r| recover_joints(r)) } else { None },
        source: source_rows,
        hint_points,
        keyframes,
        source_range: a.range.as_deref().map(parse_range).transpose()?,
        style,
        frames,
        steps: a.steps,
        guidance: a.guidance.as_deref().map(parse_guidance).transpose()?,
        seed: a.seed,
        hint_projection: !a.no_hint_projection,
        foot_lock: !a.no_foot_lock,
        path_mode,
        path_text_tokens,
        ..Default::default()
    };
    let t0 = std::time::Instant::now();
    let done = g.generate_detail(task, &req, &mut |_, _| true)?;
    let secs = t0.elapsed().as_secs_f64();
    let shown = done.shown();
    if let Some(note) = &shown.note {
        eprintln!("note: {note}");
    }
    eprintln!("{}", shown.fit_summary());
    let rows = done.rows;
    save_motion(&shown.motion, &a.out, &save)?;
    let how = if done.warped { ", path walked by warping (--path-mode model: by the model)" } else { "" };
    println!(
        "{task}: {} frames, {} steps, seed {}, {:.2} s{how} -> {}",
        rows.len(),
        a.steps,
        a.seed,
        secs,
        a.out.display()
    );
    Ok(())
}
