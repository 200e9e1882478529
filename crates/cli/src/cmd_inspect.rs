//! `motionlab inspect FILE.bvh`: what the importer makes of a BVH file — the rig mapping (source
//! joint to our joint, or "interpolated"), detected unit and up axis, frame time, frame count,
//! duration and warnings — without writing anything.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use motion::io::bvh::{bvh_to_motion, parse_bvh};

#[derive(Args)]
pub struct InspectArgs {
    /// A BVH file.
    pub file: PathBuf,
    /// Print the report as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: InspectArgs) -> Result<()> {
    let text = std::fs::read_to_string(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    let bvh = parse_bvh(&text).with_context(|| format!("{}", a.file.display()))?;
    let (motion, map) = bvh_to_motion(&bvh).with_context(|| format!("{}", a.file.display()))?;
    let report = map.report();
    let duration = bvh.frames as f64 * bvh.frame_time as f64;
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
    Ok(())
}
