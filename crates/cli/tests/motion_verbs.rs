//! End-to-end tests of the motion verbs through the real `motionlab` binary.

use std::path::{Path, PathBuf};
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

fn read_npy(p: &Path) -> motion::io::npy::NpyArray {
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
        "convert",
        dir.join("09_06.amc").to_str().unwrap(),
        "--asf",
        dir.join("09.asf").to_str().unwrap(),
        "-o",
        bvh.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = motionlab(&["convert", bvh.to_str().unwrap(), "-o", json.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m = motion::io::json::import_json(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(m.len() >= 20, "141 frames at 120 fps give about 24 at 20 fps, got {}", m.len());
}

/// The JSON chunk of a GLB, parsed.
fn glb_json(bytes: &[u8]) -> serde_json::Value {
    assert_eq!(&bytes[0..4], b"glTF");
    let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    assert_eq!(&bytes[16..20], b"JSON");
    serde_json::from_slice(&bytes[20..20 + len]).unwrap()
}

#[test]
fn convert_writes_glb_at_the_asked_rate() {
    let dir = shared().join("data/cmu-asfamc/subjects/09");
    let (amc, asf) = (dir.join("09_06.amc"), dir.join("09.asf"));
    let (glb20, glb60, json) = (tmp("run20.glb"), tmp("run60.glb"), tmp("run.json"));
    let s = |p: &PathBuf| p.to_str().unwrap().to_string();
    let convert = |out: &PathBuf, extra: &[&str]| {
        let mut args = vec!["convert".to_string(), s(&amc), "--asf".into(), s(&asf), "-o".into(), s(out)];
        args.extend(extra.iter().map(|a| a.to_string()));
        motionlab(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    for (out, extra) in [(&json, &[][..]), (&glb20, &[][..]), (&glb60, &["--fps", "60"][..])] {
        let o = convert(out, extra);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let frames = motion::io::json::import_json(&std::fs::read_to_string(&json).unwrap()).unwrap().len();
    for (path, keys) in [(&glb20, frames), (&glb60, (frames - 1) * 3 + 1)] {
        let j = glb_json(&std::fs::read(path).unwrap());
        assert_eq!(j["skins"][0]["joints"].as_array().unwrap().len(), 22);
        let times = &j["accessors"][j["animations"][0]["samplers"][0]["input"].as_u64().unwrap() as usize];
        assert_eq!(times["count"].as_u64().unwrap() as usize, keys, "{}", path.display());
    }
    // --fps is for .glb only, and one of 20, 30, 60.
    let o = convert(&tmp("run.bvh"), &["--fps", "30"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("only a .glb"));
    let o = convert(&glb20, &["--fps", "25"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("25"));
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
    assert!(text.contains("rigid fit residual") && text.contains("elbows and wrists"), "{text}");

    let chain = tmp("chain.bvh");
    std::fs::write(&chain, "HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n JOINT B\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.033333\n0 0 0 0 0 0\n").unwrap();
    let out = motionlab(&["inspect", chain.to_str().unwrap()]);
    assert!(!out.status.success(), "a two-joint chain is not a humanoid");
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("cannot map skeleton"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A Reallusion CC-style rig (`CC_Base_Hip`, a `CC_Base_Pelvis` carrying the legs beside
/// `CC_Base_Waist`, bone-local rest axes: the all-zero pose has the legs up) and a classic
/// Biovision rig whose `LeftAnkle` ends in an End Site, hand-written, 3 frames: `inspect` maps
/// them and says which rule placed each joint.
#[test]
fn inspect_says_which_rule_placed_each_joint() {
    let cc = tmp("cc.bvh");
    std::fs::write(&cc, CC_MINI).unwrap();
    let out = motionlab(&["inspect", cc.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "decided by",
        "rule",
        "CC_Base_Hip",
        "named as the pelvis; CC_Base_Pelvis carries only the legs, beside the spine",
        "parent of the knee (named as thigh)",
        "first frame: kept",
        "geometry (up axis, facing, left/right) from source frame 0",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
    let out = motionlab(&["inspect", cc.to_str().unwrap(), "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["mapping"]["joints"][0]["source"], "CC_Base_Hip");
    assert!(v["mapping"]["joints"][10]["rule"].as_str().unwrap().contains("child of the ankle"));
    assert_eq!(v["rigid_fit_residual_mm"].as_array().unwrap().len(), 4);
    let out = motionlab(&["inspect", cc.to_str().unwrap(), "--first-frame", "skip"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("first frame: skipped (asked for)"));
    assert!(String::from_utf8_lossy(&out.stdout).contains("output: 2 frames"));

    let bv = tmp("biovision.bvh");
    std::fs::write(&bv, BIOVISION_MINI).unwrap();
    let out = motionlab(&["inspect", bv.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("End Site of LeftAnkle (no toe joint)") && text.contains("End Site of RightAnkle"), "{text}");
    assert!(text.contains("end site"), "{text}");
}

/// Character Creator naming; each joint's rest axes turned (legs by 180° about Z), so a real frame
/// carries the bind rotations. Three frames, all of the same standing pose, Y up, centimetres.
const CC_MINI: &str = include_str!("../../motion/tests/fixtures/cc_mini.bvh");
/// Classic Biovision naming, no toe joints: the ankles end in an End Site at the toe.
const BIOVISION_MINI: &str = include_str!("../../motion/tests/fixtures/biovision_mini.bvh");

/// `motionlab notes` writes an evaluation's text following into a web model's manifest only when
/// the evaluation measured that model's weights, and says why not otherwise.
#[test]
fn notes_take_the_results_of_this_model_only() {
    let dir = tmp("notes-model");
    std::fs::create_dir_all(&dir).unwrap();
    let default = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../web/models/default/manifest.json");
    std::fs::copy(&default, dir.join("manifest.json")).unwrap();
    let m = generation::Manifest::from_json(&std::fs::read(&default).unwrap()).unwrap();
    let sha = m.file(m.weights_file()).unwrap().sha256.clone();
    let row = |label: &str, rate: f64| serde_json::json!({ "method": label, "samples": 16, "metrics": { "templates %": rate, "paraphrases %": rate }, "note": null });
    let report = |sha: &str| {
        serde_json::json!({
            "checkpoint": "web/models/default", "checkpoint_sha256": sha, "checkpoint_step": null,
            "evaluator": "runs/evaluator", "evaluator_sha256": "dd87afa3", "evaluator_quality": null,
            "data_hash": "x", "date": "2026-12-25T07:00:00Z",
            "options": { "quick": false, "seed": 0, "steps": 50, "text": 0, "trajectory": 0, "inbetween": 0, "edit": 0,
                         "style": 0, "mm_texts": 0, "mm_gens": 0, "mm_draws": 0, "progress": false },
            "sections": [{ "name": "Text following per content", "task": "text", "protocol": "", "columns": [],
                           "rows": [row("walk", 90.0), row("kick", 0.0), row("bow", 50.0)] }],
            "aits": {}, "floor": [], "seconds": 1.0, "threads": "1"
        })
    };
    let results = tmp("notes-results.json");
    let run = || motionlab(&["notes", "--model", dir.to_str().unwrap(), "--results", results.to_str().unwrap()]);

    std::fs::write(&results, "not json").unwrap();
    let out = run();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("not a results.json"));

    std::fs::write(&results, report("0123").to_string()).unwrap();
    let out = run();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("measured weights with sha256 0123"), "{err}");

    std::fs::write(&results, report(&sha).to_string()).unwrap();
    let out = run();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let noted = generation::Manifest::from_json(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    let t = noted.text_following.unwrap();
    assert_eq!(
        (t.well.as_slice(), t.poorly.as_slice()),
        (&["walking forward".to_string()][..], &["kicking".to_string()][..])
    );
    assert_eq!(noted.files, m.files, "the files are left as they are");
}
