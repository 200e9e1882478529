//! A web model directory (`motionlab export-web`: manifest + f16 weights) loads as a
//! `generation::Model`,
//! samples like the f32 checkpoint it came from, and is refused when a file is damaged.

mod common;

use std::collections::HashMap;
use std::sync::atomic::AtomicBool;

use candle_core::{DType, Device, Tensor};
use data::curriculum::CurriculumConfig;
use data::task::Task;
use generation::bundle::{MANIFEST_FILE as WEB_MANIFEST, WEB_FORMAT, WEB_WEIGHTS};
use generation::{Model, Request};
use mft::MftConfig;
use sha2::{Digest, Sha256};
use train::set::Selection;
use train::trainer::{train, TrainOptions};

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("motionlab-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn sha(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Writes a web model directory from a trainer checkpoint, as `motionlab export-web` lays it out.
fn write_web_dir(ckpt: &std::path::Path, out: &std::path::Path, cfg: &MftConfig) {
    std::fs::create_dir_all(out).unwrap();
    let w = std::fs::read(ckpt.join("model.safetensors")).unwrap();
    let tensors = candle_core::safetensors::load_buffer(&w, &Device::Cpu).unwrap();
    let f16: HashMap<String, Tensor> = tensors.into_iter().map(|(k, t)| (k, t.to_dtype(DType::F16).unwrap())).collect();
    let f16_path = out.join(WEB_WEIGHTS);
    candle_core::safetensors::save(&f16, &f16_path).unwrap();
    let mut files = Vec::new();
    for name in [WEB_WEIGHTS, "stats.safetensors", "instructions.safetensors"] {
        if name != WEB_WEIGHTS {
            std::fs::copy(ckpt.join(name), out.join(name)).unwrap();
        }
        let bytes = std::fs::read(out.join(name)).unwrap();
        files.push(serde_json::json!({ "name": name, "bytes": bytes.len(), "sha256": sha(&bytes) }));
    }
    let manifest = serde_json::json!({ "format": WEB_FORMAT, "name": "web", "config": cfg, "trained": true, "origin": "test", "files": files });
    std::fs::write(out.join(WEB_MANIFEST), serde_json::to_string_pretty(&manifest).unwrap()).unwrap();
}

#[test]
fn a_web_model_directory_samples_like_its_checkpoint() {
    let set = common::tiny_set();
    let texts = common::text_table(&set.all_texts());
    let cfg = MftConfig::named("mft-tiny").unwrap();
    let dir = tmpdir("web-src");
    let mut opts = TrainOptions::new(&dir);
    opts.batch = 4;
    opts.max_steps = Some(2);
    opts.progress = false;
    opts.val_items = 4;
    opts.curriculum = CurriculumConfig { schedule_scale: 1e-6, eval_every_epochs: 100.0, ..Default::default() };
    let all = Selection::all(&set);
    train(&set, &texts, &all, &all, &cfg, &opts, &AtomicBool::new(false)).unwrap();
    let web = tmpdir("web-dir");
    write_web_dir(&dir, &web, &cfg);

    let full = Model::load(&dir).unwrap();
    let half = Model::load(&web).unwrap();
    assert_eq!(half.config, cfg);
    let (tok, _) = common::fake_tokens("a person walks forward");
    let req = Request {
        text_tokens: Some((tok.clone(), tok.len() / 384)),
        frames: 40,
        steps: 4,
        seed: 3,
        ..Default::default()
    };
    let a = full.generate(Task::Text, &req, &mut |_, _| true).unwrap();
    let b = half.generate(Task::Text, &req, &mut |_, _| true).unwrap();
    assert_eq!(a.len(), b.len());
    let diff =
        a.iter().zip(&b).flat_map(|(x, y)| x.iter().zip(y.iter()).map(|(p, q)| (p - q).abs())).fold(0f32, f32::max);
    let scale = a.iter().flat_map(|x| x.iter().map(|v| v.abs())).fold(0f32, f32::max);
    println!("f16 web model vs f32 checkpoint: max |diff| {diff:.3e} (max |value| {scale:.3})");
    assert!(diff.is_finite() && diff < 0.02 * scale.max(1.0), "f16 weights drift: {diff} vs scale {scale}");

    // A damaged weight file is refused by its sha256.
    let mut w = std::fs::read(web.join(WEB_WEIGHTS)).unwrap();
    let n = w.len();
    w[n - 3] ^= 0x40;
    std::fs::write(web.join(WEB_WEIGHTS), &w).unwrap();
    let e = Model::load(&web).err().unwrap().to_string();
    assert!(e.contains("sha256"), "{e}");
    // Another format string is refused by name.
    let m = std::fs::read_to_string(web.join(WEB_MANIFEST)).unwrap().replace(WEB_FORMAT, "motionlab-web/9");
    std::fs::write(web.join(WEB_MANIFEST), m).unwrap();
    let e = Model::load(&web).err().unwrap().to_string();
    assert!(e.contains("motionlab-web/9"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&web);
}
