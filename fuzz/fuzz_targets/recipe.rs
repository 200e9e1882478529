//! The studio's recipe JSON on arbitrary bytes (the page sends `JSON.stringify(recipe)`, and a
//! share link carries one: untrusted): a typed error, or a recipe that becomes a generation request
//! (`Recipe::request`) and a started generation (`Generation::new`, seeded noise; no step is
//! sampled) on a random mft-tiny, or a typed error. Each recipe is tried with three sets of inputs
//! the page may give: none; text tokens, a style embedding and the walk text's tokens; those and a
//! current motion of `frames + 1` poses (at most 260: lengths below, inside and above what an edit
//! takes), so the edits, in-betweening and path edits are reached too.
#![no_main]

use std::collections::HashMap;
use std::sync::LazyLock;

use candle_core::Device;
use data::task::Task;
use generation::bundle::TEXT_DIM;
use libfuzzer_sys::fuzz_target;
use motion::features::{JointStats, Stats, FEATURE_DIM};
use motion::quat::Quat;
use motion::{Pose, NUM_JOINTS};
use studio::engine::{Generation, Inputs, Model, Recipe, MAX_FRAMES, MIN_FRAMES};

/// Longest current motion given (poses).
const MAX_SOURCE: usize = 260;

/// A random mft-tiny with plausible synthetic statistics and instructions (as
/// `crates/studio/tests/one_pipeline.rs` builds one), built once.
static MODEL: LazyLock<Model> = LazyLock::new(|| {
    let cfg = mft::MftConfig::named("mft-tiny").expect("mft-tiny is a named config");
    let vm = candle_nn::VarMap::new();
    let mft = mft::Mft::init_seeded(&vm, &cfg, 11, &Device::Cpu).expect("a random mft-tiny");
    let stats = Stats {
        mean: (0..FEATURE_DIM).map(|i| ((i * 37) % 19) as f32 / 190.0 - 0.05).collect(),
        std: (0..FEATURE_DIM).map(|i| 0.05 + ((i * 13) % 7) as f32 / 70.0).collect(),
    };
    let joint_stats = JointStats {
        mean: std::array::from_fn(|j| [0.0, 0.9 + (j % 5) as f32 * 0.05, 0.0]),
        std: std::array::from_fn(|j| [0.2 + (j % 4) as f32 * 0.1; 3]),
    };
    let instructions: HashMap<Task, Vec<f32>> = Task::ALL
        .iter()
        .enumerate()
        .map(|(i, &t)| (t, (0..TEXT_DIM).map(|j| ((i * 31 + j * 7) % 17) as f32 / 8.0 - 1.0).collect()))
        .collect();
    Model::new(cfg, mft, stats, joint_stats, instructions)
});

/// A figure walking forward along +Z at 1.2 m/s, swinging its legs and arms (20 fps).
static WALK: LazyLock<Vec<Pose>> = LazyLock::new(|| {
    let offsets = motion::skeleton::target_offsets();
    (0..MAX_SOURCE)
        .map(|t| {
            let phase = t as f32 * std::f32::consts::TAU / 20.0;
            let swing = 0.4 * phase.sin();
            let mut local = [Quat::IDENTITY; NUM_JOINTS];
            local[1] = Quat::from_axis_angle([1.0, 0.0, 0.0], swing); // left hip
            local[2] = Quat::from_axis_angle([1.0, 0.0, 0.0], -swing); // right hip
            local[4] = Quat::from_axis_angle([1.0, 0.0, 0.0], 0.3 * (1.0 + phase.cos())); // knees
            local[5] = Quat::from_axis_angle([1.0, 0.0, 0.0], 0.3 * (1.0 - phase.cos()));
            local[16] = Quat::from_axis_angle([1.0, 0.0, 0.0], -0.5 * swing); // shoulders
            local[17] = Quat::from_axis_angle([1.0, 0.0, 0.0], 0.5 * swing);
            let root = [0.02 * phase.cos(), 0.95 + 0.02 * (2.0 * phase).sin(), 0.06 * t as f32];
            motion::skeleton::forward_kinematics(&local, root, &offsets)
        })
        .collect()
});

fn tokens(l: usize) -> (Vec<f32>, usize) {
    ((0..l * TEXT_DIM).map(|i| ((i * 13) % 23) as f32 / 11.0 - 1.0).collect(), l)
}

fuzz_target!(|data: &[u8]| {
    let Ok(recipe) = serde_json::from_slice::<Recipe>(data) else { return };
    let m = &*MODEL;
    let dim = m.config.style_dim;
    let style: Vec<f32> = (0..dim).map(|_| 1.0 / (dim as f32).sqrt()).collect();
    let given =
        Inputs { text_tokens: Some(tokens(6)), style: Some(style), path_text_tokens: Some(tokens(4)), source: None };
    let with_source =
        Inputs { source: Some(WALK[..recipe.frames.saturating_add(1).min(MAX_SOURCE)].to_vec()), ..given.clone() };
    for inputs in [Inputs::default(), given, with_source] {
        let Ok((task, req)) = recipe.request(m, &inputs) else { continue };
        assert_eq!(task, recipe.task().expect("a request's task parses"));
        assert!((MIN_FRAMES..=MAX_FRAMES).contains(&req.frames), "{} frames", req.frames);
        if let Some(points) = &req.hint_points {
            assert!(points.iter().all(|p| p.frame < req.frames && p.position.iter().all(|v| v.is_finite())));
        }
        if let Ok(g) = Generation::new(m, task, &req) {
            assert_eq!(g.progress(), (0, req.steps));
        }
    }
});
