//! The style encoder's training, files and use: two synthetic styles are separated, files
//! round-trip bit-exactly, the batcher serves the style tasks only with embeddings, and a
//! checkpoint with an encoder generates style transfer while one without refuses clearly.

mod common;

use std::sync::atomic::AtomicBool;

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use data::curriculum::CurriculumConfig;
use data::task::Task;
use generation::{Generation, Model, Request};
use mft::style::{STATS_MEAN, STATS_STD};
use mft::{MftConfig, StyleEncoder, StyleEncoderConfig};
use motion::features::{FeatureRow, JointStats, Stats, FEATURE_DIM};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use train::batch::Batcher;
use train::set::{Clip, Selection, TrainSet, STYLE_DIM};
use train::style::{self, StyleTrainOptions};
use train::trainer::{train, TrainOptions};

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("motionlab-style-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Two "styles" with the same per-frame distribution (a sinusoid on every channel, phase offsets
/// fixed per content, one random phase shift per clip) that differ only in temporal frequency
/// (0.5 Hz vs 2 Hz at 20 fps), two "contents" that differ in the channels' amplitude pattern and
/// phase offsets, plus noise.
fn synthetic_set(per_combo: usize, seed: u64) -> TrainSet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let patterns: Vec<Vec<f32>> =
        (0..2).map(|_| (0..FEATURE_DIM).map(|_| rng.random_range(0.5f32..1.5)).collect()).collect();
    let offsets: Vec<Vec<f32>> =
        (0..2).map(|_| (0..FEATURE_DIM).map(|_| rng.random_range(0.0..std::f32::consts::TAU)).collect()).collect();
    let mut clips = Vec::new();
    for style in 0..2 {
        for content in 0..2 {
            for k in 0..per_combo {
                let frames = rng.random_range(50..90);
                let hz = if style == 0 { 0.5 } else { 2.0 };
                let shift = rng.random_range(0.0..std::f32::consts::TAU);
                let phase: Vec<f32> = offsets[content].iter().map(|o| o + shift).collect();
                let features: Vec<FeatureRow> = (0..frames)
                    .map(|t| {
                        std::array::from_fn(|c| {
                            let w = std::f32::consts::TAU * hz * t as f32 / 20.0;
                            patterns[content][c] * (w + phase[c]).sin() + 0.2 * rng.random_range(-1.0f32..1.0)
                        })
                    })
                    .collect();
                clips.push(Clip {
                    id: format!("s{style}c{content}k{k}"),
                    features,
                    captions: vec![],
                    style: Some(style),
                    content: Some(content),
                });
            }
        }
    }
    TrainSet {
        clips,
        pairs: vec![],
        stats: Stats { mean: vec![0.0; FEATURE_DIM], std: vec![1.0; FEATURE_DIM] },
        joint_stats: JointStats { mean: [[0.0; 3]; 22], std: [[1.0; 3]; 22] },
        style_embeddings: None,
        manifest_hash: "synthetic".into(),
        shard_of: None,
    }
}

