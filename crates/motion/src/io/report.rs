//! What the BVH importer made of a file, written once for `motionlab inspect` and the page's
//! mapping report: the file's facts (joints, channels, frame time, frames, duration), the 20 fps
//! motion's length, the rig mapping ([`MappingReport`]: which source joint or rule placed each of
//! our joints, unit, up axis, warnings), the largest spread of a bone's length over frames, and how
//! far the imported positions are from their rigid fit (the motion an exported file holds,
//! [`crate::rigid::fit_rigid`]), per joint group.

use std::fmt;

use serde::Serialize;

use crate::io::bvh::Bvh;
use crate::retarget::MappingReport;
use crate::rigid::{bone_length_spread, fit_rigid};
use crate::JointMotion;

/// The rigid fit's residual over one joint group, millimetres.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GroupResidual {
    pub group: String,
    pub mean: f32,
    pub worst: f32,
}

/// The import report of one BVH file (serialised as the page and `inspect --json` show it).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ImportReport {
    pub file: String,
    pub joints: usize,
    pub channels_per_frame: usize,
    pub frames: usize,
    pub frame_time_s: f32,
    pub fps: f32,
    pub duration_s: f64,
    pub output_frames_20fps: usize,
    /// The imported motion's frame rate (20, as the model's data).
    pub output_fps: f32,
    pub mapping: MappingReport,
    pub bone_length_sd_max_mm: f32,
    pub rigid_fit_residual_mm: Vec<GroupResidual>,
}

/// Longest file name kept in a report (the name may come from a dropped file).
const MAX_NAME_CHARS: usize = 200;

impl ImportReport {
    /// The report of `bvh` imported as `motion` with the mapping `mapping` (fits the motion once).
    pub fn new(file: &str, bvh: &Bvh, motion: &JointMotion, mapping: MappingReport) -> ImportReport {
        let fit = fit_rigid(motion);
        let rigid_fit_residual_mm = fit
            .residual
            .groups()
            .into_iter()
            .map(|(g, mean, worst)| GroupResidual { group: g.to_string(), mean: mean * 1000.0, worst: worst * 1000.0 })
            .collect();
        ImportReport {
            file: file.chars().take(MAX_NAME_CHARS).collect(),
            joints: bvh.joints.len(),
            channels_per_frame: bvh.num_channels(),
            frames: bvh.frames,
            frame_time_s: bvh.frame_time,
            fps: bvh.fps(),
            duration_s: bvh.frames as f64 * bvh.frame_time as f64,
            output_frames_20fps: motion.len(),
            output_fps: motion.fps,
            mapping,
            bone_length_sd_max_mm: bone_length_spread(motion).iter().cloned().fold(0.0f32, f32::max) * 1000.0,
            rigid_fit_residual_mm,
        }
    }
}

impl fmt::Display for ImportReport {
    /// The table `motionlab inspect` prints.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "file: {}", self.file)?;
        writeln!(f, "source joints: {} ({} channels per frame)", self.joints, self.channels_per_frame)?;
        writeln!(f, "frame time: {} s ({:.3} fps)", self.frame_time_s, self.fps)?;
        writeln!(f, "frames: {}", self.frames)?;
        writeln!(f, "duration: {:.3} s", self.duration_s)?;
        let seconds = self.output_frames_20fps as f64 / self.output_fps.max(1e-3) as f64;
        writeln!(f, "output: {} frames at {} fps ({seconds:.3} s)", self.output_frames_20fps, self.output_fps)?;
        writeln!(f)?;
        write!(f, "{}", self.mapping)?;
        writeln!(f, "bone lengths: largest standard deviation over frames {:.2} mm", self.bone_length_sd_max_mm)?;
        writeln!(f, "rigid fit residual (what an exported BVH holds against these positions):")?;
        for g in &self.rigid_fit_residual_mm {
            writeln!(f, "  {:<22} mean {:>7.2} mm, worst {:>7.2} mm", g.group, g.mean, g.worst)?;
        }
        Ok(())
    }
}
