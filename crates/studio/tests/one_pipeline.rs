//! One generation pipeline: the same recipe and seed give the same motion through the CLI's path
//! (`generation::Model::load` of a web model directory, a `generation::Request` built as
//! `motionlab generate` builds it) and the studio engine (the page's bytes, a [`Recipe`]), within
//! 1e-4 m, for text with CFG, a floor path with hint projection, in-betweening with hint
//! projection, a text edit with 3-pass CFG, and every other task the page offers (unconditional,
//! a regenerated range, text + keyframes, text + a warped path, a path edit, style, style transfer),
//! on a random mft-tiny. No shared data or text
//! encoder needed: statistics, instructions and token states are synthetic.
//!
//! With `MOTIONLAB_PIPELINE_JOINTS=FILE` the joints of every case are also written to FILE as
//! JSON (to compare against another build of the same cases).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use data::task::Task;
use generation::bundle::{sha256_hex, INSTRUCTIONS_FILE, MANIFEST_FILE, STATS_FILE, TEXT_DIM, WEB_FORMAT, WEB_WEIGHTS};
use generation::{HintPoint, Request};
use motion::features::{extract_features, ExtractMode, FEATURE_DIM};
use motion::skeleton::max_joint_distance;
use motion::{Pose, NUM_JOINTS};
use studio::engine::{convert_safetensors, start, Inputs, Manifest, ManifestFile, Model, Recipe};

fn serialize(t: Vec<(String, Tensor)>) -> Vec<u8> {
    safetensors::tensor::serialize(t, None).unwrap()
}

/// A random mft-tiny web model directory with plausible synthetic statistics.
fn write_model(dir: &Path) -> Manifest {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let cfg = mft::MftConfig::named("mft-tiny").unwrap();
    let vm = candle_nn::VarMap::new();
    mft::Mft::init_seeded(&vm, &cfg, 11, &Device::Cpu).unwrap();
    let f16 = convert_safetensors(&mft::checkpoint::weights_to_bytes(&vm).unwrap(), DType::F16).unwrap();
    let dev = Device::Cpu;
    let mean: Vec<f32> = (0..FEATURE_DIM).map(|i| ((i * 37) % 19) as f32 / 190.0 - 0.05).collect();
    let std: Vec<f32> = (0..FEATURE_DIM).map(|i| 0.05 + ((i * 13) % 7) as f32 / 70.0).collect();
    let jm: Vec<f32> = (0..NUM_JOINTS * 3).map(|i| if i % 3 == 1 { 0.9 + (i % 5) as f32 * 0.1 } else { 0.0 }).collect();
    let js: Vec<f32> = (0..NUM_JOINTS * 3).map(|i| 0.2 + (i % 4) as f32 * 0.1).collect();
    let stats = serialize(vec![
        ("mean".into(), Tensor::from_vec(mean, FEATURE_DIM, &dev).unwrap()),
        ("std".into(), Tensor::from_vec(std, FEATURE_DIM, &dev).unwrap()),
        ("joint_mean".into(), Tensor::from_vec(jm, (NUM_JOINTS, 3), &dev).unwrap()),
        ("joint_std".into(), Tensor::from_vec(js, (NUM_JOINTS, 3), &dev).unwrap()),
    ]);
    let instr = serialize(
        Task::ALL
            .iter()
            .enumerate()
            .map(|(i, t)| {
                (
                    t.cli_name().to_string(),
                    Tensor::from_vec(
                        (0..TEXT_DIM).map(|j| ((i * 31 + j * 7) % 17) as f32 / 8.0 - 1.0).collect::<Vec<f32>>(),
                        TEXT_DIM,
                        &dev,
                    )
                    .unwrap(),
                )
            })
            .collect(),
    );
    let mut files = Vec::new();
    for (name, bytes) in [(WEB_WEIGHTS, &f16), (STATS_FILE, &stats), (INSTRUCTIONS_FILE, &instr)] {
        std::fs::write(dir.join(name), bytes).unwrap();
        files.push(ManifestFile { name: name.into(), bytes: bytes.len() as u64, sha256: sha256_hex(bytes) });
    }
    let m = Manifest {
        format: WEB_FORMAT.into(),
        name: "pipeline".into(),
        config: cfg,
        trained: false,
        origin: "random:mft-tiny:11".into(),
        files,
        text_following: None,
    };
    std::fs::write(dir.join(MANIFEST_FILE), serde_json::to_string_pretty(&m).unwrap()).unwrap();
    m
}

