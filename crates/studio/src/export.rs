//! Writing a web model directory (native only): `manifest.json`, `mft.quant.safetensors` (compact),
//! `stats.safetensors`, `instructions.safetensors` (precomputed so the page never encodes task
//! instructions) and `minilm/` (compact weights, `tokenizer.json`, `config.json`); when the
//! checkpoint has a style encoder (`motionlab train --style-encoder`), also
//! `style_encoder.safetensors` (f16), `style_encoder.json` and, when present,
//! `style_centroids.safetensors` (per style label, for picking a style by name).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use data::task::Task;
use mft::{Mft, MftConfig};
use motion::features::{self, ExtractMode, FeatureRow, JointStats, Stats, FEATURE_DIM};
use motion::{Pose, NUM_JOINTS};

use crate::engine::*;

/// Where the MFT weights come from.
pub enum WeightsSource {
    /// A checkpoint directory (`config.json`, `model.safetensors`, optionally `stats.safetensors`
    /// and `instructions.safetensors` as the trainer writes them).
    Checkpoint(PathBuf),
    /// A randomly initialised model of a named config (for testing the page before training).
    Random { config: String, seed: u64 },
}

/// Options of [`export_web`].
pub struct ExportOptions {
    pub weights: WeightsSource,
    /// Installed MiniLM directory (`model.quant.safetensors`, `tokenizer.json`, `config.json`).
    pub minilm: PathBuf,
    /// BVH files to compute normalisation statistics from when the checkpoint has none.
    pub stats_bvh: Vec<PathBuf>,
    pub out: PathBuf,
}

fn io(path: &Path, e: std::io::Error) -> StudioError {
    StudioError::File { file: path.display().to_string(), reason: e.to_string() }
}

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| io(path, e))
}

fn save_tensors(map: &HashMap<String, Tensor>) -> Result<Vec<u8>> {
    let mut v: Vec<(&String, &Tensor)> = map.iter().collect();
    v.sort_by(|a, b| a.0.cmp(b.0));
    safetensors::tensor::serialize(v, None)
        .map_err(|e| StudioError::File { file: "safetensors".into(), reason: e.to_string() })
}

/// Normalisation statistics from BVH clips (HumanML3D extraction; joint statistics over the
/// canonicalised joints).
pub fn stats_from_bvh(files: &[PathBuf]) -> Result<Vec<u8>> {
    let mut rows: Vec<Vec<FeatureRow>> = Vec::new();
    let mut joints: Vec<Vec<Pose>> = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(f).map_err(|e| io(f, e))?;
        let m = motion::io::bvh::import_bvh(&text)?;
        let (r, j) = features::process(&m.poses, ExtractMode::Hml3d)?;
        rows.push(r);
        joints.push(j);
    }
    if rows.is_empty() {
        return Err(bad_input("stats", "no BVH files to compute statistics from"));
    }
    let stats = Stats::from_features(&rows.iter().map(|r| r.as_slice()).collect::<Vec<_>>())?;
    let js = JointStats::from_joints(&joints.iter().map(|r| r.as_slice()).collect::<Vec<_>>())?;
    let dev = Device::Cpu;
    let flat = |a: &[[f32; 3]; NUM_JOINTS]| a.iter().flatten().copied().collect::<Vec<f32>>();
    let map = HashMap::from([
        ("mean".to_string(), Tensor::from_vec(stats.mean.clone(), FEATURE_DIM, &dev)?),
        ("std".to_string(), Tensor::from_vec(stats.std.clone(), FEATURE_DIM, &dev)?),
        ("joint_mean".to_string(), Tensor::from_vec(flat(&js.mean), (NUM_JOINTS, 3), &dev)?),
        ("joint_std".to_string(), Tensor::from_vec(flat(&js.std), (NUM_JOINTS, 3), &dev)?),
    ]);
    save_tensors(&map)
}

fn bad_input(what: &'static str, m: &str) -> StudioError {
    StudioError::Input { what, message: m.into() }
}

