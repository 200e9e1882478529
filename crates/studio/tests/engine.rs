//! The web model directory end to end: export a randomly initialised mft-tiny with statistics
//! from dataset BVH clips, load it as the page does, and check the stepwise sampler against
//! `mft::sampler::sample`; the style tasks with the shipped default model's style encoder, and
//! trajectory editing of a motion's pelvis path.

use std::path::PathBuf;

use candle_core::{DType, Device, Tensor};
use mft::sampler::{sample, Guidance, SampleRequest, StackMode};
use studio::engine::*;
use studio::export::{export_web, ExportOptions, WeightsSource};

fn shared() -> PathBuf {
    testdata::shared()
}

fn export(out: &std::path::Path) -> Manifest {
    let bn = shared().join("data/bandai-namco/dataset-1/data");
    let bvh = vec![bn.join("dataset-1_bow_active_001.bvh"), bn.join("dataset-1_bow_angry_001.bvh")];
    export_web(&ExportOptions {
        weights: WeightsSource::Random { config: "mft-tiny".into(), seed: 7 },
        minilm: text::weights::default_dir(),
        stats_bvh: bvh,
        out: out.to_path_buf(),
    })
    .expect("export")
}

/// A fresh mft-tiny export in a per-test temporary directory, loaded.
fn exported(name: &str) -> (PathBuf, Model) {
    let dir = std::env::temp_dir().join(format!("studio-{name}-{}", std::process::id()));
    export(&dir);
    let m = load(&dir);
    (dir, m)
}

