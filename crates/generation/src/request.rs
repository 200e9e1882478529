//! What to generate: [`Request`], the CLI's parsers for its parts, and the frame limits.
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

use motion::constraints::JointTarget;
use motion::features::FeatureRow;
use motion::skeleton::JOINT_NAMES;
use motion::{Pose, NUM_JOINTS};

use crate::frame::TrackFrame;
use crate::{GenerationError, Result};

/// Shortest and longest target (feature frames at 20 fps): 2 to 9.8 s.
pub const MIN_FRAMES: usize = 40;
pub const MAX_FRAMES: usize = 196;

/// One controlled point of a hint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HintPoint {
    pub frame: usize,
    pub joint: usize,
    pub position: [f32; 3],
    /// The height is a placeholder (a point of a path drawn on the floor): it conditions the
    /// model, and hint projection moves only x and z. False for a point placed in space (a hint
    /// file, a joint dragged in the studio): all three coordinates are the target.
    pub floor: bool,
}

impl HintPoint {
    /// A point placed in space: all three coordinates are the target.
    pub fn at(frame: usize, joint: usize, position: [f32; 3]) -> Self {
        HintPoint { frame, joint, position, floor: false }
    }

    /// A point of a floor path: x and z are the target, the height only a placeholder.
    pub fn on_floor(frame: usize, joint: usize, position: [f32; 3]) -> Self {
        HintPoint { frame, joint, position, floor: true }
    }
}

/// Path edits drawn over a motion in its own frame: where its canonical frame lies, and the
/// hint points of joints other than the pelvis as drawn, `(index into hint_points, x, z)`. Their
/// canonical positions depend on the estimate's pelvis on that frame (the root track is scaled
/// when placed back, the body is not), so they are resolved against each estimate before it is
/// projected. The result is placed back into the drawn frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    pub frame: TrackFrame,
    pub drawn: Vec<(usize, f32, f32)>,
}

/// Frames a path may leave free at either end and still count as one over the whole clip
/// (the page's sketch gives a point every few frames).
const PATH_SPAN_SLACK: usize = 8;

/// The caption whose motion walks a pelvis path drawn without a text ([`PathMode::Warp`];
/// [`Request::path_text_tokens`] holds its encoding).
pub const PATH_WALK_TEXT: &str = "a person walks";

/// How a trajectory generation follows a path drawn for the pelvis alone.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PathMode {
    /// The model follows the hint (with hint projection when asked): the paper's setting.
    #[default]
    Model,
    /// A motion is generated from the text alone and its root carried along the path
    /// ([`motion::pathwarp`]): it steps by construction. Needs a pelvis-only path and a text
    /// ([`Request::text_tokens`], or [`Request::path_text_tokens`] for the task without text).
    Warp,
    /// `Warp` where it applies (a pelvis-only path over the whole clip, a text to walk it with,
    /// hint projection on), else `Model`: what the CLI and the studio use, because it measures better
    /// (RESULTS.md "Sketched paths") until the model's own gait wins.
    Auto,
}

impl std::str::FromStr for PathMode {
    type Err = GenerationError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "model" => Ok(PathMode::Model),
            "warp" => Ok(PathMode::Warp),
            "auto" => Ok(PathMode::Auto),
            other => Err(GenerationError::input("path mode", format!("{other:?}: expected auto, model or warp"))),
        }
    }
}