fn split(set: &TrainSet, every: usize) -> (Vec<usize>, Vec<usize>) {
    let (mut tr, mut va) = (Vec::new(), Vec::new());
    for i in 0..set.clips.len() {
        if i % every == 0 {
            va.push(i)
        } else {
            tr.push(i)
        }
    }
    (tr, va)
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Mean same-style cosine minus mean other-style cosine.
fn margin(emb: &[Vec<f32>], labels: &[usize]) -> f32 {
    let (mut same, mut ns, mut other, mut no) = (0f32, 0, 0f32, 0);
    for i in 0..emb.len() {
        for j in 0..i {
            let c = dot(&emb[i], &emb[j]);
            if labels[i] == labels[j] {
                same += c;
                ns += 1;
            } else {
                other += c;
                no += 1;
            }
        }
    }
    same / ns as f32 - other / no as f32
}

#[test]
fn a_tiny_encoder_learns_to_separate_two_styles() {
    // About 3 s natively: 200 steps of a 1-layer, d 32 encoder on 16 crops of ≤ 40 frames.
    let set = synthetic_set(12, 1);
    let (tr, va) = split(&set, 4);
    let names = vec!["slow".to_string(), "fast".to_string()];
    let opts = StyleTrainOptions {
        config: StyleEncoderConfig::tiny(),
        steps: 200,
        styles_per_batch: 2,
        per_style: 8,
        crop_min: 20,
        crop_max: 40,
        lr: 3e-3,
        warmup_steps: 10,
        eval_every: 0,
        progress: false,
        ..Default::default()
    };
    let dir = tmpdir("separate");
    let labels: Vec<usize> = va.iter().map(|&i| set.clips[i].style.unwrap()).collect();
    // Before training, with the same initial weights.
    let vm = VarMap::new();
    let init = StyleEncoder::init_seeded(&vm, &opts.config, opts.seed, &Device::Cpu).unwrap();
    let before = margin(&style::embed_clips(&init, &set, &va, &mut |_, _| {}).unwrap(), &labels);

    let r = style::train_style(&set, &names, &tr, &va, &va, &opts, &dir, &AtomicBool::new(false)).unwrap();
    assert_eq!(r.steps_done, 200);
    assert!(r.val.nearest_centroid >= 0.95, "val nearest-centroid accuracy {}", r.val.nearest_centroid);
    assert!(r.val.nearest_neighbour >= 0.9, "val 1-NN accuracy {}", r.val.nearest_neighbour);
    let losses = std::fs::read_to_string(dir.join(style::LOSSES_FILE)).unwrap();
    let sup: Vec<f64> = losses.lines().skip(1).map(|l| l.split(',').nth(2).unwrap().parse().unwrap()).collect();
    assert_eq!(sup.len(), 200);
    let first: f64 = sup[..10].iter().sum::<f64>() / 10.0;
    // Its minimum, every positive at cosine 1 and every negative far: ln(positives) = ln 7.
    let floor = 7f64.ln();
    assert!(
        r.final_contrastive - floor < 0.1 * (first - floor),
        "contrastive loss {first} -> {} (floor {floor})",
        r.final_contrastive
    );

    // The written encoder is the trained one, and its styles are far apart.
    let enc = style::load_encoder(&dir, &Device::Cpu).unwrap();
    let emb = style::embed_clips(&enc, &set, &va, &mut |_, _| {}).unwrap();
    let after = margin(&emb, &labels);
    assert!(after > 0.5 && after > before + 0.3, "same-minus-other cosine {before} -> {after}");
    let cents = style::load_centroids(&dir.join(style::CENTROIDS_FILE), STYLE_DIM).unwrap();
    assert_eq!(cents.iter().map(|c| c.0.as_str()).collect::<Vec<_>>(), ["fast", "slow"]);
    for (e, &l) in emb.iter().zip(&labels) {
        let own = &cents.iter().find(|c| c.0 == names[l]).unwrap().1;
        let other = &cents.iter().find(|c| c.0 != names[l]).unwrap().1;
        assert!(dot(e, own) > dot(e, other));
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(style::REPORT_FILE)).unwrap()).unwrap();
    assert_eq!(report["steps_done"], 200);
    let _ = std::fs::remove_dir_all(&dir);
}

fn seeded_encoder(set: &TrainSet) -> (StyleEncoder, VarMap) {
    let vm = VarMap::new();
    let cfg = StyleEncoderConfig::tiny();
    let enc = StyleEncoder::init_seeded(&vm, &cfg, 5, &Device::Cpu).unwrap();
    let data = vm.data().lock().unwrap();
    data[STATS_MEAN].set(&Tensor::from_vec(set.stats.mean.clone(), FEATURE_DIM, &Device::Cpu).unwrap()).unwrap();
    data[STATS_STD].set(&Tensor::from_vec(set.stats.std.clone(), FEATURE_DIM, &Device::Cpu).unwrap()).unwrap();
    drop(data);
    (enc, vm)
}