fn load(dir: &std::path::Path) -> Model {
    let m = Manifest::from_json(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    let r = |n: &str| std::fs::read(dir.join(n)).unwrap();
    Model::from_web_files(&m, &r(MFT_FILE), &r(STATS_FILE), &r(INSTRUCTIONS_FILE)).unwrap()
}

#[test]
fn export_load_and_stepwise_sampling_match_the_sampler() {
    let dir = std::env::temp_dir().join(format!("studio-export-{}", std::process::id()));
    let man = export(&dir);
    assert_eq!(man.files.len(), 6);
    assert!(!man.trained);
    for f in &man.files {
        let bytes = std::fs::read(dir.join(&f.name)).unwrap();
        assert_eq!(bytes.len() as u64, f.bytes, "{}", f.name);
        man.verify(&f.name, &bytes).unwrap();
    }
    // A damaged shard is refused by its sha256.
    let mut w = std::fs::read(dir.join(MFT_FILE)).unwrap();
    let n = w.len();
    w[n - 1] ^= 1;
    assert!(matches!(man.verify(MFT_FILE, &w), Err(generation::GenerationError::File { .. })));

    let m = load(&dir);
    let recipe = Recipe { task: "unconditional".into(), frames: 40, steps: 4, seed: 3, ..Default::default() };
    let mut g = start(&m, &recipe, &Inputs::default()).unwrap();
    let mut done = false;
    let mut calls = 0;
    while !done {
        done = g.step(&m).unwrap();
        calls += 1;
    }
    assert_eq!(calls, 4);
    assert_eq!(g.progress(), (4, 4));
    // The same request through the crate's sampler (one pass, no guidance).
    let dev = Device::Cpu;
    let instr =
        Tensor::from_vec(m.instructions[&data::task::Task::Unconditional].clone(), (1, TEXT_DIM), &dev).unwrap();
    let req = SampleRequest {
        frames: 40,
        steps: 4,
        guidance: Guidance::None,
        seed: 3,
        target_mask: None,
        instruction: instr,
        uncond_instruction: None,
        source_instruction: None,
        source: None,
        text: None,
        hint: None,
        style: None,
        stack: StackMode::PerPass,
    };
    let x = sample(&m.model, &req, &mut |_, _| true).unwrap();
    let diff = (x - g.sample())
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_dtype(DType::F32)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(diff < 1e-5, "stepwise and sampler differ by {diff}");
    let motion = g.finish(&m).unwrap();
    assert_eq!(motion.poses.len(), 40);
    assert!(motion.poses.iter().flatten().flatten().all(|v| v.is_finite()));

    // Text generation with guidance and a text-edit of that motion both run to the end.
    let enc = text::TextEncoder::load_f16(&text::weights::default_dir()).unwrap();
    let e = enc.encode("a person walks forward").unwrap();
    let l = e.ids.len();
    let tok = e.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let inputs = Inputs { text_tokens: Some((tok.clone(), l)), source: None, style: None, ..Default::default() };
    let rec = Recipe {
        task: "text".into(),
        text: "a person walks forward".into(),
        frames: 60,
        steps: 2,
        seed: 1,
        ..Default::default()
    };
    let mut g = start(&m, &rec, &inputs).unwrap();
    while !g.step(&m).unwrap() {}
    let walked = g.finish(&m).unwrap();
    let edit = Recipe {
        task: "text-edit".into(),
        text: "raise the left hand".into(),
        frames: 60,
        steps: 2,
        seed: 1,
        ..Default::default()
    };
    let mut g = start(
        &m,
        &edit,
        &Inputs { text_tokens: Some((tok, l)), source: Some(walked.poses.clone()), style: None, ..Default::default() },
    )
    .unwrap();
    while !g.step(&m).unwrap() {}
    assert_eq!(g.finish(&m).unwrap().poses.len(), 60);
    // Regenerating a range keeps the length; in-betweening pins poses.
    let masked =
        Recipe { task: "masked".into(), frames: 0, steps: 2, seed: 1, range: Some((10, 30)), ..Default::default() };
    let mut g = start(
        &m,
        &masked,
        &Inputs { text_tokens: None, source: Some(walked.poses.clone()), style: None, ..Default::default() },
    )
    .unwrap();
    while !g.step(&m).unwrap() {}
    assert_eq!(g.finish(&m).unwrap().poses.len(), 59);
    // Bad recipes are typed errors.
    let bad = Recipe { task: "text".into(), frames: 500, steps: 2, ..Default::default() };
    assert!(matches!(start(&m, &bad, &inputs), Err(StudioError::Input { what: "frames", .. })));
    let bad = Recipe { task: "inbetween".into(), frames: 60, steps: 2, keyframes: vec![100], ..Default::default() };
    assert!(matches!(
        start(
            &m,
            &bad,
            &Inputs { text_tokens: None, source: Some(walked.poses.clone()), style: None, ..Default::default() }
        ),
        Err(StudioError::Input { what: "keyframes", .. })
    ));
    // A drawn floor path and pinned keyframes are met exactly (hint projection), the path's
    // placeholder height is not forced; without projection the random model ignores them.
    let path: Vec<(usize, f32, f32)> = (0..60).step_by(5).map(|f| (f, 0.03 * f as f32, -0.01 * f as f32)).collect();
    let traj =
        Recipe { task: "trajectory".into(), frames: 60, steps: 3, seed: 2, path: path.clone(), ..Default::default() };
    let run = |r: &Recipe, inputs: &Inputs| {
        let mut g = start(&m, r, inputs).unwrap();
        while !g.step(&m).unwrap() {}
        g.finish(&m).unwrap()
    };
    let off = |a: [f32; 3], x: f32, z: f32| ((a[0] - x).powi(2) + (a[2] - z).powi(2)).sqrt();
    let met = run(&traj, &Inputs::default());
    for &(f, x, z) in &path {
        assert!(off(met.poses[f][0], x, z) < 1e-3, "path point on frame {f}: {:?}", met.poses[f][0]);
    }
    let free = run(&Recipe { no_hint_projection: true, ..traj.clone() }, &Inputs::default());
    assert!(
        path.iter().any(|&(f, x, z)| off(free.poses[f][0], x, z) > 0.05),
        "without projection the path is only a condition"
    );
    let inb = Recipe {
        task: "inbetween".into(),
        frames: 59,
        steps: 3,
        seed: 2,
        keyframes: vec![0, 20, 58],
        ..Default::default()
    };
    let pinned =
        run(&inb, &Inputs { text_tokens: None, source: Some(walked.poses.clone()), style: None, ..Default::default() });
    for &k in &[0usize, 20, 58] {
        for j in 0..22 {
            let (a, b) = (pinned.poses[k][j], walked.poses[k][j]);
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            assert!(d < 1e-3, "keyframe {k} joint {j}: {d} m");
        }
    }
    let unfinished = start(&m, &recipe, &Inputs::default()).unwrap();
    assert!(matches!(unfinished.finish(&m), Err(generation::GenerationError::Cancelled { step: 0, steps: 4 })));
    std::fs::remove_dir_all(&dir).ok();
}

fn run(m: &Model, r: &Recipe, inputs: &Inputs) -> motion::JointMotion {
    let mut g = start(m, r, inputs).unwrap();
    let mut n = 0;
    while !g.step(m).unwrap() {
        n += 1;
    }
    assert_eq!(n + 1, r.steps, "one call per Euler step");
    g.finish(m).unwrap()
}

fn walk_poses() -> Vec<motion::Pose> {
    let p = shared().join("data/bandai-namco/dataset-1/data/dataset-1_walk_happy_001.bvh");
    let m = motion::io::bvh::import_bvh(&std::fs::read_to_string(p).unwrap()).unwrap();
    assert!(m.poses.len() > 81, "{} frames", m.poses.len());
    m.poses[..81].to_vec()
}

fn max_diff(a: &motion::JointMotion, b: &motion::JointMotion) -> f32 {
    a.poses
        .iter()
        .flatten()
        .flatten()
        .zip(b.poses.iter().flatten().flatten())
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max)
}

/// Adds the shipped default model's style encoder and centroids to an exported directory's
/// manifest (and files), as `export-web` does for a checkpoint with a style encoder.
fn with_default_style(dir: &std::path::Path, man: &Manifest) -> Manifest {
    let default = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../web/models/default"));
    let dm = Manifest::from_json(&std::fs::read(default.join("manifest.json")).unwrap()).unwrap();
    let mut man = man.clone();
    for name in [STYLE_ENCODER_FILE, STYLE_ENCODER_CONFIG, STYLE_CENTROIDS_FILE] {
        std::fs::copy(default.join(name), dir.join(name)).unwrap();
        man.files.push(dm.file(name).unwrap().clone());
    }
    man
}

