//! Share links of real motions: a 10 s dataset clip round-trips within 1 mm per joint; its link
//! length is printed (run with --nocapture). With `MOTIONLAB_SHARE_SEED=FILE` the link of its
//! first 2 s is written to FILE (the share fuzz target's seed, `fuzz/corpus/share`).

use std::path::PathBuf;

use motion::JointMotion;
use studio::share::{decode, encode};

fn shared() -> PathBuf {
    testdata::shared()
}

#[test]
fn ten_second_clip_round_trips_within_a_millimetre() {
    let p = shared().join("data/bandai-namco/dataset-1/data/dataset-1_bye_feminine_001.bvh");
    let m = motion::io::bvh::import_bvh(&std::fs::read_to_string(&p).unwrap()).unwrap();
    assert!(m.poses.len() >= 200, "clip has {} frames", m.poses.len());
    let ten = JointMotion::new(m.fps, m.poses[..200].to_vec());
    let recipe = r#"{"task":"text","text":"a person walks forward","frames":196,"steps":10,"guidance":[],"seed":1}"#;
    let frag = encode(&ten, recipe).unwrap();
    let back = decode(&frag).unwrap();
    let mut worst = 0f32;
    for (a, b) in ten.poses.iter().zip(&back.motion.poses) {
        for (p, q) in a.iter().zip(b) {
            worst = worst.max(((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt());
        }
    }
    println!(
        "10 s clip (200 frames): link fragment {} characters, worst joint error {:.3} mm",
        frag.len() + 1,
        worst * 1000.0
    );
    assert!(worst <= 0.001, "worst joint error {worst} m");
    assert_eq!(back.recipe, recipe);
    if let Some(out) = std::env::var_os("MOTIONLAB_SHARE_SEED") {
        let two = JointMotion::new(m.fps, m.poses[..40].to_vec());
        std::fs::write(out, encode(&two, recipe).unwrap()).unwrap();
    }
}