#[test]
fn encoder_files_round_trip_bit_identical_and_renormalise() {
    let set = common::tiny_set();
    let (enc, vm) = seeded_encoder(&set);
    let dir = tmpdir("files");
    style::save_encoder(&dir, enc.config(), &vm).unwrap();
    let loaded = style::load_encoder(&dir, &Device::Cpu).unwrap();
    let a = style::embed_set(&enc, &set, &mut |_, _| {}).unwrap();
    let b = style::embed_set(&loaded, &set, &mut |_, _| {}).unwrap();
    assert_eq!(a.len(), set.clips.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.len(), STYLE_DIM);
        assert!(x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()), "embeddings differ after reload");
        assert!((dot(x, x) - 1.0).abs() < 1e-5);
    }
    // Batched embedding equals one clip at a time from raw rows.
    let st = &set.stats;
    let raw: Vec<f32> = set.clips[1]
        .features
        .iter()
        .flat_map(|r| (0..FEATURE_DIM).map(move |k| r[k] * st.std[k] + st.mean[k]))
        .collect();
    let one = loaded.embed_rows(&raw).unwrap();
    assert!(one.iter().zip(&a[1]).all(|(p, q)| (p - q).abs() < 1e-4));
    // A set normalised with other statistics gives the same embeddings (the encoder keeps its own).
    let mut other = set.clone();
    other.stats = Stats {
        mean: set.stats.mean.iter().map(|m| m + 0.3).collect(),
        std: set.stats.std.iter().map(|s| s * 1.7).collect(),
    };
    for (c, o) in set.clips.iter().zip(other.clips.iter_mut()) {
        o.features = c
            .features
            .iter()
            .map(|r| {
                std::array::from_fn(|k| {
                    (r[k] * set.stats.std[k] + set.stats.mean[k] - other.stats.mean[k]) / other.stats.std[k]
                })
            })
            .collect();
    }
    let c = style::embed_set(&loaded, &other, &mut |_, _| {}).unwrap();
    for (x, y) in a.iter().zip(&c) {
        assert!(x.iter().zip(y).all(|(p, q)| (p - q).abs() < 1e-4));
    }
    // A directory without an encoder is refused with a reason.
    let e = style::load_encoder(&std::env::temp_dir(), &Device::Cpu).err().unwrap().to_string();
    assert!(e.contains("not a style encoder directory"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn batcher_serves_style_tasks_only_with_embeddings() {
    let mut set = common::tiny_set();
    let (enc, _) = seeded_encoder(&set);
    let emb = style::embed_set(&enc, &set, &mut |_, _| {}).unwrap();
    set.style_embeddings = Some(emb.clone());
    let texts = common::text_table(&set.all_texts());
    let dev = Device::Cpu;
    let b = Batcher::new(&set, &texts, &dev).unwrap();
    assert!(b.can_serve(Task::Style) && b.can_serve(Task::StyleTransfer));
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    // Style transfer: the fixture's only TS pair takes its style from clip 3.
    let tb = b.batch(Task::StyleTransfer, 3, &mut rng).unwrap();
    let (st, sm) = tb.style.as_ref().unwrap();
    assert_eq!(st.dims(), &[3, STYLE_DIM]);
    assert_eq!(sm.to_vec1::<f32>().unwrap(), vec![1.0; 3]);
    assert!(tb.source.is_some() && tb.text.is_none() && tb.hint.is_none());
    for row in st.to_vec2::<f32>().unwrap() {
        assert_eq!(row, emb[3]);
    }
    // Style generation: each style vector is the embedding of another clip of the same style
    // label (labels 0: clips 0, 1; 1: clips 2, 3).
    let gb = b.batch(Task::Style, 8, &mut rng).unwrap();
    assert!(gb.source.is_none() && gb.text.is_none() && gb.hint.is_none());
    for row in gb.style.as_ref().unwrap().0.to_vec2::<f32>().unwrap() {
        assert!(emb.contains(&row), "a style vector that is no clip's embedding");
    }
    // Without embeddings both style tasks are excluded.
    set.style_embeddings = None;
    let b = Batcher::new(&set, &texts, &dev).unwrap();
    let avail = b.available_tasks();
    assert!(!avail.contains(&Task::Style) && !avail.contains(&Task::StyleTransfer));
    assert!(b.batch(Task::Style, 2, &mut rng).is_err());
}

#[test]
fn checkpoint_with_encoder_does_style_transfer_and_one_without_refuses() {
    let mut set = common::tiny_set();
    let (enc, vm) = seeded_encoder(&set);
    let edir = tmpdir("enc");
    style::save_encoder(&edir, enc.config(), &vm).unwrap();
    set.style_embeddings = Some(style::embed_set(&enc, &set, &mut |_, _| {}).unwrap());
    let texts = common::text_table(&set.all_texts());
    let cfg = MftConfig::named("mft-tiny").unwrap();
    let all = Selection::all(&set);
    let stop = AtomicBool::new(false);
    let run = |set: &TrainSet, name: &str, files: Option<(std::path::PathBuf, std::path::PathBuf)>| {
        let dir = tmpdir(name);
        let mut opts = TrainOptions::new(&dir);
        opts.batch = 2;
        opts.max_steps = Some(1);
        opts.progress = false;
        opts.val_items = 0;
        opts.curriculum = CurriculumConfig { schedule_scale: 1e-6, ..Default::default() };
        opts.style_encoder = files;
        train(set, &texts, &all, &all, &cfg, &opts, &stop).unwrap();
        dir
    };
    let with = run(&set, "ckpt-style", Some(style::encoder_files(&edir).unwrap()));
    let g = Model::load(&with).unwrap();
    assert!(g.style_encoder.is_some());
    assert!(!g.excluded_tasks.contains(&Task::StyleTransfer));
    let raw = |c: usize| -> Vec<FeatureRow> {
        set.clips[c]
            .features
            .iter()
            .map(|r| std::array::from_fn(|k| r[k] * set.stats.std[k] + set.stats.mean[k]))
            .collect()
    };
    let e = g.style_embedding(&raw(3)).unwrap();
    let flat: Vec<f32> = raw(3).iter().flatten().copied().collect();
    assert_eq!(e, enc.embed_rows(&flat).unwrap(), "the checkpoint's encoder is the one it was given");
    let req =
        Request { source: Some(raw(0)), style: Some(e.clone()), frames: 40, steps: 2, seed: 1, ..Default::default() };
    let out = g.generate(Task::StyleTransfer, &req, &mut |_, _| true).unwrap();
    assert_eq!(out.len(), 40);
    assert_eq!(g.generate(Task::Style, &Request { source: None, ..req.clone() }, &mut |_, _| true).unwrap().len(), 40);
    assert!(Generation::new(&g, Task::StyleTransfer, &Request { style: None, ..req.clone() })
        .err()
        .unwrap()
        .to_string()
        .contains("needs a style"));

    // A run without style embeddings: no encoder, style tasks not trained.
    let mut plain = set.clone();
    plain.style_embeddings = None;
    let without = run(&plain, "ckpt-plain", None);
    let g = Model::load(&without).unwrap();
    assert!(g.style_encoder.is_none());
    let msg = g.style_embedding(&raw(3)).unwrap_err().to_string();
    assert!(msg.contains("no style encoder") && msg.contains("--style-encoder"), "{msg}");
    let msg = Generation::new(&g, Task::StyleTransfer, &req).err().unwrap().to_string();
    assert!(msg.contains("not trained"), "{msg}");
    for d in [edir, with, without] {
        let _ = std::fs::remove_dir_all(d);
    }
}
