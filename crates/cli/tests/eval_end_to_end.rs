//! The evaluator end to end on tiny data (here in `cli`, which depends on both `train` and
//! `eval`; `eval` does not depend on `train`): windows of the HumanML3D reference clip (shared
//! data) as train and test clips with made-up labels, deterministic pseudo-random text vectors, an mft-tiny
//! checkpoint trained for two steps, a one-epoch evaluator, and a benchmark run with a few
//! samples and two Euler steps. The figures mean nothing; the test checks the mechanics: every
//! section and row is there, ground truth scores zero control error against its own joints,
//! the files round-trip, and the floor and Markdown are written. Fails when the shared data is
//! absent.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use data::curriculum::CurriculumConfig;
use data::pairs::PairKind;
use eval::bench::{self, BenchInputs, BenchOptions, Report};
use eval::evaluator::{fit, self_quality, Evaluator, FitOptions};
use eval::set::{clip_key, EvalClip, EvalPair, EvalSet};
use generation::Model;
use motion::features::{recover_joints, FeatureRow, JointStats, Stats};
use motion::io::npy::read_npy_file;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use train::set::{Clip, Selection, TrainSet};
use train::texts::MemoryTextTable;
use train::trainer::{train, TrainOptions};

fn shared() -> PathBuf {
    testdata::shared()
}

fn fake_vectors(s: &str) -> (Vec<f32>, [f32; 384]) {
    let seed = s.bytes().fold(1469598103934665603u64, |h, b| (h ^ b as u64).wrapping_mul(1099511628211));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let l = 3 + s.len() % 5;
    let tokens: Vec<f32> = (0..l * 384).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let mut sent = [0f32; 384];
    sent.iter_mut().for_each(|v| *v = rng.random_range(-1.0f32..1.0));
    let n = sent.iter().map(|v| v * v).sum::<f32>().sqrt();
    sent.iter_mut().for_each(|v| *v /= n);
    (tokens, sent)
}

