//! End-to-end tests of the motion verbs through the real `motionlab` binary.

use std::path::PathBuf;
use std::process::Command;

fn shared() -> PathBuf {
    testdata::shared()
}

fn motionlab(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_motionlab")).args(args).output().expect("motionlab runs")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("motionlab-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn read_npy(p: &PathBuf) -> motion::io::npy::NpyArray {
    motion::io::npy::read_npy_file(p).unwrap()
}

#[test]
fn bvh_to_npy_features_recover_and_render() {
    let bvh = shared().join("data/bandai-namco/dataset-1/data/dataset-1_walk_happy_001.bvh");
    let (joints, feats, back, png) = (tmp("j.npy"), tmp("f.npy"), tmp("r.npy"), tmp("s.png"));
    let s = |p: &PathBuf| p.to_str().unwrap().to_string();
    let out = motionlab(&["convert", bvh.to_str().unwrap(), "-o", &s(&joints)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = read_npy(&joints);
    assert_eq!(j.shape[1..], [22, 3]);
    // 30 fps -> 20 fps: T20 = floor((T30 - 1) * 2 / 3) + 1, with 213 frames in the BVH.
    assert_eq!(j.shape[0], (213 - 1) * 2 / 3 + 1);

    assert!(motionlab(&["features", &s(&joints), "-o", &s(&feats)]).status.success());
    let f = read_npy(&feats);
    assert_eq!(f.shape, vec![j.shape[0] - 1, 263]);

    assert!(motionlab(&["recover", &s(&feats), "-o", &s(&back)]).status.success());
    let r = read_npy(&back);
    assert_eq!(r.shape, vec![j.shape[0] - 1, 22, 3]);
    // Recovered motion is canonical: starts at the origin (x, z) and the pelvis stays at hip height.
    assert!(r.data[0].abs() < 1e-5 && r.data[2].abs() < 1e-5);
    assert!((0.7..1.2).contains(&r.data[1]), "pelvis height {}", r.data[1]);

    let out = motionlab(&["render", &s(&feats), "-o", &s(&png)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    assert!(bytes.len() > 10_000, "a filmstrip with content, got {} bytes", bytes.len());
}

#[test]
fn bad_inputs_fail_with_a_message() {
    let bad = tmp("bad.bvh");
    std::fs::write(&bad, "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n").unwrap();
    let out = motionlab(&["convert", bad.to_str().unwrap(), "-o", tmp("x.json").to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 5") && err.contains("OFFSET"), "error names the line: {err}");

    let out = motionlab(&["convert", "nothing.xyz", "-o", "x.json"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unsupported input format"));

    let amc = shared().join("data/cmu-asfamc/subjects/09/09_06.amc");
    let out = motionlab(&["convert", amc.to_str().unwrap(), "-o", "x.json"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--asf"));
}

#[test]
fn amc_converts_to_bvh_that_reimports() {
    let dir = shared().join("data/cmu-asfamc/subjects/09");
    let (bvh, json) = (tmp("run.bvh"), tmp("run.json"));
    let out = motionlab(&[
        "convert", dir.join("09_06.amc").to_str().unwrap(), "--asf", dir.join("09.asf").to_str().unwrap(), "-o", bvh.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = motionlab(&["convert", bvh.to_str().unwrap(), "-o", json.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m = motion::io::json::import_json(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(m.len() >= 20, "141 frames at 120 fps give about 24 at 20 fps, got {}", m.len());
}

#[test]
fn inspect_reports_the_mapping_unit_and_axis() {
    let bvh = shared().join("data/bandai-namco/dataset-1/data/dataset-1_walk_happy_001.bvh");
    let out = motionlab(&["inspect", bvh.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("interpolated (Spine, Chest, 0.500)"), "{text}");
    assert!(text.contains("unit: cm") && text.contains("up axis: +Y"), "{text}");
    assert!(text.contains("frames: 213") && text.contains("ignored source joints (1): joint_Root"), "{text}");

    let chain = tmp("chain.bvh");
    std::fs::write(&chain, "HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n JOINT B\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.033333\n0 0 0 0 0 0\n").unwrap();
    let out = motionlab(&["inspect", chain.to_str().unwrap()]);
    assert!(!out.status.success(), "a two-joint chain is not a humanoid");
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot map skeleton"), "{}", String::from_utf8_lossy(&out.stderr));
}
