//! Exports a randomly initialised model as a web model directory without building the CLI:
//! `cargo run -p studio --example export_web -- mft-tiny web/models/test-tiny [SHARED_DIR]`.

use std::path::PathBuf;

use studio::export::{export_web, ExportOptions, WeightsSource};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let config = args.get(1).cloned().unwrap_or_else(|| "mft-tiny".into());
    let out = PathBuf::from(args.get(2).cloned().unwrap_or_else(|| "web/models/test-tiny".into()));
    let shared = PathBuf::from(
        args.get(3).cloned().unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared").into()),
    );
    let dir = shared.join("bandai-namco/dataset-1/data");
    let mut bvh: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|r| {
            r.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.extension().is_some_and(|x| x == "bvh")).collect()
        })
        .unwrap_or_default();
    bvh.sort();
    bvh.truncate(8);
    let t0 = std::time::Instant::now();
    match export_web(&ExportOptions {
        weights: WeightsSource::Random { config, seed: 0 },
        minilm: text::weights::default_dir(),
        stats_bvh: bvh,
        out: out.clone(),
    }) {
        Ok(m) => println!(
            "wrote {} ({} bytes in {} files, {:.1} s)",
            out.display(),
            m.total_bytes(),
            m.files.len(),
            t0.elapsed().as_secs_f64()
        ),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
