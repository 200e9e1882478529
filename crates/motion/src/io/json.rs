//! JSON exchange of 22-joint motions for the web side:
//!
//! ```json
//! { "fps": 20, "joint_names": ["pelvis", ...], "parents": [-1, 0, 0, ...],
//!   "frames": [ [[x, y, z], ... 22 joints], ... T frames ] }
//! ```
//!
//! Positions in metres, Y up; `parents[j]` is the parent's index (`-1` for the pelvis). Import
//! checks the field types, the joint names and parents (ours, in our order), 22 joints per
//! frame and finite values, and says what and where when something is wrong. Non-finite
//! positions cannot be written in JSON: export writes them as `null`, which import refuses.

use crate::error::{MotionError, Result};
use crate::skeleton::{JOINT_NAMES, NUM_JOINTS, PARENTS};
use crate::{JointMotion, Pose, Vec3};
use serde::{Deserialize, Serialize};

const FORMAT: &str = "JSON";

#[derive(Serialize)]
struct JsonOut<'a> {
    fps: f32,
    joint_names: [&'static str; NUM_JOINTS],
    parents: [i64; NUM_JOINTS],
    frames: &'a [Pose],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonIn {
    fps: f32,
    joint_names: Vec<String>,
    parents: Vec<i64>,
    frames: Vec<Vec<Vec3>>,
}

fn our_parents() -> [i64; NUM_JOINTS] {
    std::array::from_fn(|j| if j == 0 { -1 } else { PARENTS[j] as i64 })
}

/// The motion as JSON (one line, compact).
pub fn export_json(m: &JointMotion) -> String {
    let out = JsonOut { fps: m.fps, joint_names: JOINT_NAMES, parents: our_parents(), frames: &m.poses };
    serde_json::to_string(&out).expect("a motion always serialises")
}

/// Reads a motion written by [`export_json`] (or by the web side in the same layout).
pub fn import_json(text: &str) -> Result<JointMotion> {
    let v: JsonIn = serde_json::from_str(text).map_err(|e| {
        let found = e.to_string();
        let found = match found.find(" at line ") {
            Some(i) => found[..i].to_string(),
            None => found,
        };
        MotionError::parse(FORMAT, e.line().max(1), "a motion object {fps, joint_names, parents, frames}", found)
    })?;
    if !(v.fps.is_finite() && v.fps > 0.0) {
        return Err(MotionError::invalid(FORMAT, format!("fps must be a positive number, found {}", v.fps)));
    }
    if v.joint_names.len() != NUM_JOINTS || v.joint_names.iter().zip(JOINT_NAMES).any(|(a, b)| a != b) {
        return Err(MotionError::invalid(
            FORMAT,
            format!("joint_names must be the 22 joints {:?} in that order, found {:?}", JOINT_NAMES, v.joint_names),
        ));
    }
    if v.parents[..] != our_parents()[..] {
        return Err(MotionError::invalid(
            FORMAT,
            format!("parents must be {:?}, found {:?}", our_parents(), v.parents),
        ));
    }
    let mut poses = Vec::with_capacity(v.frames.len());
    for (t, f) in v.frames.iter().enumerate() {
        if f.len() != NUM_JOINTS {
            return Err(MotionError::invalid(
                FORMAT,
                format!("frame {t} has {} joints, expected {NUM_JOINTS}", f.len()),
            ));
        }
        if let Some(j) = f.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
            return Err(MotionError::invalid(
                FORMAT,
                format!("frame {t}, joint {}: non-finite position", JOINT_NAMES[j]),
            ));
        }
        poses.push(std::array::from_fn(|j| f[j]));
    }
    Ok(JointMotion::new(v.fps, poses))
}
