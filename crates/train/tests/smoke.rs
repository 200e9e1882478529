//! Train mft-tiny for a few steps, resume, generate from the checkpoint, refuse wrong inputs.

mod common;

use std::sync::atomic::AtomicBool;

use data::curriculum::CurriculumConfig;
use data::task::Task;
use generation::{parse_hint_json, Generation, Model, Request};
use mft::MftConfig;
use motion::features::recover_joints;
use motion::io::{bvh, bvh_export, json};
use motion::JointMotion;
use train::set::Selection;
use train::trainer::{train, StopReason, TrainOptions};

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("motionlab-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn count_rows(path: &std::path::Path) -> usize {
    std::fs::read_to_string(path).unwrap().lines().count() - 1
}

#[test]
fn train_resume_generate() {
    let set = common::tiny_set();
    let texts = common::text_table(&set.all_texts());
    let cfg = MftConfig::named("mft-tiny").unwrap();
    let dir = tmpdir("smoke");
    let mut opts = TrainOptions::new(&dir);
    opts.batch = 4;
    opts.max_steps = Some(3);
    opts.progress = false;
    opts.val_items = 4;
    // A schedule so short that three steps cross stage boundaries and a validation.
    opts.curriculum = CurriculumConfig { schedule_scale: 1e-6, eval_every_epochs: 100.0, ..Default::default() };
    let all = Selection::all(&set);
    let stop = AtomicBool::new(false);
    let s1 = train(&set, &texts, &all, &all, &cfg, &opts, &stop).unwrap();
    assert_eq!((s1.start_step, s1.end_step, s1.stopped_by), (0, 3, StopReason::Steps));
    assert_eq!(s1.samples_seen, 12);
    for f in [
        "config.json",
        "model.safetensors",
        "optimizer.safetensors",
        "stats.safetensors",
        "instructions.safetensors",
        "train_state.json",
        "losses.csv",
        "validation.csv",
        "losses.png",
    ] {
        assert!(dir.join(f).exists(), "{f} written");
    }
    let state = train::checkpoint::read_state(&dir).unwrap();
    assert_eq!(state.step, 3);
    assert_eq!(count_rows(&dir.join("losses.csv")), 3);
    let png = std::fs::read(dir.join("losses.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");

    // A fresh run into the same directory is refused; --resume continues the step counter.
    assert!(train(&set, &texts, &all, &all, &cfg, &opts, &stop).unwrap_err().to_string().contains("--resume"));
    opts.resume = true;
    opts.max_steps = Some(2);
    let s2 = train(&set, &texts, &all, &all, &cfg, &opts, &stop).unwrap();
    assert_eq!((s2.start_step, s2.end_step), (3, 5));
    assert_eq!(train::checkpoint::read_state(&dir).unwrap().step, 5);
    assert_eq!(count_rows(&dir.join("losses.csv")), 5);
    let steps: Vec<u64> = std::fs::read_to_string(dir.join("losses.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(steps, vec![1, 2, 3, 4, 5]);
    // A resumed run keeps its learning rate unless given one, which the state then records.
    assert_eq!(train::checkpoint::read_state(&dir).unwrap().adamw.lr, opts.adamw.lr);
    opts.max_steps = Some(1);
    opts.resume_lr = Some(3e-5);
    train(&set, &texts, &all, &all, &cfg, &opts, &stop).unwrap();
    assert_eq!(train::checkpoint::read_state(&dir).unwrap().adamw.lr, 3e-5);
    opts.resume_lr = None;
    train(&set, &texts, &all, &all, &cfg, &opts, &stop).unwrap();
    assert_eq!(train::checkpoint::read_state(&dir).unwrap().adamw.lr, 3e-5);
    let steps: Vec<u64> = std::fs::read_to_string(dir.join("losses.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(steps, vec![1, 2, 3, 4, 5, 6, 7]);
    // Resuming on other data is refused.
    let mut other = set.clone();
    other.manifest_hash = "another".into();
    assert!(train(&other, &texts, &all, &all, &cfg, &opts, &stop).unwrap_err().to_string().contains("manifest hash"));

    // Generation from the checkpoint.
    let g = Model::load(&dir).unwrap();
    let text = "a person walks forward";
    let (tok, _) = common::fake_tokens(text);
    let req = Request {
        text_tokens: Some((tok.clone(), tok.len() / 384)),
        frames: 40,
        steps: 4,
        seed: 7,
        ..Default::default()
    };
    let a = g.generate(Task::Text, &req, &mut |_, _| true).unwrap();
    let b = g.generate(Task::Text, &req, &mut |_, _| true).unwrap();
    assert_eq!(a.len(), 40);
    assert_eq!(a, b, "one seed, one motion");
    let c = g.generate(Task::Text, &Request { seed: 8, ..req.clone() }, &mut |_, _| true).unwrap();
    assert_ne!(a, c);
    let m = JointMotion::new(motion::FPS, recover_joints(&a));
    let bvh_text = bvh_export::export_bvh(&m);
    let back = bvh::parse_bvh(&bvh_text).unwrap();
    assert_eq!(back.frames, 40);
    let j = json::import_json(&json::export_json(&m)).unwrap();
    assert_eq!(j.len(), 40);

    // Wrong combinations.
    let err = |task: Task, r: &Request| Generation::new(&g, task, r).err().unwrap().to_string();
    assert!(err(Task::TextEdit, &req).contains("needs a source motion"), "edit without a source");
    assert!(err(Task::Text, &Request { frames: 30, ..req.clone() }).contains("out of range"));
    assert!(err(Task::Text, &Request { frames: 300, ..req.clone() }).contains("out of range"));
    assert!(err(Task::Unconditional, &req).contains("does not use a text"));
    assert!(err(Task::Trajectory, &Request { text_tokens: None, ..req.clone() }).contains("needs a hint"));
    assert!(err(Task::Text, &Request { guidance: Some(vec![1.0, 2.0]), ..req.clone() }).contains("one scale"));
    let hint = r#"{"points": [{"frame": 50, "joint": "pelvis", "position": [0, 0.9, 1]}]}"#;
    assert!(parse_hint_json(hint, 40).unwrap_err().to_string().contains("outside the clip"));
    let pts = parse_hint_json(hint, 60).unwrap();
    assert_eq!((pts[0].frame, pts[0].joint), (50, 0));
    assert!(parse_hint_json(r#"{"points": [{"frame": 1, "joint": "tail", "position": [0, 0, 0]}]}"#, 60).is_err());
    let traj = Request { text_tokens: None, hint_points: Some(pts), frames: 60, ..req.clone() };
    assert_eq!(g.generate(Task::Trajectory, &traj, &mut |_, _| true).unwrap().len(), 60);

    // A checkpoint of another format: a bare MFT checkpoint without the training state.
    let bare = tmpdir("bare");
    let vm = candle_nn::VarMap::new();
    mft::Mft::init_seeded(&vm, &cfg, 0, &candle_core::Device::Cpu).unwrap();
    mft::checkpoint::save(&bare, &cfg, &vm).unwrap();
    let e = Model::load(&bare).err().unwrap().to_string();
    assert!(e.contains("not a checkpoint written by `motionlab train`"), "{e}");
    std::fs::write(bare.join("train_state.json"), r#"{"format": "something-else/9"}"#).unwrap();
    assert!(Model::load(&bare).err().unwrap().to_string().contains("another format"));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&bare);
}
