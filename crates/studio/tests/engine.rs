//! The web model directory end to end: export a randomly initialised mft-tiny with statistics
//! from dataset BVH clips, load it as the page does, and check the stepwise sampler against
//! `mft::sampler::sample`.

use std::path::PathBuf;

use candle_core::{DType, Device, Tensor};
use mft::sampler::{sample, Guidance, SampleRequest, StackMode};
use studio::engine::*;
use studio::export::{export_web, ExportOptions, WeightsSource};

fn shared() -> PathBuf {
    std::env::var_os("MOTIONLAB_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared")))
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

fn load(dir: &std::path::Path) -> WebModel {
    let m = Manifest::from_json(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    let r = |n: &str| std::fs::read(dir.join(n)).unwrap();
    WebModel::from_files(&m, &r(MFT_FILE), &r(STATS_FILE), &r(INSTRUCTIONS_FILE)).unwrap()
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
    assert!(matches!(man.verify(MFT_FILE, &w), Err(StudioError::File { .. })));

    let m = load(&dir);
    let recipe = Recipe { task: "unconditional".into(), frames: 40, steps: 4, seed: 3, ..Default::default() };
    let mut g = Generation::new(&m, &recipe, &Inputs::default()).unwrap();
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
    let instr = Tensor::from_vec(m.instructions[&data::task::Task::Unconditional].clone(), (1, TEXT_DIM), &dev).unwrap();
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
    let diff = (x - g.sample()).unwrap().abs().unwrap().max_all().unwrap().to_dtype(DType::F32).unwrap().to_scalar::<f32>().unwrap();
    assert!(diff < 1e-5, "stepwise and sampler differ by {diff}");
    let motion = g.finish(&m).unwrap();
    assert_eq!(motion.poses.len(), 40);
    assert!(motion.poses.iter().flatten().flatten().all(|v| v.is_finite()));

    // Text generation with guidance and a text-edit of that motion both run to the end.
    let enc = text::TextEncoder::load_f16(&text::weights::default_dir()).unwrap();
    let e = enc.encode("a person walks forward").unwrap();
    let l = e.ids.len();
    let tok = e.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let inputs = Inputs { text_tokens: Some((tok.clone(), l)), source: None };
    let rec = Recipe { task: "text".into(), text: "a person walks forward".into(), frames: 60, steps: 2, seed: 1, ..Default::default() };
    let mut g = Generation::new(&m, &rec, &inputs).unwrap();
    while !g.step(&m).unwrap() {}
    let walked = g.finish(&m).unwrap();
    let edit = Recipe { task: "text-edit".into(), text: "raise the left hand".into(), frames: 60, steps: 2, seed: 1, ..Default::default() };
    let mut g = Generation::new(&m, &edit, &Inputs { text_tokens: Some((tok, l)), source: Some(walked.poses.clone()) }).unwrap();
    while !g.step(&m).unwrap() {}
    assert_eq!(g.finish(&m).unwrap().poses.len(), 60);
    // Regenerating a range keeps the length; in-betweening pins poses.
    let masked = Recipe { task: "masked".into(), frames: 0, steps: 2, seed: 1, range: Some((10, 30)), ..Default::default() };
    let mut g = Generation::new(&m, &masked, &Inputs { text_tokens: None, source: Some(walked.poses.clone()) }).unwrap();
    while !g.step(&m).unwrap() {}
    assert_eq!(g.finish(&m).unwrap().poses.len(), 59);
    // Bad recipes are typed errors.
    let bad = Recipe { task: "text".into(), frames: 500, steps: 2, ..Default::default() };
    assert!(matches!(Generation::new(&m, &bad, &inputs), Err(StudioError::Input { what: "frames", .. })));
    let bad = Recipe { task: "inbetween".into(), frames: 60, steps: 2, keyframes: vec![100], ..Default::default() };
    assert!(matches!(
        Generation::new(&m, &bad, &Inputs { text_tokens: None, source: Some(walked.poses.clone()) }),
        Err(StudioError::Input { what: "keyframes", .. })
    ));
    // A drawn floor path and pinned keyframes are met exactly (hint projection), the path's
    // placeholder height is not forced; without projection the random model ignores them.
    let path: Vec<(usize, f32, f32)> = (0..60).step_by(5).map(|f| (f, 0.03 * f as f32, -0.01 * f as f32)).collect();
    let traj = Recipe { task: "trajectory".into(), frames: 60, steps: 3, seed: 2, path: path.clone(), ..Default::default() };
    let run = |r: &Recipe, inputs: &Inputs| {
        let mut g = Generation::new(&m, r, inputs).unwrap();
        while !g.step(&m).unwrap() {}
        g.finish(&m).unwrap()
    };
    let off = |a: [f32; 3], x: f32, z: f32| ((a[0] - x).powi(2) + (a[2] - z).powi(2)).sqrt();
    let met = run(&traj, &Inputs::default());
    for &(f, x, z) in &path {
        assert!(off(met.poses[f][0], x, z) < 1e-3, "path point on frame {f}: {:?}", met.poses[f][0]);
    }
    let free = run(&Recipe { no_hint_projection: true, ..traj.clone() }, &Inputs::default());
    assert!(path.iter().any(|&(f, x, z)| off(free.poses[f][0], x, z) > 0.05), "without projection the path is only a condition");
    let inb = Recipe { task: "inbetween".into(), frames: 59, steps: 3, seed: 2, keyframes: vec![0, 20, 58], ..Default::default() };
    let pinned = run(&inb, &Inputs { text_tokens: None, source: Some(walked.poses.clone()) });
    for &k in &[0usize, 20, 58] {
        for j in 0..22 {
            let (a, b) = (pinned.poses[k][j], walked.poses[k][j]);
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            assert!(d < 1e-3, "keyframe {k} joint {j}: {d} m");
        }
    }
    let unfinished = Generation::new(&m, &recipe, &Inputs::default()).unwrap();
    assert!(matches!(unfinished.finish(&m), Err(StudioError::Cancelled { step: 0, steps: 4 })));
    std::fs::remove_dir_all(&dir).ok();
}
