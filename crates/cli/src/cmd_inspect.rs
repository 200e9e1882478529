//! `motionlab inspect FILE.bvh`: what the importer makes of a BVH file — the rig mapping (source
//! joint to our joint, or "interpolated", and the rule that placed each joint), detected unit and
//! up axis, the frame that decided the geometry, what was done with frame 0, frame time, frame
//! count, duration and warnings, and how far the imported motion is from its rigid fit (the
//! motion an exported BVH holds, `motion::rigid::fit_rigid`) — without writing anything.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use motion::io::bvh::{bvh_to_motion_with, parse_bvh, FirstFrame};
use motion::io::report::ImportReport;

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
    let report = ImportReport::new(&a.file.display().to_string(), &bvh, &motion, map.report());
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}
