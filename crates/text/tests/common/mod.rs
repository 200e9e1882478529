//! Shared helpers of the text crate's tests: the installed encoder, the reference values.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use text::{weights, TextEncoder};

/// The installed encoder folder: `$MOTIONLAB_TEXT_ENCODER` or `<workspace>/.cache/minilm`.
/// Panics with what to run when it is not there: these tests must not pass without weights.
pub fn encoder_dir() -> PathBuf {
    let dir = weights::default_dir();
    for f in [weights::MODEL_F32, weights::MODEL_F16, weights::TOKENIZER, weights::CONFIG, weights::MANIFEST] {
        if !dir.join(f).is_file() {
            panic!(
                "text encoder not installed: {} is missing. Run `cargo run -p cli --release -- text-encoder` \
                 (`motionlab text-encoder`) first, or set MOTIONLAB_TEXT_ENCODER to an installed folder.",
                dir.join(f).display()
            );
        }
    }
    dir
}

/// The pinned wheel as `motionlab text-encoder` leaves it; panics with what to run when absent.
pub fn wheel_path() -> PathBuf {
    let p = weights::default_wheel_dir().join(weights::WHEEL_FILE);
    if !p.is_file() {
        panic!(
            "{} is missing. Run `cargo run -p cli --release -- text-encoder` (`motionlab text-encoder`), \
             which downloads it with pip.",
            p.display()
        );
    }
    p
}

/// One f32 encoder per test binary.
pub fn encoder() -> &'static TextEncoder {
    static ENC: OnceLock<TextEncoder> = OnceLock::new();
    ENC.get_or_init(|| TextEncoder::load(&encoder_dir()).expect("loading the installed text encoder"))
}

/// A fresh scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("text-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub struct Reference {
    pub text: String,
    pub ids: Vec<u32>,
    pub norm: f64,
    pub embedding: Vec<f64>,
}

/// The float64 numpy references (shared/design/minilm_reference.json).
pub fn references() -> Vec<Reference> {
    let path = testdata::shared_path("design/minilm_reference.json");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    let out: Vec<Reference> = v["sentences"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| Reference {
            text: s["text"].as_str().unwrap().to_string(),
            ids: s["ids"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as u32).collect(),
            norm: s["norm_before_normalisation"].as_f64().unwrap(),
            embedding: s["embedding"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect(),
        })
        .collect();
    assert_eq!(out.len(), 3, "{}: expected 3 reference sentences", path.display());
    out
}

pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

pub fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum();
    let na: f64 = a.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    let nb: f64 = b.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt();
    dot / (na * nb)
}