const CONTENTS: [&str; 3] = ["walk", "wave", "kick"];
const STYLES: [&str; 2] = ["happy", "sad"];

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("motionlab-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

// About a minute on the shared 2-core machine (mostly 256-d eigendecompositions of the FIDs and
// sampling in the test profile), over the 20 s budget of the default run: run it with
// `cargo test -p cli --test eval_end_to_end -- --ignored`.
#[test]
#[ignore]
fn tiny_checkpoint_is_evaluated_end_to_end() {
    testdata::shared_path("data/humanml3d-reference/HumanML3D/new_joint_vecs/012314.npy");
    let dir = shared().join("data/humanml3d-reference/HumanML3D");
    let t0 = std::time::Instant::now();
    let raw: Vec<FeatureRow> = read_npy_file(&dir.join("new_joint_vecs/012314.npy")).unwrap().to_rows::<263>().unwrap();
    let stats = Stats {
        mean: read_npy_file(&dir.join("Mean.npy")).unwrap().data,
        std: read_npy_file(&dir.join("Std.npy")).unwrap().data,
    };
    let len = 60;
    let windows = (raw.len() - len) / 5;
    assert!(windows >= 18, "reference clip too short: {} rows", raw.len());
    let make = |i: usize, split: &str| -> EvalClip {
        let start = i * 5;
        let features = raw[start..start + len].to_vec();
        let (c, s) = (i % 3, (i / 3) % 2);
        EvalClip {
            id: format!("{split}{i}"),
            joints: recover_joints(&features),
            features,
            captions: vec![
                format!("a person does {} in a {} way", CONTENTS[c], STYLES[s]),
                format!("someone {}s, {}", CONTENTS[c], STYLES[s]),
            ],
            content: Some(c),
            style: Some(s),
            key: clip_key(Some(CONTENTS[c]), Some(STYLES[s]), false, "t"),
            single: true,
        }
    };
    let train_clips: Vec<EvalClip> = (0..12).map(|i| make(i, "train")).collect();
    let test_clips: Vec<EvalClip> = (12..18).map(|i| make(i, "test")).collect();
    let pair = |kind, source, target, style: Option<usize>, texts: &[&str]| EvalPair {
        kind,
        source,
        source_range: None,
        target,
        style,
        texts: texts.iter().map(|s| s.to_string()).collect(),
    };
    let test_pairs = vec![
        pair(PairKind::ES, 0, 3, None, &["do it in a sad way"]),
        pair(PairKind::EC, 1, 2, None, &["kick instead of waving"]),
        pair(PairKind::ES, 4, 1, None, &["make it more happy"]),
        pair(PairKind::TS, 0, 3, Some(5), &[]),
    ];
    let all_joints: Vec<&[motion::Pose]> = train_clips.iter().map(|c| c.joints.as_slice()).collect();
    let joint_stats = JointStats::from_joints(&all_joints).unwrap();
    let set = EvalSet {
        train: train_clips,
        test: test_clips,
        test_pairs,
        stats: stats.clone(),
        joint_stats: joint_stats.clone(),
        contents: CONTENTS.map(String::from).to_vec(),
        styles: STYLES.map(String::from).to_vec(),
        data_hash: "fixture".into(),
        takes_by_content: vec![1; CONTENTS.len()],
    };
    set.validate().unwrap();

    // An mft-tiny checkpoint trained for two steps on the same windows.
    let norm = |rows: &[FeatureRow]| -> Vec<FeatureRow> {
        rows.iter().map(|r| std::array::from_fn(|i| (r[i] - stats.mean[i]) / stats.std[i])).collect()
    };
    let tset = TrainSet {
        clips: set
            .train
            .iter()
            .map(|c| Clip {
                id: c.id.clone(),
                features: norm(&c.features),
                captions: c.captions.clone(),
                style: c.style,
                content: c.content,
            })
            .collect(),
        pairs: vec![],
        stats: stats.clone(),
        joint_stats,
        style_embeddings: None,
        manifest_hash: "fixture".into(),
        shard_of: None,
    };
    let mut strings = tset.all_texts();
    for c in &set.test {
        strings.extend(c.captions.iter().cloned());
    }
    for p in &set.test_pairs {
        strings.extend(p.texts.iter().cloned());
    }
    let mut texts = MemoryTextTable::new();
    for s in &strings {
        let (t, v) = fake_vectors(s);
        texts.insert(s, t, v);
    }
    let ckpt = tmpdir("ckpt");
    let mut opts = TrainOptions::new(&ckpt);
    opts.batch = 2;
    opts.max_steps = Some(2);
    opts.progress = false;
    opts.val_items = 2;
    opts.curriculum = CurriculumConfig { schedule_scale: 1e-6, eval_every_epochs: 100.0, ..Default::default() };
    let all = Selection::all(&tset);
    let cfg = mft::MftConfig::named("mft-tiny").unwrap();
    train(&tset, &texts, &all, &all, &cfg, &opts, &AtomicBool::new(false)).unwrap();
    let gen = Model::load(&ckpt).unwrap();

    // A one-epoch evaluator, saved and loaded back.
    let fopts =
        FitOptions { contrastive_epochs: 1, classifier_epochs: 1, batch: 4, max_frames: 60, ..Default::default() };
    let mut ev = fit(&set, &texts, &fopts, false).unwrap();
    let q = self_quality(&ev, &set, &texts, 1).unwrap();
    assert!(q.style_accuracy >= 0.0 && q.style_accuracy <= 100.0 && q.labelled_test_clips == 6);
    ev.set_quality(q);
    let evdir = tmpdir("evaluator");
    ev.save(&evdir).unwrap();
    let ev2 = Evaluator::load(&evdir).unwrap();
    let rows: Vec<&[FeatureRow]> = set.test.iter().map(|c| c.features.as_slice()).collect();
    assert_eq!(ev.embed_motions(&rows).unwrap(), ev2.embed_motions(&rows).unwrap(), "loading restores the weights");
    // A damaged config is refused with the reason.
    std::fs::write(evdir.join("bad.json"), "{}").unwrap();
    let bad = tmpdir("bad-evaluator");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join(eval::evaluator::CONFIG_FILE), "{\"format\": 1}").unwrap();
    assert!(Evaluator::load(&bad).err().unwrap().to_string().contains("not an evaluator config"));

    let bopts = BenchOptions {
        quick: true,
        seed: 3,
        steps: 2,
        text: 4,
        trajectory: 2,
        inbetween: 2,
        edit: 3,
        style: 2,
        mm_texts: 1,
        mm_gens: 2,
        mm_draws: 2,
        progress: false,
        sections: Vec::new(),
        following: 1,
        path_seeds: 1,
        text_guidance: None,
        hint_guidance: None,
    };
    let inputs = BenchInputs {
        set: &set,
        texts: &texts,
        evaluator: &ev2,
        evaluator_dir: &evdir,
        generator: &gen,
        checkpoint_dir: &ckpt,
        prompts: None,
    };
    let report = bench::run(&inputs, &bopts).unwrap();
    let names: Vec<&str> = report.sections.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "Text generation",
            "Trajectory generation (pelvis)",
            "Trajectory generation (all joints)",
            "In-betweening (1 keyframe)",
            "In-betweening (5 keyframes)",
            "In-betweening (20 keyframes)",
            "Text editing",
            "Trajectory editing",
            "Style transfer"
        ]
    );
    let get = |sec: &str, method: &str, key: &str| -> Option<f64> {
        report
            .sections
            .iter()
            .find(|s| s.name == sec)
            .unwrap()
            .rows
            .iter()
            .find(|r| r.method == method)
            .unwrap()
            .metrics
            .get(key)
            .copied()
    };
    // Ground truth against its own joints: no control error; the model's sampled rows exist.
    assert_eq!(get("Trajectory generation (pelvis)", "ground truth", "error"), Some(0.0));
    assert_eq!(get("In-betweening (5 keyframes)", "ground truth", "keyframe error"), Some(0.0));
    assert!(get("Trajectory generation (pelvis)", "model", "error").unwrap() > 0.0);
    assert!(get("Text generation", "model", "MultiModality").is_some());
    assert_eq!(get("Text editing", "ground truth (target)", "->target R@1"), Some(100.0));
    // Only 6 keys: no group of 32, so no R-precision.
    assert!(get("Text generation", "model", "R@1").is_none());
    let style = report.sections.iter().find(|s| s.name == "Style transfer").unwrap();
    assert_eq!(style.rows.last().unwrap().note.as_deref(), Some("not available: checkpoint has no style encoder"));
    // Hint projection meets the hint by construction (up to f32 rounding of the features).
    assert!(get("Trajectory generation (pelvis)", "model + hint projection", "error").unwrap() < 1e-3);
    assert!(get("In-betweening (5 keyframes)", "model + hint projection", "keyframe error").unwrap() < 1e-3);
    // Foot locking keeps what projection met (it leaves the pelvis and hinted legs alone) and
    // cannot add foot sliding.
    for (sec, key) in [("Trajectory generation (pelvis)", "error"), ("In-betweening (5 keyframes)", "keyframe error")] {
        assert!(get(sec, "model + hint projection + foot lock", key).unwrap() < 1e-3, "{sec}");
        let (p, l) = (
            get(sec, "model + hint projection", "foot skating").unwrap(),
            get(sec, "model + hint projection + foot lock", "foot skating").unwrap(),
        );
        assert!(l <= p, "{sec}: foot skating {p} -> {l} with foot lock");
    }
    // Four unhinted floor checks, and the two hinted ones for each of three rows (plain, with
    // hint projection, with projection and foot lock).
    assert_eq!(report.floor.len(), 10);
    assert!(!report.floor.iter().find(|f| f.check.starts_with("style transfer")).unwrap().pass);
    assert_eq!(report.checkpoint_sha256, bench::file_sha256(&ckpt.join("model.safetensors")).unwrap());
    assert!(report.aits.contains_key("text") && report.aits.contains_key("text-edit"));
    // A run of chosen sections runs those only; an unknown key is refused.
    let only = bench::run(&inputs, &BenchOptions { sections: vec!["text".into()], ..bopts.clone() }).unwrap();
    assert_eq!(only.sections.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), ["Text generation"]);
    assert_eq!(only.floor.len(), 1);
    let err = bench::run(&inputs, &BenchOptions { sections: vec!["texts".into()], ..bopts.clone() }).err().unwrap();
    assert!(err.to_string().contains("unknown section 'texts'"), "{err}");
    let back: Report = serde_json::from_str(&serde_json::to_string(&report).unwrap()).unwrap();
    assert_eq!(back.sections.len(), report.sections.len());
    let md = bench::markdown(&report);
    assert!(md.contains("| model | 0 |") && md.contains(&report.checkpoint_sha256) && md.contains("## Floor"));
    for d in [ckpt, evdir, bad] {
        let _ = std::fs::remove_dir_all(d);
    }
    eprintln!("end to end in {:.1} s", t0.elapsed().as_secs_f64());
}
