//! JSON export/import of 22-joint motions: layout, exact round trip, and validation errors.

use motion::io::json::{export_json, import_json};
use motion::io::npy::read_npy;
use motion::skeleton::JOINT_NAMES;
use motion::{JointMotion, MotionError};
use std::path::PathBuf;

fn shared() -> PathBuf {
    testdata::shared()
}

fn clip() -> JointMotion {
    let bytes = std::fs::read(shared().join("data/humanml3d-reference/HumanML3D/new_joints/012314.npy")).unwrap();
    JointMotion::new(20.0, read_npy(&bytes).unwrap().to_poses().unwrap())
}

#[test]
fn layout_for_the_web_side() {
    let m = clip();
    let v: serde_json::Value = serde_json::from_str(&export_json(&m)).unwrap();
    assert_eq!(v["fps"], 20.0);
    let names: Vec<&str> = v["joint_names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    assert_eq!(names, JOINT_NAMES);
    assert_eq!(v["parents"][0], -1);
    assert_eq!(v["parents"][21], 19);
    let frames = v["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 170);
    assert_eq!(frames[0].as_array().unwrap().len(), 22);
    let p = frames[7][15].as_array().unwrap();
    assert_eq!(p.len(), 3);
    assert_eq!(p[1].as_f64().unwrap() as f32, m.poses[7][15][1]);
}

#[test]
fn round_trip_is_exact() {
    let m = clip();
    assert_eq!(import_json(&export_json(&m)).unwrap(), m);
    let empty = JointMotion::new(20.0, vec![]);
    assert_eq!(import_json(&export_json(&empty)).unwrap(), empty);
}

fn small_json(frames: &str) -> String {
    let names: Vec<String> = JOINT_NAMES.iter().map(|n| format!("\"{n}\"")).collect();
    format!(
        "{{\n\"fps\": 20,\n\"joint_names\": [{}],\n\"parents\": [-1,0,0,0,1,2,3,4,5,6,7,8,9,9,9,12,13,14,16,17,18,19],\n\"frames\": {frames}\n}}",
        names.join(",")
    )
}

fn frame(v: &str) -> String {
    format!("[{}]", vec![v; 22].join(","))
}

#[test]
fn validation_errors() {
    assert!(import_json(&small_json(&format!("[{}]", frame("[0,1,2]")))).is_ok());
    // Empty, not JSON, truncated: parse errors with a line.
    assert!(matches!(import_json(""), Err(MotionError::Parse { format: "JSON", line: 1, .. })));
    assert!(matches!(import_json("HIERARCHY\nROOT x"), Err(MotionError::Parse { line: 1, .. })));
    let ok = small_json(&format!("[{}]", frame("[0,1,2]")));
    match import_json(&ok[..ok.len() - 40]) {
        Err(MotionError::Parse { line, .. }) => assert_eq!(line, 5),
        other => panic!("{other:?}"),
    }
    // A position with two numbers, a string, null (how NaN is written), on line 5.
    for bad in ["[0,1]", "[0,\"a\",2]", "[0,null,2]"] {
        match import_json(&small_json(&format!("[{}]", frame(bad)))) {
            Err(MotionError::Parse { line, .. }) => assert_eq!(line, 5, "{bad}"),
            other => panic!("{bad}: {other:?}"),
        }
    }
    // Too large for f32: refused as non-finite.
    match import_json(&small_json(&format!("[{}]", frame("[0,1e39,2]")))) {
        Err(MotionError::Invalid { message, .. }) => {
            assert!(message.contains("frame 0") && message.contains("non-finite"))
        }
        Err(MotionError::Parse { line, .. }) => assert_eq!(line, 5),
        other => panic!("{other:?}"),
    }
    // Wrong joint count in frame 1.
    let short = format!("[{}, [[0,0,0]]]", frame("[0,1,2]"));
    match import_json(&small_json(&short)) {
        Err(MotionError::Invalid { message, .. }) => assert!(message.contains("frame 1 has 1 joints"), "{message}"),
        other => panic!("{other:?}"),
    }
    // Names and parents must be ours.
    let renamed = small_json("[]").replace("\"pelvis\"", "\"hips\"");
    assert!(
        matches!(import_json(&renamed), Err(MotionError::Invalid { message, .. }) if message.contains("joint_names"))
    );
    let reparented = small_json("[]").replace("[-1,0,0,0,", "[-1,0,0,1,");
    assert!(
        matches!(import_json(&reparented), Err(MotionError::Invalid { message, .. }) if message.contains("parents"))
    );
    let no_fps = small_json("[]").replace("\"fps\": 20,", "\"fps\": 0,");
    assert!(matches!(import_json(&no_fps), Err(MotionError::Invalid { message, .. }) if message.contains("fps")));
    let missing = small_json("[]").replace("\"fps\": 20,\n", "");
    assert!(matches!(import_json(&missing), Err(MotionError::Parse { found, .. }) if found.contains("fps")));
}