/// The inputs of one generation. Which are needed depends on the task; [`crate::Generation::new`]
/// checks them against it (present when needed, absent when not, in range).
#[derive(Clone, Debug, Default)]
pub struct Request {
    /// Token states (L × 384, row-major) and L, when the task uses text.
    pub text_tokens: Option<(Vec<f32>, usize)>,
    /// Source motion as raw (denormalised) feature rows, for the tasks with a source stream.
    pub source: Option<Vec<FeatureRow>>,
    /// Source frames `[start, end)` to regenerate (masked reconstruction): zeroed and masked out
    /// of the source stream. `None`: the whole source is the condition.
    pub source_range: Option<(usize, usize)>,
    /// Controlled points (trajectory tasks; in-betweening too, next to its keyframes).
    pub hint_points: Option<Vec<HintPoint>>,
    /// Keyframe frames (in-between tasks); poses come from `keyframe_poses`.
    pub keyframes: Option<Vec<usize>>,
    /// Poses the keyframes take their positions from (one per target frame at least up to the
    /// last keyframe), in the model's canonical frame.
    pub keyframe_poses: Option<Vec<Pose>>,
    /// Style embedding (the model's style_dim values).
    pub style: Option<Vec<f32>>,
    pub frames: usize,
    pub steps: usize,
    /// Guidance scales: one (λ_C, or both for edits) or two (λ_S, λ_C); `None`: the task's
    /// default (`data::Task::default_cfg`).
    pub guidance: Option<Vec<f64>>,
    pub seed: u64,
    /// Hint projection: after every Euler step, move the denoised estimate onto the hint's
    /// points and keyframes ([`motion::constraints`]), so the result meets them exactly. Off,
    /// the hint only conditions the model (the paper's setting).
    pub hint_projection: bool,
    /// Foot locking after sampling ([`motion::footlock`]): planted feet are held still, legs
    /// with a hinted knee, ankle or toe near the contact excepted.
    pub foot_lock: bool,
    /// Path edits: the drawn frame (see [`Placement`]).
    pub placement: Option<Placement>,
    /// How a pelvis-only path is followed (trajectory tasks).
    pub path_mode: PathMode,
    /// Token states of the caption that walks a warped path when the task has no text
    /// (the CLI and the studio encode "a person walks"); unused otherwise.
    pub path_text_tokens: Option<(Vec<f32>, usize)>,
}

impl Request {
    /// The floor path (x, z per frame) this request's path mode warps a motion onto, or `None`
    /// when the model follows the hint. `Warp` on a request it cannot apply to is an error.
    pub fn warp_path(&self, task: data::task::Task) -> Result<Option<Vec<[f32; 2]>>> {
        use data::task::Task;
        let bad = |m: String| Err(GenerationError::input("path mode", m));
        let path_task = matches!(task, Task::Trajectory | Task::TextTrajectory);
        let points = self.hint_points.as_deref().unwrap_or(&[]);
        // A floor path mixed with points placed in space (a joint dragged in the studio) is the
        // model's to follow: a warp would keep only the path.
        let mixed = points.iter().any(|p| p.floor) && points.iter().any(|p| !p.floor);
        let pelvis_only = !points.is_empty() && points.iter().all(|p| p.joint == 0) && !mixed;
        // Auto warps a path over the whole clip only: a path over a window leaves the rest of
        // the motion to the model, which a warp would freeze.
        let (first, last) = points.iter().fold((usize::MAX, 0), |(a, b), p| (a.min(p.frame), b.max(p.frame)));
        let whole_clip = first <= PATH_SPAN_SLACK && last + PATH_SPAN_SLACK + 1 >= self.frames;
        let text =
            if task == Task::TextTrajectory { self.text_tokens.is_some() } else { self.path_text_tokens.is_some() };
        match self.path_mode {
            PathMode::Model => return Ok(None),
            PathMode::Auto
                if !(path_task
                    && pelvis_only
                    && whole_clip
                    && text
                    && self.hint_projection
                    && self.placement.is_none()) =>
            {
                return Ok(None)
            }
            PathMode::Warp if !path_task => {
                return bad(format!("a path is warped for the trajectory tasks, not {task}"))
            }
            PathMode::Warp if !pelvis_only => {
                return bad("warping follows a pelvis path; this hint controls other joints (use the model)".into())
            }
            PathMode::Warp if !text => return bad("warping needs a text to walk the path with".into()),
            PathMode::Warp if self.placement.is_some() => {
                return bad("a path edit keeps its source motion; it is not warped".into())
            }
            _ => {}
        }
        if let Some(p) = points.iter().find(|p| p.frame >= self.frames || p.position.iter().any(|v| !v.is_finite())) {
            return bad(format!(
                "the path point on frame {} at {:?} is outside the clip (frames 0..{}) or not finite",
                p.frame, p.position, self.frames
            ));
        }
        // The representation starts the root at the origin (as hint projection, which can only
        // set a frame-0 pelvis target's height): the path leaves from there.
        let mut floor: Vec<(usize, f32, f32)> = vec![(0, 0.0, 0.0)];
        floor.extend(points.iter().filter(|p| p.frame > 0).map(|p| (p.frame, p.position[0], p.position[2])));
        Ok(motion::pathwarp::dense_path(&floor, self.frames))
    }

