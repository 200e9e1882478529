//! The studio's engine: the page's recipe ([`Recipe`], its serde form) turned into one
//! `generation::Request` ([`Recipe::request`]; a path drawn over the current motion mapped into
//! the model's canonical frame), and the style library. Loading the web model directory and the
//! stepwise generation itself are `generation`'s ([`Model`], [`Generation`]).
//!
//! Everything here is plain Rust on the candle CPU device: it runs natively in tests and in
//! wasm32 in the page.

use candle_core::{DType, Device, Tensor};
use data::task::Task;
use generation::{GenerationError, HintPoint, PathMode, Placement, Request};
use motion::features::{self, ExtractMode};
use motion::Pose;
use serde::{Deserialize, Serialize};

pub use generation::bundle::{
    parse_instructions, parse_stats, parse_style_centroids, sha256_hex, style_embedding, Manifest, ManifestFile, Model,
    INSTRUCTIONS_FILE, MINILM_CONFIG, MINILM_TOKENIZER, MINILM_WEIGHTS, STATS_FILE, STYLE_CENTROIDS_FILE,
    STYLE_ENCODER_CONFIG, STYLE_ENCODER_FILE, TEXT_DIM, WEB_FORMAT as FORMAT, WEB_WEIGHTS as MFT_FILE,
};
pub use generation::{Generation, TrackFrame, MAX_FRAMES, MIN_FRAMES};