fn tokens() -> (Vec<f32>, usize) {
    let l = 6;
    ((0..l * TEXT_DIM).map(|i| ((i * 13) % 23) as f32 / 11.0 - 1.0).collect(), l)
}

#[test]
fn the_cli_path_and_the_studio_engine_give_the_same_motion() {
    let dir = std::env::temp_dir().join(format!("motionlab-pipeline-{}", std::process::id()));
    let man = write_model(&dir);
    let all = every_case(&dir, &man);
    for (name, poses) in &all {
        assert!(poses.iter().flatten().flatten().all(|v| v.is_finite()), "{name}: finite");
    }
    if let Some(out) = std::env::var_os("MOTIONLAB_PIPELINE_JOINTS") {
        let json: HashMap<&str, &Vec<Pose>> = all.iter().map(|(n, p)| (*n, p)).collect();
        std::fs::write(PathBuf::from(out), serde_json::to_string(&json).unwrap()).unwrap();
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The same cases with the shipped default model (whose motions are humanoid, so the BVH
/// importer takes them): every case's shown motion is one rigid skeleton, and its BVH and JSON
/// files read back as it, every frame: what the page plays is what the files hold.
#[test]
fn every_task_of_the_shipped_model_is_one_rigid_motion_that_its_files_hold() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../web/models/default");
    let man = Manifest::from_json(&std::fs::read(dir.join(MANIFEST_FILE)).unwrap()).unwrap();
    let all = every_case(&dir, &man);
    assert!(all.len() >= 15, "{} cases", all.len());
    for (name, poses) in &all {
        let m = motion::JointMotion::new(motion::FPS, poses.clone());
        let spread = motion::rigid::bone_length_spread(&m).iter().cloned().fold(0.0, f32::max);
        assert!(spread < 1e-4, "{name}: bone lengths vary by {spread} m");
        let bvh = motion::io::bvh::import_bvh(&motion::io::bvh_export::export_bvh(&m))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let json = motion::io::json::import_json(&motion::io::json::export_json(&m)).unwrap();
        assert_eq!(bvh.poses.len(), m.poses.len(), "{name}: no frame lost");
        let (db, dj) = (max_joint_distance(&bvh.poses, poses), max_joint_distance(&json.poses, poses));
        eprintln!("{name}: rigid to {spread:.1e} m; BVH round trip {db:.1e} m, JSON {dj:.1e} m");
        assert!(db < 1e-3 && dj < 1e-3, "{name}: BVH {db} m, JSON {dj} m");
    }
    // Written on other rigs (a Bandai-Namco capture, the CC and Biovision fixtures): the file reads
    // back with every limb bone (shoulder to wrist, hip to toe) pointing as in the shown motion
    // (the rig keeps its own bone lengths, so directions are what must match; the bones from the
    // pelvis and the chest to the hips, collars and neck sit where the rig's own branches have
    // them, and are printed).
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../motion/tests/fixtures");
    let bandai = testdata::shared().join("data/bandai-namco/dataset-1/data/dataset-1_walk_normal_001.bvh");
    for rig_path in [bandai, fixtures.join("cc_mini.bvh"), fixtures.join("biovision_mini.bvh")] {
        let text = std::fs::read_to_string(&rig_path).unwrap_or_else(|e| panic!("{}: {e}", rig_path.display()));
        let rig = motion::io::bvh::parse_bvh(&text).unwrap();
        let (_, map) = motion::io::bvh::import_bvh_with_report(&text).unwrap();
        let placed: Vec<bool> = map.joints.iter().map(|j| !j.source.starts_with("ahead of")).collect();
        let label = rig_path.file_name().unwrap().to_string_lossy().to_string();
        let (mut worst_all, mut branch_all) = (0f32, 0f32);
        for (name, poses) in all.iter().filter(|(n, _)| !n.starts_with("studio:")) {
            let m = motion::JointMotion::new(motion::FPS, poses.clone());
            let out =
                motion::io::bvh_rig::export_on_rig(&m, &rig, &motion::io::bvh_rig::RigOptions { fps: Some(20.0) })
                    .unwrap_or_else(|e| panic!("{label}, {name}: {e}"));
            let back = motion::io::bvh::import_bvh(&out.text).unwrap();
            assert_eq!(back.poses.len(), m.poses.len(), "{label}, {name}: frames");
            const LIMBS: [usize; 12] = [4, 5, 7, 8, 10, 11, 16, 17, 18, 19, 20, 21];
            let mut worst = 0f32;
            let mut per = [0f32; NUM_JOINTS];
            for (a, b) in m.poses.iter().zip(&back.poses) {
                for j in 1..NUM_JOINTS {
                    let p = motion::skeleton::PARENTS[j];
                    if !(placed[j] && placed[p]) {
                        continue;
                    }
                    let (u, v) = (motion::quat::sub(a[j], a[p]), motion::quat::sub(b[j], b[p]));
                    let c = motion::quat::dot(u, v) / (motion::quat::norm(u) * motion::quat::norm(v)).max(1e-9);
                    let d = c.clamp(-1.0, 1.0).acos().to_degrees();
                    per[j] = per[j].max(d);
                    if LIMBS.contains(&j) {
                        worst = worst.max(d);
                    }
                }
            }
            let branches =
                per.iter().enumerate().filter(|(j, _)| !LIMBS.contains(j)).map(|(_, d)| *d).fold(0.0, f32::max);
            branch_all = branch_all.max(branches);
            worst_all = worst_all.max(worst);
            assert!(worst < 2.0, "{label}, {name}: a limb bone is {worst:.2}° off");
        }
        eprintln!(
            "on the rig {label}: every task's limb bones within {worst_all:.2}° of the shown motion (branch bones, the rig's own: {branch_all:.1}°)"
        );
    }
}

/// Every case through the CLI's path and the studio engine on the model in `dir`; asserts they
/// agree and returns the joints of each (both paths of the first four cases, the CLI's after).
fn every_case(dir: &Path, man: &Manifest) -> Vec<(&'static str, Vec<Pose>)> {
    // The CLI's model: the directory read natively. The page's: the fetched bytes.
    let cli = Model::load(dir).unwrap();
    let r = |n: &str| std::fs::read(dir.join(n)).unwrap();
    let page = Model::from_web_files(man, &r(WEB_WEIGHTS), &r(STATS_FILE), &r(INSTRUCTIONS_FILE)).unwrap();
    let studio = |recipe: &Recipe, inputs: &Inputs| -> Vec<Pose> {
        let mut g = start(&page, recipe, inputs).unwrap();
        while !g.step(&page).unwrap() {}
        g.finish(&page).unwrap().poses
    };
    // `motionlab generate`: hint projection and foot locking on by default.
    let base = Request { frames: 60, steps: 4, seed: 5, hint_projection: true, foot_lock: true, ..Default::default() };
    // What `motionlab generate` writes: the shown motion (one rigid skeleton).
    let run_cli = |task: Task, req: &Request| -> Vec<Pose> {
        cli.generate_detail(task, req, &mut |_, _| true).unwrap().shown().motion.poses
    };
    let mut all: Vec<(&str, Vec<Pose>)> = Vec::new();

    // Text with CFG (2 passes).
    let recipe = Recipe {
        task: "text".into(),
        text: "a person walks".into(),
        frames: 60,
        steps: 4,
        seed: 5,
        ..Default::default()
    };
    let a = run_cli(Task::Text, &Request { text_tokens: Some(tokens()), ..base.clone() });
    let b = studio(&recipe, &Inputs { text_tokens: Some(tokens()), ..Default::default() });
    let d = max_joint_distance(&a, &b);
    eprintln!("text (CFG): CLI path vs studio engine, max joint distance {d:.2e} m");
    assert!(d < 1e-4, "text: {d} m");
    all.push(("cli:text", a.clone()));
    all.push(("studio:text", b));
    let walked = a;

    // A floor path of the pelvis with hint projection (the page's heights are placeholders).
    let path: Vec<(usize, f32, f32)> = (0..60).step_by(6).map(|f| (f, 0.02 * f as f32, 0.01 * f as f32)).collect();
    let recipe =
        Recipe { task: "trajectory".into(), frames: 60, steps: 4, seed: 6, path: path.clone(), ..Default::default() };
    let points: Vec<HintPoint> =
        path.iter().map(|&(f, x, z)| HintPoint::on_floor(f, 0, [x, cli.joint_stats.mean[0][1], z])).collect();
    let a = run_cli(Task::Trajectory, &Request { hint_points: Some(points), seed: 6, ..base.clone() });
    let b = studio(&recipe, &Inputs::default());
    let d = max_joint_distance(&a, &b);
    eprintln!("trajectory (hint projection): max joint distance {d:.2e} m");
    assert!(d < 1e-4, "trajectory: {d} m");
    for &(f, x, z) in &path {
        assert!(((a[f][0][0] - x).powi(2) + (a[f][0][2] - z).powi(2)).sqrt() < 1e-3, "path point on frame {f} is met");
    }
    all.push(("cli:trajectory", a));
    all.push(("studio:trajectory", b));

    // In-betweening of the text motion's poses (hint projection onto whole poses).
    let keys = vec![0, 20, 50];
    let recipe = Recipe {
        task: "inbetween".into(),
        frames: 59,
        steps: 4,
        seed: 7,
        keyframes: keys.clone(),
        ..Default::default()
    };
    // The poses pinned are the motion's own, as the page pins the current motion's (the CLI
    // would recover them from a --source file, canonicalising a motion that is not).
    let rows = extract_features(&walked, ExtractMode::Hml3d).unwrap();
    let req = Request {
        keyframes: Some(keys),
        keyframe_poses: Some(walked.clone()),
        source: Some(rows),
        frames: 59,
        seed: 7,
        ..base.clone()
    };
    let a = run_cli(Task::Inbetween, &req);
    let b = studio(&recipe, &Inputs { source: Some(walked.clone()), ..Default::default() });
    let d = max_joint_distance(&a, &b);
    eprintln!("inbetween (hint projection): max joint distance {d:.2e} m");
    assert!(d < 1e-4, "inbetween: {d} m");
    all.push(("cli:inbetween", a));
    all.push(("studio:inbetween", b));

    // A text edit of that motion: editing CFG, 3 passes.
    let recipe = Recipe {
        task: "text-edit".into(),
        text: "raise the left hand".into(),
        frames: 60,
        steps: 4,
        seed: 8,
        ..Default::default()
    };
    let rows = extract_features(&walked, ExtractMode::Hml3d).unwrap();
    let a =
        run_cli(Task::TextEdit, &Request { text_tokens: Some(tokens()), source: Some(rows), seed: 8, ..base.clone() });
    let b = studio(
        &recipe,
        &Inputs { text_tokens: Some(tokens()), source: Some(walked.clone()), style: None, ..Default::default() },
    );
    let d = max_joint_distance(&a, &b);
    eprintln!("text-edit (3-pass CFG): max joint distance {d:.2e} m");
    assert!(d < 1e-4, "text-edit: {d} m");
    all.push(("cli:text-edit", a));
    all.push(("studio:text-edit", b));

    // The other tasks, each as `motionlab generate` builds its request and as the page's recipe.
    let style: Vec<f32> = {
        let v: Vec<f32> = (0..cli.config.style_dim).map(|i| ((i * 5) % 11) as f32 - 5.0).collect();
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.into_iter().map(|x| x / n).collect()
    };
    let (rows, canonical) = motion::features::process(&walked, ExtractMode::Hml3d).unwrap();
    let source_inputs = Inputs { source: Some(walked.clone()), ..Default::default() };
    let floor_points = |heights: &dyn Fn(usize) -> f32| -> Vec<HintPoint> {
        path.iter().map(|&(f, x, z)| HintPoint::on_floor(f, 0, [x, heights(f), z])).collect()
    };
    let mean_height = cli.joint_stats.mean[0][1];
    let cases: Vec<(&str, Task, Request, Recipe, Inputs)> = vec![
        (
            "unconditional",
            Task::Unconditional,
            Request { seed: 9, ..base.clone() },
            Recipe { task: "unconditional".into(), frames: 60, steps: 4, seed: 9, ..Default::default() },
            Inputs::default(),
        ),
        (
            "masked (frames 10-30 regenerated)",
            Task::MaskedReconstruction,
            Request {
                source: Some(rows.clone()),
                source_range: Some((10, 30)),
                frames: rows.len(),
                seed: 10,
                ..base.clone()
            },
            Recipe {
                task: "masked".into(),
                range: Some((10, 30)),
                frames: 60,
                steps: 4,
                seed: 10,
                ..Default::default()
            },
            Inputs { source: Some(walked.clone()), ..Default::default() },
        ),
        (
            "text-inbetween",
            Task::TextInbetween,
            Request {
                text_tokens: Some(tokens()),
                keyframes: Some(vec![0, 30]),
                keyframe_poses: Some(walked.clone()),
                source: Some(rows.clone()),
                seed: 11,
                ..base.clone()
            },
            Recipe {
                task: "text-inbetween".into(),
                keyframes: vec![0, 30],
                frames: 60,
                steps: 4,
                seed: 11,
                ..Default::default()
            },
            Inputs { text_tokens: Some(tokens()), ..source_inputs.clone() },
        ),
        (
            "text-trajectory (path walked by warping)",
            Task::TextTrajectory,
            Request {
                text_tokens: Some(tokens()),
                hint_points: Some(floor_points(&|_| mean_height)),
                path_mode: generation::PathMode::Auto,
                seed: 12,
                ..base.clone()
            },
            Recipe {
                task: "text-trajectory".into(),
                path: path.clone(),
                frames: 60,
                steps: 4,
                seed: 12,
                ..Default::default()
            },
            Inputs { text_tokens: Some(tokens()), ..Default::default() },
        ),
        // The page draws a path edit over the current motion where it stands and moves it into the
        // model's canonical frame; the CLI's hint is in that frame. A canonical current motion makes
        // the two the same request, up to rounding (1e-6 m) of the page's move into that frame.
        // Foot locking is left off here: its contacts are a 5 cm threshold on the toe, and the
        // random model's toes hover at it, so that rounding can make or end a contact (measured:
        // one run of frames 39-44 on the page and not in the CLI, 0.61 m apart). The lock is the
        // same call on both paths, compared bit for bit by every other case.
        (
            "trajectory-edit",
            Task::TrajectoryEdit,
            Request {
                source: Some(rows.clone()),
                hint_points: Some(floor_points(&|f| canonical[f][0][1])),
                frames: rows.len(),
                seed: 13,
                foot_lock: false,
                ..base.clone()
            },
            Recipe {
                task: "trajectory-edit".into(),
                no_foot_lock: true,
                path: path.clone(),
                frames: 60,
                steps: 4,
                seed: 13,
                ..Default::default()
            },
            Inputs { source: Some(canonical.clone()), ..Default::default() },
        ),
        (
            "style",
            Task::Style,
            Request { style: Some(style.clone()), seed: 14, ..base.clone() },
            Recipe { task: "style".into(), frames: 60, steps: 4, seed: 14, ..Default::default() },
            Inputs { style: Some(style.clone()), ..Default::default() },
        ),
        (
            "style-transfer",
            Task::StyleTransfer,
            Request {
                source: Some(rows.clone()),
                style: Some(style.clone()),
                frames: rows.len(),
                seed: 15,
                ..base.clone()
            },
            Recipe { task: "style-transfer".into(), frames: 60, steps: 4, seed: 15, ..Default::default() },
            Inputs { style: Some(style.clone()), ..source_inputs.clone() },
        ),
    ];
    for (name, task, req, recipe, inputs) in cases {
        let a = run_cli(task, &req);
        let b = studio(&recipe, &inputs);
        let d = max_joint_distance(&a, &b);
        eprintln!("{name}: CLI path vs studio engine, max joint distance {d:.2e} m");
        assert!(d < 1e-4, "{name}: {d} m");
        all.push((task.cli_name(), a));
    }

    all
}