    /// The hint's controlled points and keyframe poses as joint targets.
    pub fn joint_targets(&self) -> Vec<JointTarget> {
        let mut out: Vec<JointTarget> = self
            .hint_points
            .iter()
            .flatten()
            .map(|p| JointTarget { frame: p.frame, joint: p.joint, position: p.position, height: !p.floor })
            .collect();
        if let (Some(keys), Some(poses)) = (&self.keyframes, &self.keyframe_poses) {
            for &k in keys.iter().filter(|&&k| k < poses.len()) {
                out.extend((0..NUM_JOINTS).map(|j| JointTarget::at(k, j, poses[k][j])));
            }
        }
        out
    }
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
    let bad = |m: String| GenerationError::input("hint", m);
    if frames == 0 {
        return Err(bad("a clip of 0 frames has no frame to place a point on".into()));
    }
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
        .ok_or_else(|| {
            bad(format!(
                "point {i}: joint {} is not an index 0..21 or a joint name ({})",
                p.joint,
                JOINT_NAMES.join(", ")
            ))
        })?;
        if p.frame >= frames {
            return Err(bad(format!("point {i}: frame {} is outside the clip (frames 0..{})", p.frame, frames - 1)));
        }
        if p.position.iter().any(|v| !v.is_finite() || v.abs() > 1000.0) {
            return Err(bad(format!("point {i}: position {:?} is not a finite position within 1 km", p.position)));
        }
        out.push(HintPoint::at(p.frame, joint, p.position));
    }
    Ok(out)
}

/// Parses `--keyframes`: comma-separated 0-based frames.
pub fn parse_keyframes(s: &str) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        out.push(
            part.parse::<usize>()
                .map_err(|_| GenerationError::input("keyframes", format!("{part:?} is not a frame number")))?,
        );
    }
    if out.is_empty() {
        return Err(GenerationError::input("keyframes", "no frames given"));
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// Parses `--range START-END`: the source frames `[START, END)` to regenerate (masked
/// reconstruction), END > START. Whether they lie inside the source is checked with the request.
pub fn parse_range(s: &str) -> Result<(usize, usize)> {
    let bad = || GenerationError::input("range", format!("{s:?}: expected START-END, e.g. 20-60 (frames at 20 fps)"));
    let (a, b) = s.split_once('-').ok_or_else(bad)?;
    let (a, b) = (a.trim().parse::<usize>().map_err(|_| bad())?, b.trim().parse::<usize>().map_err(|_| bad())?);
    if b <= a {
        return Err(GenerationError::input("range", format!("{s:?}: the end must come after the start")));
    }
    Ok((a, b))
}

/// Parses `--guidance S[,S]`.
pub fn parse_guidance(s: &str) -> Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| {
            p.trim().parse::<f64>().map_err(|_| GenerationError::input("guidance", format!("{p:?} is not a number")))
        })
        .collect::<Result<_>>()?;
    if v.is_empty() || v.len() > 2 || v.iter().any(|x| !x.is_finite() || x.abs() > 100.0) {
        return Err(GenerationError::input("guidance", format!("{s:?}: give one or two finite scales")));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hint_for_no_frames_is_an_error() {
        // Found with the `hint` fuzz target (whose build has overflow checks) on a 0-frame input:
        // `frames - 1` in the error message overflowed (a panic in debug builds, a bogus
        // "frames 0..18446744073709551615" in release ones).
        let hint = r#"{"points":[{"frame":0,"joint":0,"position":[0,0,0]}]}"#;
        let e = parse_hint_json(hint, 0).unwrap_err();
        assert!(matches!(e, GenerationError::Input { what: "hint", .. }), "{e}");
        assert!(e.to_string().contains("0 frames"), "{e}");
        assert_eq!(parse_hint_json(hint, 1).unwrap(), vec![HintPoint::at(0, 0, [0.0; 3])]);
    }

    #[test]
    fn ranges_parse_and_refuse_what_is_not_one() {
        assert_eq!(parse_range("20-60").unwrap(), (20, 60));
        assert_eq!(parse_range(" 0 - 5 ").unwrap(), (0, 5));
        for bad in ["", "20", "60-20", "5-5", "a-9", "-3", "3-"] {
            let e = parse_range(bad).unwrap_err().to_string();
            assert!(e.contains("range"), "{bad:?}: {e}");
        }
    }
}