/// The instruction vector of every task, encoded with the MiniLM in `minilm` (f16 weights, as
/// the page would).
pub fn encode_instructions(minilm: &Path) -> Result<Vec<u8>> {
    let enc = text::TextEncoder::load_f16(minilm)
        .map_err(|e| StudioError::File { file: minilm.display().to_string(), reason: e.to_string() })?;
    let dev = Device::Cpu;
    let mut map = HashMap::new();
    for t in Task::ALL {
        let e = enc
            .encode(t.instruction())
            .map_err(|e| StudioError::File { file: minilm.display().to_string(), reason: e.to_string() })?;
        map.insert(t.cli_name().to_string(), Tensor::from_vec(e.sentence, TEXT_DIM, &dev)?);
    }
    save_tensors(&map)
}

/// The style encoder files of a checkpoint for the web directory, checked by loading them:
/// weights in the compact format (int8 matrices), config, and centroids when the checkpoint has them. None when the
/// checkpoint has no style encoder.
pub fn style_files(ckpt: &Path) -> Result<Vec<(String, Vec<u8>)>> {
    let (w, c) = (ckpt.join(STYLE_ENCODER_FILE), ckpt.join(STYLE_ENCODER_CONFIG));
    if !(w.is_file() && c.is_file()) {
        return Ok(Vec::new());
    }
    let (weights, config) = (read(&w)?, read(&c)?);
    let weights = quant::widen(weights, safetensors::tensor::Dtype::F32, STYLE_ENCODER_FILE)
        .map_err(|e| StudioError::File { file: w.display().to_string(), reason: e.to_string() })?;
    let compact = mft::checkpoint::compact_weights(&weights)?;
    let enc = load_style_encoder(&config, &compact)?;
    let mut out = vec![(STYLE_ENCODER_FILE.to_string(), compact), (STYLE_ENCODER_CONFIG.to_string(), config)];
    let cp = ckpt.join(STYLE_CENTROIDS_FILE);
    if cp.is_file() {
        let cents = read(&cp)?;
        parse_style_centroids(&cents, enc.config().embed_dim)?;
        out.push((STYLE_CENTROIDS_FILE.to_string(), cents));
    }
    Ok(out)
}