/// Errors of the studio engine.
#[derive(Debug, thiserror::Error)]
pub enum StudioError {
    #[error("manifest.json: {0}")]
    Manifest(String),
    #[error("{file}: {reason}")]
    File { file: String, reason: String },
    #[error("{what}: {message}")]
    Input { what: &'static str, message: String },
    #[error("cancelled after step {step} of {steps}")]
    Cancelled { step: usize, steps: usize },
    #[error(transparent)]
    Generation(GenerationError),
    #[error("model: {0}")]
    Model(#[from] mft::MftError),
    #[error("tensor: {0}")]
    Candle(#[from] candle_core::Error),
    #[error("motion: {0}")]
    Motion(#[from] motion::MotionError),
    #[error("share link: {0}")]
    Share(#[from] crate::share::ShareError),
    /// A path for a joint the studio does not offer (see [`PATH_JOINTS`]).
    #[error("path joint {name:?} is not offered; choose one of {}", PATH_JOINTS.join(", "))]
    UnknownJoint { name: String },
    /// A path's frame window that is empty or reaches past the target.
    #[error("path window: frames {start}..{end} are not a non-empty window inside the target's {frames} frames")]
    PathWindow { start: usize, end: usize, frames: usize },
    /// In-betweening from a library clip whose poses were not given.
    #[error("keyframe clip {name:?}: its poses are not loaded (load the clip before generating)")]
    NoKeyframeClip { name: String },
    /// A style task on a model whose directory has no style encoder.
    #[error("model {model:?} has no style encoder ({STYLE_ENCODER_FILE} is not in its directory): the style tasks need a model exported from a run trained with `motionlab train --style-encoder DIR`")]
    NoStyleEncoder { model: String },
}

/// The generation crate's input, file and manifest errors are the studio's own kinds.
impl From<GenerationError> for StudioError {
    fn from(e: GenerationError) -> Self {
        match e {
            GenerationError::Input { what, message } => StudioError::Input { what, message },
            GenerationError::Manifest(m) => StudioError::Manifest(m),
            GenerationError::File { file, reason } => StudioError::File { file, reason },
            GenerationError::Cancelled { step, steps } => StudioError::Cancelled { step, steps },
            e => StudioError::Generation(e),
        }
    }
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
    motion::skeleton::JOINT_NAMES
        .iter()
        .position(|n| *n == name)
        .ok_or_else(|| StudioError::UnknownJoint { name: name.to_string() })
}

/// Longest library clip accepted for keyframes (poses at 20 fps, 60 s).
pub const MAX_KEYFRAME_CLIP: usize = 1200;

fn bad(what: &'static str, message: impl Into<String>) -> StudioError {
    StudioError::Input { what, message: message.into() }
}

/// Converts every tensor of a safetensors buffer to `dtype` and serialises it again (the
/// export's f32 → f16).
pub fn convert_safetensors(bytes: &[u8], dtype: DType) -> Result<Vec<u8>> {
    let t = candle_core::safetensors::load_buffer(bytes, &Device::Cpu)?;
    let mut out: Vec<(String, Tensor)> = Vec::with_capacity(t.len());
    for (k, v) in t {
        out.push((k, v.to_dtype(dtype)?));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    safetensors::tensor::serialize(out, None)
        .map_err(|e| StudioError::File { file: "safetensors".into(), reason: e.to_string() })
}

/// Loads the style encoder of a web model directory (f16 or f32 weights, strictly checked).
pub fn load_style_encoder(config_json: &[u8], weights: &[u8]) -> Result<mft::StyleEncoder> {
    Ok(generation::bundle::parse_style_encoder(config_json, weights)?)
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
    /// Guidance scales: `[]` for the task's default (`data::Task::default_cfg`), `[λ_C]` or
    /// `[λ_S, λ_C]`.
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
    /// How a pelvis path is followed (`generation::PathMode`): absent = `auto` (also for links
    /// written before the choice existed), which warps a motion of the text onto the path where
    /// that applies; `model` lets the model follow it; `warp` insists on warping.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_mode: Option<PathMode>,
    /// Joint targets set by dragging the figure: where a joint of [`PATH_JOINTS`] should be on
    /// a frame, all three coordinates (metres, in the frame the path is drawn in). They join the
    /// hint of the path tasks and of in-betweening, next to the path and the pinned poses.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub targets: Vec<JointGoal>,
}

/// One joint target of a recipe: `{"frame": 30, "joint": "right_wrist", "position": [x, y, z]}`,
/// the form of a point of the CLI's hint JSON.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JointGoal {
    pub frame: usize,
    pub joint: String,
    pub position: [f32; 3],
}

/// Most joint targets one recipe may carry (six joints on every frame of the longest clip).
pub const MAX_TARGETS: usize = 6 * (MAX_FRAMES + 1);

/// The caption whose motion walks a pelvis path drawn without a text.
pub use generation::PATH_WALK_TEXT;

/// Whether an edit keeps the current motion's timing, so it generates the current motion's length.
pub fn keeps_source_length(task: Task) -> bool {
    matches!(task, Task::MaskedReconstruction | Task::TrajectoryEdit | Task::TextTrajectoryEdit | Task::StyleTransfer)
}

/// What the page needs to know of one task to show its controls.
#[derive(Clone, Debug, Serialize)]
pub struct TaskTable {
    /// The task's CLI name, the recipe's `task`.
    pub name: &'static str,
    /// It works on the current motion: it edits it, regenerates part of it, or (in-betweening)
    /// pins its poses unless a library clip gives them.
    pub needs_current: bool,
    /// It generates the current motion's length ([`keeps_source_length`]).
    pub keeps_length: bool,
    pub text: bool,
    pub style: bool,
    /// It takes a drawn path (of [`PATH_JOINTS`]).
    pub path: bool,
    /// The path is the current motion's, bent or redrawn.
    pub path_edit: bool,
    /// It pins poses on frames (in-betweening).
    pub keyframes: bool,
}

/// The tables the page's JavaScript reads from the wasm module instead of keeping copies: the
/// skeleton (joint count, names, the limb chains it draws), the frame rate, the tasks, the path
/// joints and the viewport camera's defaults.
#[derive(Clone, Debug, Serialize)]
pub struct PageTables {
    pub joints: usize,
    pub joint_names: Vec<&'static str>,
    pub fps: f32,
    /// Joint index chains drawn as limbs (`viewport::scene::CHAINS`).
    pub chains: Vec<Vec<usize>>,
    pub tasks: Vec<TaskTable>,
    /// Path joint name → joint index.
    pub path_joints: std::collections::BTreeMap<&'static str, usize>,
    /// The orbit camera's defaults (`viewport::scene::Camera::default`) and its vertical field of view.
    pub camera: crate::viewport::scene::Camera,
    pub fov_y: f32,
}

/// The page's tables (see [`PageTables`]).
pub fn page_tables() -> PageTables {
    use crate::viewport::scene::{Camera, CHAINS, FOV_Y};
    let tasks = Task::ALL
        .into_iter()
        .filter(|&t| t != Task::Reconstruction)
        .map(|t| {
            let st = t.streams();
            let keyframes = matches!(t, Task::Inbetween | Task::TextInbetween);
            TaskTable {
                name: t.cli_name(),
                needs_current: st.source || keyframes,
                keeps_length: keeps_source_length(t),
                text: st.text,
                style: st.style,
                path: st.hint && !keyframes,
                path_edit: matches!(t, Task::TrajectoryEdit | Task::TextTrajectoryEdit),
                keyframes,
            }
        })
        .collect();
    PageTables {
        joints: motion::NUM_JOINTS,
        joint_names: motion::skeleton::JOINT_NAMES.to_vec(),
        fps: motion::FPS,
        chains: CHAINS.iter().map(|c| c.to_vec()).collect(),
        tasks,
        path_joints: PATH_JOINTS.iter().map(|&n| (n, path_joint_index(n).expect("offered joints resolve"))).collect(),
        camera: Camera::default(),
        fov_y: FOV_Y,
    }
}

/// The inputs of one generation besides the recipe.
#[derive(Clone, Default)]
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
    /// Token states of [`PATH_WALK_TEXT`] for a pelvis path without text (see
    /// [`Recipe::needs_walk_text`]).
    pub path_text_tokens: Option<(Vec<f32>, usize)>,
}

impl Recipe {
    /// Whether the path of this recipe may be warped with the motion of [`PATH_WALK_TEXT`]
    /// (a pelvis path for the trajectory task without text), so that text should be encoded.
    pub fn needs_walk_text(&self) -> bool {
        self.task == "trajectory"
            && self.path_mode() != PathMode::Model
            && matches!(self.path_joint.as_str(), "" | "pelvis")
    }

    /// How the recipe's pelvis path is followed ([`Recipe::path_mode`], `auto` when absent).
    pub fn path_mode(&self) -> PathMode {
        self.path_mode.unwrap_or(PathMode::Auto)
    }

    /// A joint target's joint index and position, checked: a joint the studio offers, a frame
    /// inside the target, a finite position within 100 m of the origin and 5 m of the floor.
    fn goal(&self, g: &JointGoal, frames: usize) -> Result<(usize, [f32; 3])> {
        let j = path_joint_index(&g.joint)?;
        let [x, y, z] = g.position;
        let ok = [x, y, z].iter().all(|v| v.is_finite())
            && x.abs() <= 100.0
            && z.abs() <= 100.0
            && (-1.0..=5.0).contains(&y);
        if g.frame >= frames || !ok {
            return Err(bad(
                "joint targets",
                format!(
                    "{} on frame {} at ({x}, {y}, {z}) is outside the clip ({frames} frames) or the 100 m floor (height -1 to 5 m)",
                    g.joint, g.frame
                ),
            ));
        }
        Ok((j, g.position))
    }

    /// The task the recipe names.
    pub fn task(&self) -> Result<Task> {
        self.task.parse::<Task>().map_err(|_| bad("task", format!("unknown task {:?}", self.task)))
    }

    /// The recipe as the one generation request, with the current motion, text and style of
    /// `inputs`: the current motion's features for edits (its length for the edits that keep
    /// its timing), a drawn floor path into the model's canonical frame (with where to place
    /// the result for path edits), keyframe poses from the current motion or a library clip.
    /// Everything the page offers is checked here; [`Generation::new`] checks the rest.
    pub fn request(&self, m: &Model, inputs: &Inputs) -> Result<(Task, Request)> {
        let task = self.task()?;
        if task == Task::Reconstruction {
            return Err(bad("task", "reconstruction only reproduces its source; it is not offered by the studio"));
        }
        let st = task.streams();
        let source_poses = inputs.source.as_deref();
        let path_edit = matches!(task, Task::TrajectoryEdit | Task::TextTrajectoryEdit);
        let mut req = Request {
            steps: self.steps,
            seed: self.seed,
            guidance: (!self.guidance.is_empty()).then(|| self.guidance.clone()),
            hint_projection: !self.no_hint_projection,
            foot_lock: !self.no_foot_lock,
            text_tokens: if st.text { inputs.text_tokens.clone() } else { None },
            style: if st.style { inputs.style.clone() } else { None },
            path_mode: self.path_mode(),
            path_text_tokens: inputs.path_text_tokens.clone(),
            ..Default::default()
        };
        // Path edits: the current motion's frame and its canonical positions (what the model sees).
        let mut track: Option<TrackFrame> = None;
        let mut canonical_source: Vec<Pose> = Vec::new();
        let mut frames = self.frames;
        if st.source {
            let poses = source_poses
                .ok_or_else(|| bad("source", format!("task {} needs a current motion", task.cli_name())))?;
            if poses.len() < 5 || poses.len() > MAX_FRAMES + 1 {
                return Err(bad(
                    "source",
                    format!("the current motion has {} frames; 5 to {} allowed", poses.len(), MAX_FRAMES + 1),
                ));
            }
            let (rows, canonical) = features::process(poses, ExtractMode::Hml3d)?;
            if path_edit {
                track = Some(TrackFrame::between(poses, &canonical));
                canonical_source = canonical;
            }
            if task == Task::MaskedReconstruction {
                req.source_range = Some(self.range.ok_or_else(|| bad("range", "regenerating needs a frame range"))?);
            }
            // Edits that keep the current motion's timing generate its length.
            if keeps_source_length(task) {
                frames = rows.len();
            }
            req.source = Some(rows);
        }
        if !(MIN_FRAMES..=MAX_FRAMES).contains(&frames) {
            return Err(bad("frames", format!("{frames} frames; {MIN_FRAMES} to {MAX_FRAMES} (2 to 9.8 s at 20 fps)")));
        }
        req.frames = frames;
        let keyframe_task = matches!(task, Task::Inbetween | Task::TextInbetween);
        if !self.targets.is_empty() && !st.hint {
            return Err(bad(
                "joint targets",
                format!(
                    "task {} takes no joint targets; they join a sketched path or pinned frames (a path task or in-betweening)",
                    task.cli_name()
                ),
            ));
        }
        if self.targets.len() > MAX_TARGETS {
            return Err(bad("joint targets", format!("{} targets; at most {MAX_TARGETS}", self.targets.len())));
        }
        if st.hint && keyframe_task {
            // A library clip is moved into the canonical frame (retargeted, at the origin,
            // facing +Z), where the model's own motions live.
            let src: Vec<Pose> = if self.keyframe_clip.is_empty() {
                source_poses
                    .ok_or_else(|| bad("keyframes", "in-betweening pins poses of the current motion; there is none"))?
                    .to_vec()
            } else {
                let clip =
                    source_poses.ok_or_else(|| StudioError::NoKeyframeClip { name: self.keyframe_clip.clone() })?;
                if clip.len() < 2 || clip.len() > MAX_KEYFRAME_CLIP {
                    return Err(bad(
                        "keyframe clip",
                        format!("{:?} has {} frames; 2 to {MAX_KEYFRAME_CLIP} allowed", self.keyframe_clip, clip.len()),
                    ));
                }
                features::process(clip, ExtractMode::Hml3d)?.1
            };
            req.keyframes = Some(self.keyframes.clone());
            req.keyframe_poses = Some(src);
            // Pinned poses are where they stand: so are the targets placed over them.
            let mut points = Vec::with_capacity(self.targets.len());
            for g in &self.targets {
                let (j, p) = self.goal(g, frames)?;
                points.push(HintPoint::at(g.frame, j, p));
            }
            req.hint_points = (!points.is_empty()).then_some(points);
        } else if st.hint {
            let j = path_joint_index(&self.path_joint)?;
            if self.path.len() == 1 || (self.path.is_empty() && self.targets.is_empty()) {
                return Err(bad(
                    "path",
                    format!(
                        "draw a {} path of at least two points (or drag a joint of the figure)",
                        motion::skeleton::JOINT_NAMES[j]
                    ),
                ));
            }
            let (w0, w1) = self.path_window.unwrap_or((0, frames));
            if w0 >= w1 || w1 > frames {
                return Err(StudioError::PathWindow { start: w0, end: w1, frames });
            }
            // A pelvis path redrawn from somewhere else than the current motion's start moves the
            // whole motion to start there: the representation starts the root at the canonical
            // origin, so projection cannot move frame 0 (the pelvis would jump there on frame 1).
            if let (0, Some(t), Some(&(0, x, z))) = (j, track.as_mut(), self.path.first()) {
                if x.is_finite() && z.is_finite() {
                    *t = t.starting_at(x, z);
                }
            }
            // A path edit keeps the current motion's height of the joint as the placeholder.
            let height = |f: usize| canonical_source.get(f).map(|p| p[j][1]).unwrap_or(m.joint_stats.mean[j][1]);
            let mut points = Vec::with_capacity(self.path.len() + self.targets.len());
            let mut drawn = Vec::new();
            // Drawn over the current motion: into its canonical frame (a joint other than the
            // pelvis relative to the current motion's pelvis on that frame).
            let mut to_canonical = |index: usize, f: usize, j: usize, x: f32, z: f32| match (&track, j) {
                (Some(t), 0) => t.to_canonical(x, z),
                (Some(t), _) => {
                    drawn.push((index, x, z));
                    t.joint_to_canonical(
                        x,
                        z,
                        canonical_source.get(f).map(|p| (p[0][0], p[0][2])).unwrap_or((0.0, 0.0)),
                    )
                }
                (None, _) => (x, z),
            };
            for &(f, x, z) in &self.path {
                if f >= frames || !x.is_finite() || !z.is_finite() || x.abs() > 100.0 || z.abs() > 100.0 {
                    return Err(bad(
                        "path",
                        format!("point ({f}, {x}, {z}) is outside the clip ({frames} frames) or the 100 m floor"),
                    ));
                }
                if !(w0..w1).contains(&f) {
                    return Err(bad("path", format!("point ({f}, {x}, {z}) is outside the path window {w0}..{w1}")));
                }
                let (cx, cz) = to_canonical(points.len(), f, j, x, z);
                // A floor path: the height is the hint's placeholder, not a constraint.
                points.push(HintPoint::on_floor(f, j, [cx, height(f), cz]));
            }
            for g in &self.targets {
                let (gj, p) = self.goal(g, frames)?;
                let (cx, cz) = to_canonical(points.len(), g.frame, gj, p[0], p[2]);
                points.push(HintPoint::at(g.frame, gj, [cx, p[1], cz]));
            }
            req.hint_points = Some(points);
            req.placement = track.map(|frame| Placement { frame, drawn });
        }
        Ok((task, req))
    }
}

/// Checks a recipe and starts its generation (seeded noise; call [`Generation::step`] until it
/// returns true, then [`Generation::finish`]).
pub fn start(m: &Model, recipe: &Recipe, inputs: &Inputs) -> Result<Generation> {
    let (task, req) = recipe.request(m, inputs)?;
    Ok(Generation::new(m, task, &req)?)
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
    pub fn from_files(
        manifest: &Manifest,
        config_json: &[u8],
        weights: &[u8],
        centroids: Option<&[u8]>,
    ) -> Result<StyleLibrary> {
        if !manifest.has_style_encoder() {
            return Err(StudioError::NoStyleEncoder { model: manifest.name.clone() });
        }
        manifest.verify(STYLE_ENCODER_CONFIG, config_json)?;
        manifest.verify(STYLE_ENCODER_FILE, weights)?;
        let encoder = load_style_encoder(config_json, weights)?;
        let dim = encoder.config().embed_dim;
        if dim != manifest.config.style_dim {
            return Err(StudioError::File {
                file: STYLE_ENCODER_CONFIG.into(),
                reason: format!("embeds into {dim} values, the model takes {}", manifest.config.style_dim),
            });
        }
        let labels = match (manifest.file(STYLE_CENTROIDS_FILE), centroids) {
            (None, _) => Vec::new(),
            (Some(_), None) => {
                return Err(StudioError::File {
                    file: STYLE_CENTROIDS_FILE.into(),
                    reason: "listed in the manifest but not given".into(),
                })
            }
            (Some(_), Some(b)) => {
                manifest.verify(STYLE_CENTROIDS_FILE, b)?;
                let c = parse_style_centroids(b, dim)?;
                if c.is_empty() {
                    return Err(StudioError::File { file: STYLE_CENTROIDS_FILE.into(), reason: "no centroids".into() });
                }
                c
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
            bad(
                "style",
                format!(
                    "unknown style label {label:?}; this model has {}",
                    if names.is_empty() { "none".into() } else { names.join(", ") }
                ),
            )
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
        Ok(style_embedding(&self.encoder, &rows)?)
    }

    /// The style input of a recipe: `None` for tasks without a style stream; the centroid of
    /// `recipe.style` when it names a label; else `clip` (the embedding of the clip named
    /// `recipe.style_clip`). `library` is `None` when the model has no style encoder
    /// ([`StudioError::NoStyleEncoder`] for a style task).
    pub fn resolve(
        library: Option<&StyleLibrary>,
        model_name: &str,
        recipe: &Recipe,
        clip: Option<&[f32]>,
    ) -> Result<Option<Vec<f32>>> {
        let task = recipe.task()?;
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
            None => Err(bad(
                "style",
                format!("the style clip {:?} is not loaded (a link cannot carry it): drop it again", recipe.style_clip),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn page_tables_describe_the_tasks_the_skeleton_and_the_camera() {
        let t = page_tables();
        assert_eq!((t.joints, t.joint_names.len(), t.fps), (22, 22, 20.0));
        let mut drawn: Vec<usize> = t.chains.iter().flatten().copied().collect();
        drawn.sort();
        drawn.dedup();
        assert_eq!(drawn, (0..22).collect::<Vec<_>>(), "the chains draw every joint");
        assert_eq!(t.path_joints["pelvis"], 0);
        assert_eq!(t.path_joints["right_wrist"], 21);
        let task = |n: &str| t.tasks.iter().find(|k| k.name == n).unwrap_or_else(|| panic!("{n}"));
        assert!(t.tasks.iter().all(|k| k.name != "reconstruction"), "not offered by the studio");
        assert!(task("inbetween").needs_current && task("inbetween").keyframes && !task("inbetween").path);
        assert!(task("masked").needs_current && task("masked").keeps_length);
        assert!(task("trajectory").path && !task("trajectory").needs_current && !task("trajectory").path_edit);
        assert!(task("text-trajectory-edit").path_edit && task("text-trajectory-edit").text);
        assert!(task("style").style && !task("style").needs_current);
        assert!(task("style-transfer").style && task("style-transfer").keeps_length);
        let json = serde_json::to_value(&t).unwrap();
        assert_eq!(json["camera"]["dist"], 5.0);
    }
}
