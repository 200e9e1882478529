//! `motionlab prepare`: builds the prepared training set (format: docs/DATASET.md) from
//! Bandai-Namco (+ the CMU sample) or from a HumanML3D directory.

use std::path::PathBuf;
use std::sync::Mutex;

use anyhow::{bail, Context, Result};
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
    /// Cut a shard of this prepared directory instead (clips of whole pairs of every kind, then
    /// single clips evenly spaced, the same statistics and text cache) for a machine that is not
    /// sent the whole set; a checkpoint of either resumes on the other (docs/GPU.md).
    #[arg(long, conflicts_with_all = ["bandai", "humanml3d"])]
    pub shard_of: Option<PathBuf>,
    /// Size of the shard in all its files, MB (with --shard-of).
    #[arg(long, default_value_t = 60.0, requires = "shard_of")]
    pub max_mb: f64,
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

fn shard(src: &std::path::Path, a: &PrepareArgs) -> Result<()> {
    if !(a.max_mb.is_finite() && a.max_mb > 0.0) {
        bail!("--max-mb {}: must be positive", a.max_mb);
    }
    let t0 = std::time::Instant::now();
    let set = data::dataset::PreparedSet::open(src).with_context(|| format!("--shard-of {}", src.display()))?;
    let parent_cache = src.join(data::dataset::TEXT_CACHE);
    let cache = if parent_cache.exists() {
        Some(
            text::EmbeddingCache::load(&parent_cache)
                .with_context(|| format!("text cache {}", parent_cache.display()))?,
        )
    } else {
        eprintln!("note: {} has no text cache; the shard will build its own (needs the text encoder)", src.display());
        None
    };
    let max = (a.max_mb * 1e6) as u64;
    // The shard's text cache takes a share of the budget; cut again smaller until both fit.
    let mut budget = max - max / 8;
    for _ in 0..4 {
        let r = data::shard::write_shard(&set, &a.output, budget)?;
        let mut cache_bytes = 0;
        if let Some(c) = &cache {
            let shard = data::dataset::PreparedSet::open(&a.output)?;
            let path = a.output.join(data::dataset::TEXT_CACHE);
            c.subset(&shard.texts()).save(&path)?;
            cache_bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        }
        let total = r.bytes + cache_bytes;
        if total <= max {
            eprintln!(
                "shard of {}: {} of {} clips, {} of {} rows, {} pairs {:?}; {:.1} MB ({:.1} MB text cache) in {} ({:.1} s)",
                src.display(),
                r.clips,
                set.len(),
                r.rows,
                set.num_rows(),
                r.pairs,
                r.manifest.counts.pairs_by_kind,
                total as f64 / 1e6,
                cache_bytes as f64 / 1e6,
                a.output.display(),
                t0.elapsed().as_secs_f64()
            );
            return Ok(());
        }
        budget = budget.saturating_sub(total - max + max / 50);
    }
    bail!("--max-mb {}: could not fit the shard with its text cache", a.max_mb)
}

pub fn prepare(a: PrepareArgs) -> Result<()> {
    if let Some(src) = &a.shard_of {
        return shard(src, &a);
    }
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