/// Writes the web model directory `opts.out` and returns its manifest.
pub fn export_web(opts: &ExportOptions) -> Result<Manifest> {
    let (config, weights, origin, ckpt) = match &opts.weights {
        WeightsSource::Checkpoint(dir) => {
            // A training checkpoint, or a web model directory (re-exported, e.g. into the compact format).
            let (cfg, path) = generation::bundle::weights_of(dir)?;
            // Compact weights are widened first, so that they are quantised once, not twice.
            let w = quant::widen(read(&path)?, safetensors::tensor::Dtype::F32, "MFT weights")
                .map_err(|e| StudioError::File { file: path.display().to_string(), reason: e.to_string() })?;
            (cfg, w, dir.display().to_string(), Some(dir.clone()))
        }
        WeightsSource::Random { config, seed } => {
            let cfg = MftConfig::named(config)?;
            let vm = VarMap::new();
            Mft::init_seeded(&vm, &cfg, *seed, &Device::Cpu)?;
            (cfg, mft::checkpoint::weights_to_bytes(&vm)?, format!("random:{config}:{seed}"), None)
        }
    };
    // Strict load first: the exported shard must be exactly this config's parameters.
    mft::checkpoint::inference_model_widened(&config, &weights, &Device::Cpu)?;
    let compact = mft::checkpoint::compact_weights(&weights)?;
    let from_ckpt = |name: &str| ckpt.as_ref().map(|d| d.join(name)).filter(|p| p.is_file());
    let stats = match from_ckpt(STATS_FILE) {
        Some(p) => read(&p)?,
        None => stats_from_bvh(&opts.stats_bvh)?,
    };
    parse_stats(&stats)?;
    let instructions = match from_ckpt(INSTRUCTIONS_FILE) {
        Some(p) => read(&p)?,
        None => encode_instructions(&opts.minilm)?,
    };
    parse_instructions(&instructions)?;
    let mut files: Vec<(String, Vec<u8>)> =
        vec![(MFT_FILE.into(), compact), (STATS_FILE.into(), stats), (INSTRUCTIONS_FILE.into(), instructions)];
    if let Some(dir) = &ckpt {
        files.extend(style_files(dir)?);
    }
    for (dst, src) in [
        (MINILM_WEIGHTS, text::weights::MODEL_QUANT),
        (MINILM_TOKENIZER, "tokenizer.json"),
        (MINILM_CONFIG, "config.json"),
    ] {
        files.push((dst.into(), read(&opts.minilm.join(src))?));
    }
    std::fs::create_dir_all(opts.out.join("minilm")).map_err(|e| io(&opts.out, e))?;
    let mut listed = Vec::new();
    for (name, bytes) in &files {
        let p = opts.out.join(name);
        std::fs::write(&p, bytes).map_err(|e| io(&p, e))?;
        listed.push(ManifestFile { name: name.clone(), bytes: bytes.len() as u64, sha256: sha256_hex(bytes) });
    }
    let name = opts.out.file_name().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "model".into());
    let manifest = Manifest {
        format: FORMAT.into(),
        name,
        config,
        trained: ckpt.is_some(),
        origin,
        files: listed,
        text_following: None,
    };
    let json = serde_json::to_string_pretty(&manifest).expect("manifest serialises");
    let mp = opts.out.join(generation::bundle::MANIFEST_FILE);
    std::fs::write(&mp, &json).map_err(|e| io(&mp, e))?;
    // Read back exactly as the page does.
    Manifest::from_json(json.as_bytes())?.require_text_encoder()?;
    Ok(manifest)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkpoint directory holding only a (random) style encoder and centroids.
    fn style_ckpt(name: &str) -> (PathBuf, mft::StyleEncoder) {
        let dir = std::env::temp_dir().join(format!("studio-style-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = mft::StyleEncoderConfig::tiny();
        let vm = VarMap::new();
        let enc = mft::StyleEncoder::init_seeded(&vm, &cfg, 4, &Device::Cpu).unwrap();
        std::fs::write(dir.join(STYLE_ENCODER_FILE), mft::checkpoint::weights_to_bytes(&vm).unwrap()).unwrap();
        std::fs::write(dir.join(STYLE_ENCODER_CONFIG), serde_json::to_string(&cfg).unwrap()).unwrap();
        let mut v = vec![0f32; 256];
        v[0] = 1.0;
        let cents = HashMap::from([
            ("elderly".to_string(), Tensor::from_vec(v.clone(), 256, &Device::Cpu).unwrap()),
            ("happy".to_string(), Tensor::from_vec(v, 256, &Device::Cpu).unwrap()),
        ]);
        std::fs::write(dir.join(STYLE_CENTROIDS_FILE), save_tensors(&cents).unwrap()).unwrap();
        (dir, enc)
    }

    #[test]
    fn style_encoder_exports_compact_and_embeds_like_the_f32_one() {
        let (dir, enc) = style_ckpt("export");
        let files = style_files(&dir).unwrap();
        let names: Vec<&str> = files.iter().map(|f| f.0.as_str()).collect();
        assert_eq!(names, [STYLE_ENCODER_FILE, STYLE_ENCODER_CONFIG, STYLE_CENTROIDS_FILE]);
        let f32_bytes = std::fs::metadata(dir.join(STYLE_ENCODER_FILE)).unwrap().len() as f64;
        assert!((files[0].1.len() as f64) < 0.4 * f32_bytes, "weights are not compact");
        let web = load_style_encoder(&files[1].1, &files[0].1).unwrap();
        let rows: Vec<FeatureRow> =
            (0..60).map(|t| std::array::from_fn(|k| ((t * 7 + k) % 13) as f32 * 0.1 - 0.6)).collect();
        let a = style_embedding(&web, &rows).unwrap();
        let b = style_embedding(&enc, &rows).unwrap();
        assert_eq!(a.len(), 256);
        let cos: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        eprintln!("compact style encoder against f32: embedding cosine {cos:.6}");
        assert!(cos > 0.999, "the compact export changes the embedding: cosine {cos}");
        let c = parse_style_centroids(&files[2].1, 256).unwrap();
        assert_eq!(c.iter().map(|x| x.0.as_str()).collect::<Vec<_>>(), ["elderly", "happy"]);
        assert!(parse_style_centroids(&files[2].1, 128).is_err());
        // A checkpoint without a style encoder exports none.
        std::fs::remove_file(dir.join(STYLE_ENCODER_FILE)).unwrap();
        assert!(style_files(&dir).unwrap().is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