#[test]
fn style_transfer_and_style_generation_run_with_a_label_or_a_clip() {
    let dir = std::env::temp_dir().join(format!("studio-style-{}", std::process::id()));
    let man = export(&dir);
    let m = load(&dir);
    let r = |n: &str| std::fs::read(dir.join(n)).unwrap();
    let source = walk_poses();
    let st = |style: &str, clip: &str| Recipe {
        task: "style-transfer".into(),
        frames: 0,
        steps: 3,
        seed: 4,
        style: style.into(),
        style_clip: clip.into(),
        ..Default::default()
    };

    // The exported mft-tiny has no style encoder: a typed error, both when loading the
    // style side and when resolving a style task's input.
    assert!(!man.has_style_encoder());
    let e = StyleLibrary::from_files(&man, b"{}", b"", None).err().unwrap();
    assert!(matches!(&e, StudioError::NoStyleEncoder { model } if model == &man.name), "{e}");
    assert!(e.to_string().contains("no style encoder"), "{e}");
    let e = StyleLibrary::resolve(None, &man.name, &st("happy", ""), None).unwrap_err();
    assert!(matches!(e, StudioError::NoStyleEncoder { .. }), "{e}");
    // Tasks without a style stream need no library.
    assert_eq!(
        StyleLibrary::resolve(None, &man.name, &Recipe { task: "text".into(), ..Default::default() }, None).unwrap(),
        None
    );
    // A style task with no style input is a typed error of the generation too.
    let no_style = Inputs { source: Some(source.clone()), ..Default::default() };
    assert!(matches!(start(&m, &st("", ""), &no_style), Err(StudioError::Input { what: "style", .. })));

    // With the shipped style encoder and centroids in the directory.
    let man = with_default_style(&dir, &man);
    assert!(man.has_style_encoder());
    let lib = StyleLibrary::from_files(
        &man,
        &r(STYLE_ENCODER_CONFIG),
        &r(STYLE_ENCODER_FILE),
        Some(&r(STYLE_CENTROIDS_FILE)),
    )
    .unwrap();
    let labels = lib.labels();
    assert!(
        labels.len() >= 10 && labels.contains(&"happy".to_string()) && labels.contains(&"exhausted".to_string()),
        "{labels:?}"
    );
    // A damaged encoder file is refused by its sha256; centroids listed but not given too.
    let mut w = r(STYLE_ENCODER_FILE);
    w[100] ^= 1;
    assert!(matches!(
        StyleLibrary::from_files(&man, &r(STYLE_ENCODER_CONFIG), &w, Some(&r(STYLE_CENTROIDS_FILE))),
        Err(StudioError::File { .. })
    ));
    assert!(StyleLibrary::from_files(&man, &r(STYLE_ENCODER_CONFIG), &r(STYLE_ENCODER_FILE), None).is_err());

    let happy = StyleLibrary::resolve(Some(&lib), &man.name, &st("happy", ""), None).unwrap().unwrap();
    let tired = StyleLibrary::resolve(Some(&lib), &man.name, &st("exhausted", ""), None).unwrap().unwrap();
    let norm = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
    assert_eq!(happy.len(), 256);
    assert!((norm(&happy) - 1.0).abs() < 1e-3 && happy != tired);
    let e = StyleLibrary::resolve(Some(&lib), &man.name, &st("sleepy-ish", ""), None).unwrap_err();
    assert!(e.to_string().contains("unknown style label") && e.to_string().contains("happy"), "{e}");
    // A clip's style: the embedding of a dropped BVH through the shipped encoder.
    let tired_clip = motion::io::bvh::import_bvh(
        &std::fs::read_to_string(shared().join("data/bandai-namco/dataset-1/data/dataset-1_walk_tired_001.bvh"))
            .unwrap(),
    )
    .unwrap();
    let clip = lib.clip_embedding(&tired_clip.poses).unwrap();
    assert!((norm(&clip) - 1.0).abs() < 1e-3, "clip embedding norm {}", norm(&clip));
    let cos = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>();
    eprintln!(
        "tired walk clip: cosine to the exhausted centroid {:.3}, to the happy one {:.3}",
        cos(&clip, &tired),
        cos(&clip, &happy)
    );
    assert!(
        cos(&clip, &tired) > cos(&clip, &happy),
        "the tired walk's style is nearer the exhausted centroid than the happy one"
    );
    assert!(lib.clip_embedding(&tired_clip.poses[..3]).is_err());
    let e = StyleLibrary::resolve(Some(&lib), &man.name, &st("", "walk_tired.bvh"), None).unwrap_err();
    assert!(e.to_string().contains("not loaded"), "{e}");
    let from_clip =
        StyleLibrary::resolve(Some(&lib), &man.name, &st("", "walk_tired.bvh"), Some(&clip)).unwrap().unwrap();
    assert_eq!(from_clip, clip);

    // Style transfer of the walk runs to the end with the source's length; the style reaches
    // the model (another style, same seed: another motion).
    let inputs = |style: Vec<f32>| Inputs { source: Some(source.clone()), style: Some(style), ..Default::default() };
    let a = run(&m, &st("happy", ""), &inputs(happy.clone()));
    assert_eq!(a.poses.len(), source.len() - 1);
    assert!(a.poses.iter().flatten().flatten().all(|v| v.is_finite()));
    let b = run(&m, &st("exhausted", ""), &inputs(tired.clone()));
    let c = run(&m, &st("", "walk_tired.bvh"), &inputs(clip.clone()));
    assert!(
        max_diff(&a, &b) > 1e-4 && max_diff(&b, &c) > 1e-4,
        "the style changes the result: {} {}",
        max_diff(&a, &b),
        max_diff(&b, &c)
    );
    assert_eq!(max_diff(&a, &run(&m, &st("happy", ""), &inputs(happy.clone()))), 0.0, "seeded");
    // A wrong-sized embedding is a typed error.
    assert!(matches!(
        start(&m, &st("happy", ""), &inputs(vec![0.1; 10])),
        Err(StudioError::Input { what: "style", .. })
    ));
    // Style-based generation (style only) takes the recipe's length.
    let g = run(
        &m,
        &Recipe { task: "style".into(), frames: 50, steps: 2, seed: 1, style: "happy".into(), ..Default::default() },
        &Inputs { style: Some(happy), ..Default::default() },
    );
    assert_eq!(g.poses.len(), 50);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn trajectory_edit_meets_the_edited_pelvis_path() {
    let (dir, m) = exported("trajedit");
    let source = walk_poses();
    let ts = source.len() - 1;
    // The current motion's pelvis path, bent sideways more and more (as a drag would).
    let path: Vec<(usize, f32, f32)> = (0..ts)
        .step_by(2)
        .map(|f| {
            let p = source[f][0];
            (f, p[0] + 0.5 * (f as f32 / ts as f32).powi(2), p[2])
        })
        .collect();
    let edit = Recipe {
        task: "trajectory-edit".into(),
        frames: 120,
        steps: 3,
        seed: 5,
        path: path.clone(),
        ..Default::default()
    };
    let inputs = Inputs { source: Some(source.clone()), ..Default::default() };
    let off = |a: [f32; 3], x: f32, z: f32| ((a[0] - x).powi(2) + (a[2] - z).powi(2)).sqrt();
    let out = run(&m, &edit, &inputs);
    assert_eq!(out.poses.len(), ts, "an edit keeps the current motion's length, not `frames`");
    let worst = path.iter().map(|&(f, x, z)| off(out.poses[f][0], x, z)).fold(0f32, f32::max);
    eprintln!(
        "trajectory edit with projection: worst pelvis error {:.2} mm over {} path points",
        worst * 1000.0,
        path.len()
    );
    assert!(worst < 1e-3, "worst path error {worst} m");
    // The end of the edited path is 0.5 m beside the source: the result moved with it.
    let last = path.last().unwrap();
    assert!(off(out.poses[last.0][0], source[last.0][0][0], source[last.0][0][2]) > 0.3);
    // Without projection the untrained model only takes the path as a condition.
    let free = run(&m, &Recipe { no_hint_projection: true, ..edit.clone() }, &inputs);
    assert!(path.iter().any(|&(f, x, z)| off(free.poses[f][0], x, z) > 0.05));
    // With text.
    let enc = text::TextEncoder::load_f16(&text::weights::default_dir()).unwrap();
    let e = enc.encode("walk to the right").unwrap();
    let tok = e.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let tinputs = Inputs {
        text_tokens: Some((tok, e.ids.len())),
        source: Some(source.clone()),
        style: None,
        ..Default::default()
    };
    let tr = run(
        &m,
        &Recipe { task: "text-trajectory-edit".into(), text: "walk to the right".into(), ..edit.clone() },
        &tinputs,
    );
    let worst = path.iter().map(|&(f, x, z)| off(tr.poses[f][0], x, z)).fold(0f32, f32::max);
    assert!(tr.poses.len() == ts && worst < 1e-3, "text-trajectory-edit: {} frames, worst {worst} m", tr.poses.len());
    // Bad inputs: no current motion, a path point beyond the current motion, too few points.
    assert!(matches!(start(&m, &edit, &Inputs::default()), Err(StudioError::Input { what: "source", .. })));
    let beyond = Recipe { path: vec![(0, 0.0, 0.0), (ts, 1.0, 1.0)], ..edit.clone() };
    assert!(matches!(start(&m, &beyond, &inputs), Err(StudioError::Input { what: "path", .. })));
    let one = Recipe { path: vec![(0, 0.0, 0.0)], ..edit.clone() };
    assert!(matches!(start(&m, &one, &inputs), Err(StudioError::Input { what: "path", .. })));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn new_recipes_round_trip_through_a_share_link() {
    let poses = walk_poses();
    let motion = motion::JointMotion::new(20.0, poses[..80].to_vec());
    let recipes = [
        Recipe { task: "style-transfer".into(), steps: 10, seed: 3, style: "happy".into(), ..Default::default() },
        Recipe {
            task: "style-transfer".into(),
            steps: 10,
            seed: 3,
            style_clip: "walk_tired.bvh".into(),
            guidance: vec![1.5, 2.0],
            ..Default::default()
        },
        Recipe { task: "style".into(), frames: 80, steps: 10, style: "old".into(), ..Default::default() },
        Recipe {
            task: "text-trajectory-edit".into(),
            text: "walk to the right".into(),
            steps: 10,
            seed: 9,
            path: (0..64).map(|i| (i, 0.012 * i as f32, -0.345 + 0.02 * i as f32)).collect(),
            ..Default::default()
        },
    ];
    for r in &recipes {
        let json = serde_json::to_string(r).unwrap();
        let frag = studio::share::encode(&motion, &json).unwrap();
        let back = studio::share::decode(&frag).unwrap();
        let r2: Recipe = serde_json::from_str(&back.recipe).unwrap();
        assert_eq!(&r2, r, "{json}");
        eprintln!("{}: recipe {} bytes, link {} characters", r.task, json.len(), frag.len() + 1);
    }
    // Recipes without the style fields (older links) still read; empty style fields are not written.
    let old: Recipe = serde_json::from_str(r#"{"task":"text","frames":80,"steps":10,"seed":1}"#).unwrap();
    assert!(old.style.is_empty() && old.style_clip.is_empty());
    assert!(!serde_json::to_string(&old).unwrap().contains("style"));
}

/// The shown motion is one rigid skeleton: a hinted joint (the last of `chain`) meets its floor
/// point, or, where the limb cannot reach it, its chain from `chain[0]` is stretched straight
/// toward it. Returns the worst miss over the points within reach and how many were beyond it.
fn rigid_miss(poses: &[motion::Pose], pts: &[(usize, f32, f32)], chain: &[usize]) -> (f32, usize) {
    use motion::quat::{norm, sub};
    let reach: f32 = chain.windows(2).map(|w| norm(sub(poses[0][w[1]], poses[0][w[0]]))).sum();
    let end = *chain.last().unwrap();
    let (mut worst, mut out) = (0f32, 0);
    for &(f, x, z) in pts {
        let p = poses[f][end];
        let e = ((p[0] - x).powi(2) + (p[2] - z).powi(2)).sqrt();
        if e >= 1e-3 && (norm(sub(p, poses[f][chain[0]])) - reach).abs() < 1e-3 {
            out += 1;
        } else {
            worst = worst.max(e);
        }
    }
    (worst, out)
}

#[test]
fn a_hand_or_head_path_over_a_frame_window_is_met_and_the_pelvis_stays_free() {
    let (dir, m) = exported("joint-path");
    let off = |a: [f32; 3], x: f32, z: f32| ((a[0] - x).powi(2) + (a[2] - z).powi(2)).sqrt();
    // A left-hand path over frames 20..50 of a 60-frame target, one point every 3 frames.
    let path: Vec<(usize, f32, f32)> =
        (20..50).step_by(3).map(|f| (f, 0.4 + 0.02 * (f - 20) as f32, 0.3 - 0.01 * (f - 20) as f32)).collect();
    let hand = Recipe {
        task: "trajectory".into(),
        frames: 60,
        steps: 3,
        seed: 5,
        path: path.clone(),
        path_joint: "left_wrist".into(),
        path_window: Some((20, 50)),
        ..Default::default()
    };
    let wrist = motion::skeleton::JOINT_NAMES.iter().position(|n| *n == "left_wrist").unwrap();
    assert_eq!(wrist, 20);
    let out = run(&m, &hand, &Inputs::default());
    let (worst, beyond) = rigid_miss(&out.poses, &path, &[13, 16, 18, 20]);
    eprintln!(
        "left-wrist path with projection: worst error {:.3} mm over the {} of {} points the rigid arm reaches",
        worst * 1000.0,
        path.len() - beyond,
        path.len()
    );
    assert!(worst < 1e-3 && beyond < path.len(), "worst left-wrist error {worst} m ({beyond} points beyond reach)");
    // The path controls the hand, not the pelvis: the pelvis is nowhere near the hand's path.
    let pelvis_off = path.iter().map(|&(f, x, z)| off(out.poses[f][0], x, z)).fold(f32::INFINITY, f32::min);
    assert!(pelvis_off > 0.05, "the pelvis was moved onto the hand's path ({pelvis_off} m)");
    // The same recipe for the pelvis moves the pelvis instead.
    let pel = run(&m, &Recipe { path_joint: String::new(), ..hand.clone() }, &Inputs::default());
    assert!(path.iter().all(|&(f, x, z)| off(pel.poses[f][0], x, z) < 1e-3));
    // Without projection the untrained model only takes the hand path as a condition.
    let free = run(&m, &Recipe { no_hint_projection: true, ..hand.clone() }, &Inputs::default());
    assert!(path.iter().any(|&(f, x, z)| off(free.poses[f][wrist], x, z) > 0.05));

    // A head path drawn over the current motion (trajectory edit) on frames 10..40.
    let source = walk_poses();
    let ts = source.len() - 1;
    let head = 15;
    let hpath: Vec<(usize, f32, f32)> =
        (10..40).step_by(2).map(|f| (f, source[f][head][0] + 0.01 * (f - 10) as f32, source[f][head][2])).collect();
    let edit = Recipe {
        task: "trajectory-edit".into(),
        steps: 3,
        seed: 2,
        path: hpath.clone(),
        path_joint: "head".into(),
        path_window: Some((10, 40)),
        ..Default::default()
    };
    let inputs = Inputs { source: Some(source.clone()), ..Default::default() };
    let out = run(&m, &edit, &inputs);
    assert_eq!(out.poses.len(), ts);
    let (worst, beyond) = rigid_miss(&out.poses, &hpath, &[3, 6, 9, 12, 15]);
    eprintln!(
        "head path edit with projection: worst error {:.2} mm over the {} of {} points the spine reaches",
        worst * 1000.0,
        hpath.len() - beyond,
        hpath.len()
    );
    // The untrained model puts the pelvis anywhere, so the head may be out of the spine's reach
    // on every point: each is then approached with the spine stretched toward it.
    assert!(worst < 1e-3, "worst head error {worst} m over the reachable points ({beyond} beyond reach)");

    // Bad inputs are typed errors: an unknown joint, a window outside the clip or empty, a
    // point outside the window.
    match start(&m, &Recipe { path_joint: "left_elbow".into(), ..hand.clone() }, &Inputs::default()) {
        Err(StudioError::UnknownJoint { name }) => assert_eq!(name, "left_elbow"),
        other => panic!("expected UnknownJoint, got {:?}", other.err()),
    }
    assert!(matches!(
        start(&m, &Recipe { path_joint: "tail".into(), ..hand.clone() }, &Inputs::default()),
        Err(StudioError::UnknownJoint { .. })
    ));
    assert!(matches!(
        start(&m, &Recipe { path_window: Some((20, 61)), ..hand.clone() }, &Inputs::default()),
        Err(StudioError::PathWindow { start: 20, end: 61, frames: 60 })
    ));
    assert!(matches!(
        start(&m, &Recipe { path_window: Some((30, 30)), ..hand.clone() }, &Inputs::default()),
        Err(StudioError::PathWindow { .. })
    ));
    assert!(matches!(
        start(&m, &Recipe { path_window: Some((25, 50)), ..hand.clone() }, &Inputs::default()),
        Err(StudioError::Input { what: "path", .. })
    ));
    for j in PATH_JOINTS {
        assert_eq!(motion::skeleton::JOINT_NAMES[path_joint_index(j).unwrap()], j);
    }
    assert_eq!(path_joint_index("").unwrap(), 0);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn inbetweening_pins_the_poses_of_a_library_clip() {
    let (dir, m) = exported("library");
    // A library clip is a BVH the page imports; `motionlab studio` makes the library from the CMU
    // sample, so this test takes a dataset BVH of the same kind from the shared data.
    let name = "dataset-1_walk-left_normal_001.bvh";
    let text = std::fs::read_to_string(shared().join("data/bandai-namco/dataset-1/data").join(name)).unwrap();
    let clip = motion::io::bvh::import_bvh(&text).unwrap().poses;
    assert!(clip.len() >= 50, "{name}: {} frames", clip.len());
    let keys = vec![0usize, 25, 49];
    let recipe = Recipe {
        task: "inbetween".into(),
        frames: 60,
        steps: 3,
        seed: 8,
        keyframes: keys.clone(),
        keyframe_clip: name.into(),
        ..Default::default()
    };
    let out = run(&m, &recipe, &Inputs { source: Some(clip.clone()), ..Default::default() });
    // The pinned poses are the clip's, in the model's canonical frame.
    let (_, canonical) = motion::features::process(&clip, motion::features::ExtractMode::Hml3d).unwrap();
    for &k in &keys {
        for (j, (a, b)) in out.poses[k].iter().zip(&canonical[k]).enumerate() {
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            assert!(d < 1e-3, "keyframe {k} joint {j}: {d} m");
        }
    }
    // A pinned frame is a real pose (the wrists apart), the same as the canonical clip's.
    let span = |p: &motion::Pose| {
        let d =
            |a: [f32; 3], b: [f32; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        d(p[20], p[21])
    };
    assert!((span(&out.poses[25]) - span(&canonical[25])).abs() < 1e-3);
    assert!(span(&canonical[25]) > 0.1);
    // Without its poses, or with a keyframe beyond the clip: typed errors.
    assert!(matches!(start(&m, &recipe, &Inputs::default()), Err(StudioError::NoKeyframeClip { .. })));
    let short = Inputs { source: Some(clip[..30].to_vec()), ..Default::default() };
    assert!(matches!(start(&m, &recipe, &short), Err(StudioError::Input { what: "keyframes", .. })));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn recipes_without_the_joint_path_fields_still_read() {
    // A recipe written before paths of other joints, windows and library keyframes.
    let old: Recipe = serde_json::from_str(
        r#"{"task":"trajectory","frames":80,"steps":10,"seed":1,"path":[[0,0.0,0.0],[79,1.0,0.5]]}"#,
    )
    .unwrap();
    assert!(old.path_joint.is_empty() && old.path_window.is_none() && old.keyframe_clip.is_empty());
    assert_eq!(path_joint_index(&old.path_joint).unwrap(), 0);
    let json = serde_json::to_string(&old).unwrap();
    assert!(!json.contains("path_joint") && !json.contains("path_window") && !json.contains("keyframe_clip"), "{json}");
    // A new recipe round-trips through a share link with its fields.
    let poses = walk_poses();
    let motion = motion::JointMotion::new(20.0, poses[..60].to_vec());
    let r = Recipe { path_joint: "right_wrist".into(), path_window: Some((10, 70)), ..old.clone() };
    let frag = studio::share::encode(&motion, &serde_json::to_string(&r).unwrap()).unwrap();
    let back: Recipe = serde_json::from_str(&studio::share::decode(&frag).unwrap().recipe).unwrap();
    assert_eq!(back, r);
    let k = Recipe {
        task: "inbetween".into(),
        keyframes: vec![0, 40],
        keyframe_clip: "dataset-1_bye_normal_001.bvh".into(),
        ..old
    };
    let frag = studio::share::encode(&motion, &serde_json::to_string(&k).unwrap()).unwrap();
    let back: Recipe = serde_json::from_str(&studio::share::decode(&frag).unwrap().recipe).unwrap();
    assert_eq!(back, k);
}

/// Ground speed (m per frame) of each toe between frames where it is below 5 cm on both.
fn planted_toe_slides(m: &motion::JointMotion) -> Vec<f32> {
    let mut out = Vec::new();
    for toe in [10, 11] {
        for w in m.poses.windows(2) {
            let (a, b) = (w[0][toe], w[1][toe]);
            if a[1] < 0.05 && b[1] < 0.05 {
                out.push(((b[0] - a[0]).powi(2) + (b[2] - a[2]).powi(2)).sqrt());
            }
        }
    }
    out
}

#[test]
fn foot_lock_holds_planted_feet_of_the_shipped_model_still() {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../web/models/default"));
    let m = load(&dir);
    let enc = text::TextEncoder::load_f16(&text::weights::default_dir()).unwrap();
    let e = enc.encode("a person walks forward").unwrap();
    let tok = e.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let inputs = Inputs { text_tokens: Some((tok, e.ids.len())), source: None, style: None, ..Default::default() };
    let rec = Recipe {
        task: "text".into(),
        text: "a person walks forward".into(),
        frames: 80,
        steps: 10,
        seed: 1,
        ..Default::default()
    };
    let locked = run(&m, &rec, &inputs);
    let raw = run(&m, &Recipe { no_foot_lock: true, ..rec.clone() }, &inputs);
    let (l, r) = (planted_toe_slides(&locked), planted_toe_slides(&raw));
    assert!(!r.is_empty(), "the walk has planted frames");
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    let worst = |v: &[f32]| v.iter().copied().fold(0f32, f32::max);
    eprintln!(
        "planted toe slide, mm/frame: raw mean {:.2} worst {:.2} over {} frames; locked mean {:.2} worst {:.2} over {}",
        1e3 * mean(&r),
        1e3 * worst(&r),
        r.len(),
        1e3 * mean(&l),
        1e3 * worst(&l),
        l.len()
    );
    // The model slides planted feet by several m/s here, beyond what a leg can undo on every
    // frame (foot lock then scales a run down, see motion::footlock), so the bar is a quarter.
    assert!(mean(&l) < 0.75 * mean(&r), "foot lock cuts the planted toe's sliding by at least a quarter");
    // The pelvis is not touched.
    for (a, b) in locked.poses.iter().zip(&raw.poses) {
        assert_eq!(a[0], b[0]);
    }
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Joints dragged in the viewport (`Recipe::targets`) join a sketched path, pinned frames and a
/// path edit in one generation, and are met where they were placed (hint projection); a task
/// without a hint, an unknown joint or a target off the clip is a typed error.
#[test]
fn joint_targets_combine_with_paths_pins_and_path_edits() {
    let (dir, m) = exported("targets");
    let goal = |frame: usize, joint: &str, position: [f32; 3]| JointGoal { frame, joint: joint.into(), position };
    let wrist = motion::skeleton::JOINT_NAMES.iter().position(|n| *n == "right_wrist").unwrap();
    let head = motion::skeleton::JOINT_NAMES.iter().position(|n| *n == "head").unwrap();

    // A new motion: a pelvis path on the floor, the right hand raised on frame 30, the head low on 50.
    let path: Vec<(usize, f32, f32)> = (0..60).step_by(4).map(|f| (f, 0.0, f as f32 * 0.04)).collect();
    let recipe = Recipe {
        task: "trajectory".into(),
        frames: 60,
        steps: 3,
        seed: 4,
        path: path.clone(),
        targets: vec![goal(30, "right_wrist", [-0.3, 1.7, 1.3]), goal(50, "head", [0.0, 1.2, 2.0])],
        ..Default::default()
    };
    let out = run(&m, &recipe, &Inputs::default());
    assert!(dist(out.poses[30][wrist], [-0.3, 1.7, 1.3]) < 0.02, "wrist {:?}", out.poses[30][wrist]);
    assert!(dist(out.poses[50][head], [0.0, 1.2, 2.0]) < 0.02, "head {:?}", out.poses[50][head]);
    for &(f, x, z) in &path {
        let p = out.poses[f][0];
        assert!((p[0] - x).hypot(p[2] - z) < 0.02, "pelvis on frame {f}: {p:?}, path ({x}, {z})");
    }

    // In-betweening on the shipped model (a random model's body between the pins can be anywhere,
    // out of a hand's reach of any target): the pinned poses stay, and a hand raised 30 cm on a
    // frame between them, as a person drags it on the in-between they were shown, is met. The
    // current motion is canonical, as the page's generated motions are.
    let shipped = load(&PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../web/models/default")));
    let walk = walk_poses();
    let (_, canonical) = motion::features::process(&walk, motion::features::ExtractMode::Hml3d).unwrap();
    let up = |p: [f32; 3]| [p[0], p[1] + 0.3, p[2]];
    let mut recipe = Recipe {
        task: "inbetween".into(),
        frames: 60,
        steps: 10,
        seed: 5,
        keyframes: vec![0, 59],
        ..Default::default()
    };
    let shown = run(&shipped, &recipe, &Inputs { source: Some(canonical.clone()), ..Default::default() });
    let target = up(shown.poses[30][wrist]);
    recipe.targets = vec![goal(30, "right_wrist", target)];
    let out = run(&shipped, &recipe, &Inputs { source: Some(canonical.clone()), ..Default::default() });
    assert!(dist(out.poses[30][wrist], target) < 0.02, "wrist {:?} against {target:?}", out.poses[30][wrist]);
    for k in [0, 59] {
        assert!(dist(out.poses[k][head], canonical[k][head]) < 1e-3, "pinned frame {k}");
    }

    // A path edit ("Edit the path" keeps the current motion's pelvis path): the target is where
    // it was placed over the current motion, not in the model's canonical frame.
    let own: Vec<(usize, f32, f32)> =
        (0..walk.len() - 1).step_by(4).map(|f| (f, walk[f][0][0], walk[f][0][2])).collect();
    let recipe = Recipe {
        task: "trajectory-edit".into(),
        frames: 0,
        steps: 3,
        seed: 6,
        path: own,
        targets: vec![goal(40, "right_wrist", up(walk[40][wrist]))],
        ..Default::default()
    };
    let target = up(walk[40][wrist]);
    let out = run(&shipped, &recipe, &Inputs { source: Some(walk.clone()), ..Default::default() });
    assert!(
        dist(out.poses[40][wrist], target) < 0.03,
        "path edit: wrist {:?} against {target:?}",
        out.poses[40][wrist]
    );
    // The path bent too (a sideways bow of up to 0.4 m), with and without the target: the pelvis
    // meets the bent path either way.
    let n = (walk.len() - 1) as f32;
    let bent: Vec<(usize, f32, f32)> = (0..walk.len() - 1)
        .step_by(4)
        .map(|f| (f, walk[f][0][0] + 0.4 * (std::f32::consts::PI * f as f32 / n).sin(), walk[f][0][2]))
        .collect();
    for with_target in [false, true] {
        let r = Recipe {
            path: bent.clone(),
            targets: if with_target { recipe.targets.clone() } else { vec![] },
            ..recipe.clone()
        };
        let out = run(&shipped, &r, &Inputs { source: Some(walk.clone()), ..Default::default() });
        let worst =
            bent.iter().map(|&(f, x, z)| (out.poses[f][0][0] - x).hypot(out.poses[f][0][2] - z)).fold(0f32, f32::max);
        assert!(worst < 1e-3, "bent path edit, target {with_target}: pelvis {worst} m off the path");
        if with_target {
            assert!(dist(out.poses[40][wrist], target) < 0.03, "bent path edit: wrist {:?}", out.poses[40][wrist]);
        }
    }
    // A path redrawn a metre to the side, starting there: the whole motion starts there (no jump
    // on the first frames) and walks it.
    let moved: Vec<(usize, f32, f32)> =
        (0..walk.len() - 1).step_by(4).map(|f| (f, walk[f][0][0] + 1.0, walk[f][0][2])).collect();
    let out = run(
        &shipped,
        &Recipe { path: moved.clone(), targets: vec![], ..recipe.clone() },
        &Inputs { source: Some(walk.clone()), ..Default::default() },
    );
    let worst =
        moved.iter().map(|&(f, x, z)| (out.poses[f][0][0] - x).hypot(out.poses[f][0][2] - z)).fold(0f32, f32::max);
    let jump = (out.poses[1][0][0] - out.poses[0][0][0]).hypot(out.poses[1][0][2] - out.poses[0][0][2]);
    assert!(worst < 1e-3 && jump < 0.1, "a redrawn path: pelvis {worst} m off, {jump} m between frames 0 and 1");

    // Typed errors.
    let text =
        Recipe { task: "text".into(), text: "a person waves".into(), frames: 60, steps: 3, ..Default::default() };
    let with = |r: &Recipe, g: JointGoal| Recipe { targets: vec![g], ..r.clone() };
    let tokens = Inputs { text_tokens: Some((vec![0.0; TEXT_DIM], 1)), ..Default::default() };
    assert!(matches!(
        start(&m, &with(&text, goal(3, "head", [0.0, 1.6, 0.0])), &tokens),
        Err(StudioError::Input { what: "joint targets", .. })
    ));
    let traj = Recipe { task: "trajectory".into(), frames: 60, steps: 3, ..Default::default() };
    assert!(matches!(
        start(&m, &with(&traj, goal(3, "left_knee", [0.0, 0.5, 0.0])), &Inputs::default()),
        Err(StudioError::UnknownJoint { .. })
    ));
    for bad in
        [goal(60, "head", [0.0, 1.6, 0.0]), goal(3, "head", [0.0, f32::NAN, 0.0]), goal(3, "head", [1e4, 1.6, 0.0])]
    {
        assert!(
            matches!(
                start(&m, &with(&traj, bad.clone()), &Inputs::default()),
                Err(StudioError::Input { what: "joint targets", .. })
            ),
            "{bad:?}"
        );
    }
    // Neither a path nor a target: the path task says what it needs.
    assert!(matches!(start(&m, &traj, &Inputs::default()), Err(StudioError::Input { what: "path", .. })));
    // A recipe with targets reads back from its JSON (links carry it).
    let r = with(&traj, goal(3, "head", [0.0, 1.6, 0.0]));
    let back: Recipe = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
    assert_eq!(back, r);
    std::fs::remove_dir_all(&dir).ok();
}
