//! `motionlab prepare`: builds the prepared training set (format: docs/DATASET.md) from
//! Bandai-Namco (+ the CMU sample) or from a HumanML3D directory.

use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::{bail, Result};
use clap::Args;
use data::prepare::{prepare_bandai, prepare_humanml3d, PrepareOptions, Progress};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Args)]
pub struct PrepareArgs {
    /// Bandai-Namco input: the shared folder (with unpack.sh; unpacked into OUT/.unpacked), an
    /// unpack.sh destination (with dataset/Bandai-Namco-Research-Motiondataset-N/), or one dataset
    /// directory (cfg/ + data/).
    #[arg(long, conflicts_with = "humanml3d")]
    pub bandai: Option<PathBuf>,
    /// CMU ASF/AMC sample (descriptions.tsv + subjects/), added to the Bandai-Namco clips.
    #[arg(long, requires = "bandai")]
    pub cmu: Option<PathBuf>,
    /// A directory in the HumanML3D layout (new_joint_vecs/, texts/, train/val/test.txt).
    #[arg(long)]
    pub humanml3d: Option<PathBuf>,
    /// Output directory.
    #[arg(short, long)]
    pub output: PathBuf,
    /// HumanML3D input: keep its Mean.npy/Std.npy instead of recomputing them on the train split.
    #[arg(long, requires = "humanml3d")]
    pub keep_stats: bool,
    /// Shortest clip kept, in feature rows at 20 fps.
    #[arg(long, default_value_t = 40)]
    pub min_frames: usize,
    /// Longest clip stored (longer takes are cut into windows), in feature rows.
    #[arg(long, default_value_t = 196)]
    pub max_frames: usize,
    /// Rows between the starts of consecutive windows of a long take.
    #[arg(long, default_value_t = 98)]
    pub stride: usize,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Do not add the retimed (ER) copies.
    #[arg(long)]
    pub no_retime: bool,
}

/// An indicatif bar on stderr, one per stage.
struct Bar {
    bar: Mutex<Option<ProgressBar>>,
}

impl Progress for Bar {
    fn stage(&self, name: &str, total: u64) {
        let mut b = self.bar.lock().unwrap();
        if let Some(old) = b.take() {
            old.finish();
        }
        let pb = if total > 0 {
            let pb = ProgressBar::new(total);
            pb.set_style(
                ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
                    .unwrap()
                    .progress_chars("=> "),
            );
            pb
        } else {
            let pb = ProgressBar::new_spinner();
            pb.enable_steady_tick(std::time::Duration::from_millis(200));
            pb
        };
        pb.set_message(name.to_string());
        *b = Some(pb);
    }
    fn inc(&self, n: u64) {
        if let Some(b) = self.bar.lock().unwrap().as_ref() {
            b.inc(n);
        }
    }
    fn note(&self, msg: &str) {
        match self.bar.lock().unwrap().as_ref() {
            Some(b) => b.println(msg),
            None => eprintln!("{msg}"),
        }
    }
}

impl Bar {
    fn done(&self) {
        if let Some(b) = self.bar.lock().unwrap().take() {
            b.finish_and_clear();
        }
    }
}

pub fn prepare(a: PrepareArgs) -> Result<()> {
    let opts = PrepareOptions {
        min_rows: a.min_frames,
        max_rows: a.max_frames,
        stride: a.stride,
        threads: a.threads,
        retime: !a.no_retime,
        keep_stats: a.keep_stats,
        unpack_dir: None,
    };
    if opts.min_rows < 2 || opts.max_rows < opts.min_rows {
        bail!("--min-frames {} and --max-frames {} must satisfy 2 <= min <= max", opts.min_rows, opts.max_rows);
    }
    let bar = Bar { bar: Mutex::new(None) };
    let report = match (&a.bandai, &a.humanml3d) {
        (Some(b), None) => prepare_bandai(b, a.cmu.as_deref(), &a.output, &opts, &bar),
        (None, Some(h)) => prepare_humanml3d(h, &a.output, &opts, &bar),
        _ => {
            bar.done();
            bail!("give exactly one input: --bandai DIR [--cmu DIR] or --humanml3d DIR");
        }
    };
    bar.done();
    let report = report?;
    let m = &report.manifest;
    for s in &m.skipped {
        eprintln!("skipped {}: {}", s.id, s.reason);
    }
    let c = &m.counts;
    let bytes: u64 = m.files.values().map(|f| f.bytes).sum();
    eprintln!(
        "{} clips ({} retimed), {} rows, {} pairs {:?}; single clips per split {:?}, takes per split {:?}; {} skipped; {:.1} MB in {} ({:.1} s)",
        c.clips,
        c.retimed_clips,
        c.rows,
        c.pairs,
        c.pairs_by_kind,
        c.clips_by_split,
        c.takes_by_split,
        m.skipped.len(),
        bytes as f64 / 1e6,
        a.output.display(),
        report.seconds
    );
    Ok(())
}
