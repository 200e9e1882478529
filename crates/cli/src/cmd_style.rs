//! `motionlab train-style`: trains the style encoder (DESIGN G3) on the style labels of a
//! prepared data directory and writes its weights, config, per-label centroids and an accuracy
//! report (see `train::style`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use clap::Args;
use data::dataset::PreparedSet;
use mft::StyleEncoderConfig;
use train::set::TrainSet;
use train::style::{train_style, StyleTrainOptions, CENTROIDS_FILE, REPORT_FILE};

#[derive(Args, Debug)]
pub struct TrainStyleArgs {
    /// Prepared data directory (output of `motionlab prepare`).
    #[arg(long)]
    pub data: PathBuf,
    /// Output directory (style_encoder.safetensors/.json, style_centroids.safetensors,
    /// report.json, losses.csv).
    #[arg(short = 'o', long = "out")]
    pub out: PathBuf,
    /// Encoder size: style-s (2 layers, d 128; the default), style-design (DESIGN G3's 4 x 256),
    /// style-tiny, or a JSON config file.
    #[arg(long, default_value = "style-s")]
    pub config: String,
    /// Optimiser steps (the learning-rate schedule's length).
    #[arg(long, default_value_t = 600)]
    pub steps: u64,
    /// Stop after this many minutes even if steps remain.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Styles per batch (distinct labels, drawn uniformly).
    #[arg(long, default_value_t = 16)]
    pub styles_per_batch: usize,
    /// Clips per style in a batch.
    #[arg(long, default_value_t = 4)]
    pub per_style: usize,
    /// Shortest random crop, frames.
    #[arg(long, default_value_t = 40)]
    pub crop_min: usize,
    /// Longest random crop, frames.
    #[arg(long, default_value_t = 120)]
    pub crop_max: usize,
    /// Peak AdamW learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Seed of the initial weights and of every batch.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Steps between validation accuracies of the classification head (0: never).
    #[arg(long, default_value_t = 100)]
    pub eval_every: u64,
    /// Overwrite an existing encoder in the output directory.
    #[arg(long)]
    pub force: bool,
}

fn resolve(spec: &str) -> Result<StyleEncoderConfig> {
    if StyleEncoderConfig::NAMES.contains(&spec) {
        return Ok(StyleEncoderConfig::named(spec)?);
    }
    let p = std::path::Path::new(spec);
    if !p.is_file() {
        bail!("--config {spec:?}: neither a named config ({}) nor a JSON file", StyleEncoderConfig::NAMES.join(", "));
    }
    let s = std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
    StyleEncoderConfig::from_json(&s).with_context(|| p.display().to_string())
}

pub fn run(a: TrainStyleArgs) -> Result<()> {
    let config = resolve(&a.config)?;
    if let Some(m) = a.minutes {
        if !(m.is_finite() && m > 0.0) {
            bail!("--minutes {m}: must be positive");
        }
    }
    if !a.force && a.out.join(train::checkpoint::STYLE_WEIGHTS_FILE).exists() {
        bail!("{} already holds a style encoder; pass --force to overwrite it", a.out.display());
    }
    let opts = StyleTrainOptions {
        config,
        steps: a.steps,
        max_minutes: a.minutes,
        styles_per_batch: a.styles_per_batch,
        per_style: a.per_style,
        crop_min: a.crop_min,
        crop_max: a.crop_max,
        lr: a.lr,
        seed: a.seed,
        eval_every: a.eval_every,
        ..Default::default()
    };
    let prepared =
        PreparedSet::open(&a.data).with_context(|| format!("cannot open prepared data {}", a.data.display()))?;
    let names = prepared.manifest.vocab.styles.clone();
    let p = TrainSet::from_prepared(&prepared)?;
    drop(prepared);
    let labelled = |sel: &[usize]| sel.iter().filter(|&&i| p.set.clips[i].style.is_some()).count();
    eprintln!(
        "training style encoder {} ({} parameters) on {} labelled train clips ({} styles), {} x {} per batch, {} steps",
        a.config,
        opts.config.parameter_count(),
        labelled(&p.train.clips),
        names.len(),
        opts.styles_per_batch,
        opts.per_style,
        opts.steps
    );
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || {
            if stop.swap(true, Ordering::SeqCst) {
                std::process::exit(130);
            }
            eprintln!("\nCtrl-C: finishing this step, then scoring and saving (Ctrl-C again to abort)");
        })
        .context("cannot install the Ctrl-C handler")?;
    }
    let r = train_style(&p.set, &names, &p.train.clips, &p.val.clips, &p.test.clips, &opts, &a.out, &stop)?;
    println!(
        "{} steps in {:.1} s ({:.1} samples/s), scoring {:.1} s; final supcon {:.3}, ce {:.3}",
        r.steps_done, r.train_seconds, r.samples_per_s, r.eval_seconds, r.final_contrastive, r.final_cross_entropy
    );
    for (name, s) in [("train", &r.train), ("val", &r.val), ("test", &r.test)] {
        println!(
            "  {name:5}: {} clips, nearest centroid {:.1} % (label-balanced {:.1} %), nearest clip {:.1} %",
            s.clips,
            100.0 * s.nearest_centroid,
            100.0 * s.nearest_centroid_balanced,
            100.0 * s.nearest_neighbour
        );
    }
    println!("wrote {} ({}, {})", a.out.display(), CENTROIDS_FILE, REPORT_FILE);
    Ok(())
}
