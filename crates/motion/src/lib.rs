//! `motion`: the motion core. Owns the 22-joint HumanML3D skeleton, the 263-d feature
//! representation (extraction, recovery, normalisation), mirroring and resampling, and the
//! motion file formats (BVH, ASF/AMC, NPY, JSON) with mapping of source rigs onto the 22 joints.
//!
//! It must not know about models, tensors, training or browsers: it is plain Rust with no
//! ML dependencies, and it builds for `wasm32-unknown-unknown`.

pub mod constraints;
pub mod error;
pub mod features;
pub mod footlock;
pub mod io;
pub mod mirror;
pub mod pathwarp;
pub mod quat;
pub mod resample;
pub mod retarget;
pub mod rigid;
pub mod skeleton;

pub use error::{MotionError, Result};
pub use quat::{Quat, Vec3};
pub use skeleton::{Pose, NUM_JOINTS};

/// The frame rate of every 22-joint motion and feature sequence.
pub const FPS: f32 = 20.0;

/// Global positions of the 22 joints over time: metres, Y up, `fps` frames per second.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointMotion {
    pub fps: f32,
    pub poses: Vec<Pose>,
}

impl JointMotion {
    pub fn new(fps: f32, poses: Vec<Pose>) -> Self {
        JointMotion { fps, poses }
    }
    pub fn len(&self) -> usize {
        self.poses.len()
    }
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }
    pub fn duration_s(&self) -> f32 {
        self.poses.len() as f32 / self.fps
    }
}
