//! `motionlab inspect FILE.bvh`: what the importer makes of a BVH file — the rig mapping (source
//! joint to our joint, or "interpolated", and the rule that placed each joint), detected unit and
//! up axis, the frame that decided the geometry, what was done with frame 0, frame time, frame
//! count, duration and warnings, and how far the imported motion is from its rigid fit (the
//! motion an exported BVH holds, `motion::rigid::fit_rigid`) — without writing anything.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use motion::io::bvh::{bvh_to_motion_with, parse_bvh, FirstFrame};

/// What to do with the file's frame 0.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum FirstFrameArg {
    /// Skip it only when it is clearly a reference frame (the rig's rest pose, every rotation
    /// channel zero, that does not continue into frame 1).
    Auto,
    /// Always keep it.
    Keep,
    /// Always skip it (a T-pose or other reference frame).
    Skip,
}

#[derive(Args)]
pub struct InspectArgs {
    /// A BVH file.
    pub file: PathBuf,
    /// Print the report as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Frame 0: auto (skip only a clear reference frame), keep, or skip.
    #[arg(long, value_enum, default_value = "auto")]
    pub first_frame: FirstFrameArg,
}

pub fn run(a: InspectArgs) -> Result<()> {
    let text = std::fs::read_to_string(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    let bvh = parse_bvh(&text).with_context(|| format!("{}", a.file.display()))?;
    let first = match a.first_frame {
        FirstFrameArg::Auto => FirstFrame::Auto,
        FirstFrameArg::Keep => FirstFrame::Keep,
        FirstFrameArg::Skip => FirstFrame::Skip,
    };
    let (motion, map) = bvh_to_motion_with(&bvh, first).with_context(|| format!("{}", a.file.display()))?;
    let report = map.report();
    let duration = bvh.frames as f64 * bvh.frame_time as f64;
    let fit = motion::rigid::fit_rigid(&motion);
    let groups = fit.residual.groups();
    let spread_mm = motion::rigid::bone_length_spread(&motion).iter().cloned().fold(0.0f32, f32::max) * 1000.0;
    if a.json {
        let v = serde_json::json!({
            "file": a.file.display().to_string(),
            "joints": bvh.joints.len(),
            "channels_per_frame": bvh.num_channels(),
            "frames": bvh.frames,
            "frame_time_s": bvh.frame_time,
            "fps": bvh.fps(),
            "duration_s": duration,
            "output_frames_20fps": motion.len(),
            "mapping": report,
            "bone_length_sd_max_mm": spread_mm,
            "rigid_fit_residual_mm": groups.iter().map(|(g, mean, worst)| serde_json::json!({
                "group": g, "mean": mean * 1000.0, "worst": worst * 1000.0,
            })).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("file: {}", a.file.display());
    println!("source joints: {} ({} channels per frame)", bvh.joints.len(), bvh.num_channels());
    println!("frame time: {} s ({:.3} fps)", bvh.frame_time, bvh.fps());
    println!("frames: {}", bvh.frames);
    println!("duration: {duration:.3} s");
    println!("output: {} frames at {} fps ({:.3} s)", motion.len(), motion.fps, motion.duration_s());
    println!();
    print!("{report}");
    println!("bone lengths: largest standard deviation over frames {spread_mm:.2} mm");
    println!("rigid fit residual (what an exported BVH holds against these positions):");
    for (g, mean, worst) in groups {
        println!("  {g:<22} mean {:>7.2} mm, worst {:>7.2} mm", mean * 1000.0, worst * 1000.0);
    }
    Ok(())
}
