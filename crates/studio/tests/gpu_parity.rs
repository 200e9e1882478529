//! One motion on every device: for every task the studio offers, the shipped default model gives the
//! same finished motion (hint projection, foot locking and denormalising included) when its Euler/CFG
//! steps run on wgpu (lavapipe in CI, `GpuEngine`) and when they run on the candle CPU path, within
//! 1e-4 m on every joint of every frame. The CLI and the evaluator run the CPU path of the same
//! `generation::Generation` (`studio/tests/one_pipeline.rs` checks that the page's recipe and the CLI's
//! request give the same motion there).
//!
//! Token states and the style embedding are synthetic, so no text encoder is needed. Skipped (loudly)
//! with `MOTIONLAB_GPU_TESTS=skip`.

use std::path::Path;

use generation::bundle::WEB_WEIGHTS;
use generation::PathMode;
use motion::skeleton::max_joint_distance;
use motion::Pose;
use studio::engine::{start, Inputs, Model, Recipe, TEXT_DIM};
use studio::gpu_backend::GpuEngine;

fn tokens(l: usize, k: usize) -> (Vec<f32>, usize) {
    ((0..l * TEXT_DIM).map(|i| (((i + k) * 13) % 23) as f32 / 60.0 - 0.2).collect(), l)
}

#[test]
fn every_task_gives_the_same_motion_on_wgpu_and_on_the_cpu() {
    if std::env::var("MOTIONLAB_GPU_TESTS").as_deref() == Ok("skip") {
        eprintln!("SKIPPED: MOTIONLAB_GPU_TESTS=skip");
        return;
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../web/models/default");
    let m = Model::load(&dir).expect("the shipped default model");
    let f16 = std::fs::read(dir.join(WEB_WEIGHTS)).unwrap();
    let engine = pollster::block_on(GpuEngine::open(&m.config, &f16, gpu::BackendChoice::Auto, true))
        .expect("a GPU adapter (lavapipe in CI)");
    let style: Vec<f32> = {
        let v: Vec<f32> = (0..m.config.style_dim).map(|i| ((i * 7) % 13) as f32 - 6.0).collect();
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.into_iter().map(|x| x / n).collect()
    };
    let frames = 48;
    let steps = 3;
    let base = Recipe { frames, steps, seed: 21, ..Default::default() };
    let run_cpu = |recipe: &Recipe, inputs: &Inputs| -> Vec<Pose> {
        let mut g = start(&m, recipe, inputs).unwrap_or_else(|e| panic!("{}: {e}", recipe.task));
        while !g.step(&m).unwrap() {}
        g.finish(&m).unwrap().poses
    };
    let run_gpu = |recipe: &Recipe, inputs: &Inputs| -> Vec<Pose> {
        let mut g = start(&m, recipe, inputs).unwrap();
        pollster::block_on(engine.run(&m, &mut g, &mut |_, _| true)).unwrap();
        g.finish(&m).unwrap().poses
    };
    // The source of the edits: the model's own text motion.
    let text_inputs = Inputs { text_tokens: Some(tokens(6, 0)), ..Default::default() };
    let source = run_cpu(&Recipe { task: "text".into(), text: "a person walks".into(), ..base.clone() }, &text_inputs);
    let edit_inputs = Inputs { source: Some(source.clone()), ..text_inputs.clone() };
    let path: Vec<(usize, f32, f32)> = (0..frames).step_by(4).map(|f| (f, 0.03 * f as f32, 0.01 * f as f32)).collect();
    let with = |task: &str, f: &dyn Fn(&mut Recipe)| {
        let mut r = Recipe { task: task.into(), ..base.clone() };
        f(&mut r);
        r
    };
    let cases: Vec<(Recipe, Inputs)> = vec![
        (with("unconditional", &|_| {}), Inputs::default()),
        (
            with("text", &|r| r.text = "a person kicks".into()),
            Inputs { text_tokens: Some(tokens(5, 3)), ..Default::default() },
        ),
        (with("masked", &|r| r.range = Some((12, 30))), edit_inputs.clone()),
        (
            with("trajectory", &|r| {
                r.path = path.clone();
                r.path_mode = Some(PathMode::Model)
            }),
            Inputs::default(),
        ),
        // A pelvis path without text is walked with the walk caption's motion (the page's default).
        (
            with("trajectory", &|r| r.path = path.clone()),
            Inputs { path_text_tokens: Some(tokens(4, 9)), ..Default::default() },
        ),
        (
            with("text-trajectory", &|r| {
                r.path = path.clone();
                r.path_joint = "right_wrist".into()
            }),
            text_inputs.clone(),
        ),
        (with("inbetween", &|r| r.keyframes = vec![0, 20, 47]), edit_inputs.clone()),
        (with("text-inbetween", &|r| r.keyframes = vec![5, 40]), edit_inputs.clone()),
        (with("text-edit", &|r| r.text = "raise the left hand".into()), edit_inputs.clone()),
        (with("trajectory-edit", &|r| r.path = path.clone()), edit_inputs.clone()),
        (with("text-trajectory-edit", &|r| r.path = path.clone()), edit_inputs.clone()),
        (with("style", &|_| {}), Inputs { style: Some(style.clone()), ..Default::default() }),
        (with("style-transfer", &|_| {}), Inputs { style: Some(style.clone()), ..edit_inputs.clone() }),
    ];
    let mut worst = 0f32;
    for (recipe, inputs) in &cases {
        let a = run_cpu(recipe, inputs);
        let b = run_gpu(recipe, inputs);
        let d = max_joint_distance(&a, &b);
        eprintln!(
            "{:<22} path_mode {:<6} {} frames: wgpu [{}] vs CPU, max joint distance {d:.2e} m",
            recipe.task,
            format!("{:?}", recipe.path_mode()),
            a.len(),
            engine.info().name
        );
        assert!(a.iter().flatten().flatten().all(|v| v.is_finite()), "{}: finite", recipe.task);
        assert!(d < 1e-4, "{}: wgpu and CPU differ by {d} m", recipe.task);
        worst = worst.max(d);
    }
    eprintln!("{} cases, worst {worst:.2e} m", cases.len());
}
