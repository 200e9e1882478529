//! BVH parser: structure, forward kinematics, every kind of bad input, and the real
//! Bandai-Namco dataset-1 files.

use motion::io::bvh::{parse_bvh, Channel, MAX_DEPTH};
use motion::MotionError;
use std::path::PathBuf;

fn shared() -> PathBuf {
    testdata::shared()
}

/// A two-bone chain: root with 6 channels (ZXY), one joint with 3 channels (XYZ order), an End Site.
const SMALL: &str = "HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Upper Leg   
\t{
\t\tOFFSET 0 -10 0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -5 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.05
1 2 3 0 0 0 0 0 0
0 0 0 90 0 0 90 0 0   
";

fn parse_err(text: &str) -> (usize, String, String) {
    match parse_bvh(text) {
        Err(MotionError::Parse { format, line, expected, found }) => {
            assert_eq!(format, "BVH");
            (line, expected, found)
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

fn close(a: [f32; 3], b: [f32; 3], tol: f32) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= tol)
}

#[test]
fn parses_structure_names_with_spaces_and_end_sites() {
    let b = parse_bvh(SMALL).unwrap();
    assert_eq!(b.joints.len(), 2);
    assert_eq!(b.joints[1].name, "Upper Leg");
    assert_eq!(b.joints[1].parent, Some(0));
    assert_eq!(b.joints[0].channels.len(), 6);
    assert_eq!(b.joints[0].channels[3], Channel::Zrotation);
    assert_eq!(b.joints[1].channels, vec![Channel::Xrotation, Channel::Yrotation, Channel::Zrotation]);
    assert_eq!(b.joints[1].end_site, Some([0.0, -5.0, 0.0]));
    assert_eq!(b.frames, 2);
    assert_eq!(b.data.len(), 18);
    assert!((b.fps() - 20.0).abs() < 1e-4);
}

#[test]
fn crlf_and_tabs_give_the_same_result() {
    let crlf = SMALL.replace('\n', "\r\n");
    assert_eq!(parse_bvh(&crlf).unwrap(), parse_bvh(SMALL).unwrap());
}

#[test]
fn position_channels_replace_offset_and_rotations_compose_in_channel_order() {
    let b = parse_bvh(SMALL).unwrap();
    // Frame 0: root translated to (1,2,3), no rotation.
    let p = b.global_positions(0);
    assert!(close(p[0], [1.0, 2.0, 3.0], 1e-6));
    assert!(close(p[1], [1.0, -8.0, 3.0], 1e-6));
    // Frame 1: root Zrotation 90° turns the leg offset (0,-10,0) to (10,0,0).
    let p = b.global_positions(1);
    assert!(close(p[1], [10.0, 0.0, 0.0], 1e-4), "{:?}", p[1]);
    // Order matters: ZXY with Z=90, X=90 must equal Rz·Rx applied to the offset.
    let text = SMALL.replace("0 0 0 90 0 0 90 0 0", "0 0 0 90 90 0 0 0 0");
    let b = parse_bvh(&text).unwrap();
    let p = b.global_positions(1);
    // Rx(90)·(0,-10,0) = (0,0,-10); Rz(90)·(0,0,-10) = (0,0,-10).
    assert!(close(p[1], [0.0, 0.0, -10.0], 1e-4), "{:?}", p[1]);
    let text = text.replace(
        "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        "CHANNELS 6 Xposition Yposition Zposition Xrotation Zrotation Yrotation",
    );
    let b = parse_bvh(&text).unwrap();
    let p = b.global_positions(1);
    // Same values, X listed first: Rx(90)·Rz(90)·(0,-10,0) = Rx(90)·(10,0,0) = (10,0,0).
    assert!(close(p[1], [10.0, 0.0, 0.0], 1e-4), "{:?}", p[1]);
}

#[test]
fn interpolation_slerps_rotations_and_lerps_translation() {
    let b = parse_bvh(SMALL).unwrap();
    let p = b.interpolated_positions(0, 1, 0.5);
    assert!(close(p[0], [0.5, 1.0, 1.5], 1e-5));
    // Root Z rotation 45° halfway: the 10-unit leg points at -45° below +X.
    let s = 10.0 / 2f32.sqrt();
    assert!(close(p[1], [0.5 + s, 1.0 - s, 1.5], 1e-4), "{:?}", p[1]);
}

#[test]
fn zero_channel_joints_and_several_roots_are_accepted() {
    let text = "HIERARCHY\nROOT A\n{\n OFFSET 1 2 3\n JOINT B\n {\n  OFFSET 0 1 0\n  CHANNELS 1 Yrotation\n }\n}\nROOT C\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n}\nMOTION\nFrames: 1\nFrame Time: 0.01\n0 4 5 6\n";
    let b = parse_bvh(text).unwrap();
    assert_eq!(b.joints.len(), 3);
    assert_eq!(b.joints[2].parent, None);
    let p = b.global_positions(0);
    assert!(close(p[0], [1.0, 2.0, 3.0], 0.0));
    assert!(close(p[1], [1.0, 3.0, 3.0], 0.0));
    assert!(close(p[2], [4.0, 5.0, 6.0], 0.0));
}

#[test]
fn empty_file() {
    let (line, expected, found) = parse_err("");
    assert_eq!(line, 1);
    assert!(expected.contains("HIERARCHY") && found.contains("empty"), "{expected} / {found}");
    let (line, _, found) = parse_err("  \n\r\n\t\n");
    assert_eq!(line, 1);
    assert!(found.contains("empty"));
}

#[test]
fn not_a_bvh() {
    let (line, expected, found) = parse_err("\n# AST/ASF file\n:version 1.10\n");
    assert_eq!(line, 2);
    assert!(expected.contains("HIERARCHY"));
    assert_eq!(found, "#");
    let (_, _, found) = parse_err("{\"fps\": 20}");
    assert!(found.starts_with('{'));
}

#[test]
fn truncated_files() {
    // Cut inside the hierarchy.
    let cut = &SMALL[..SMALL.find("End Site").unwrap() + 8];
    let (line, expected, found) = parse_err(cut);
    assert_eq!(line, 10);
    assert_eq!(found, "end of file");
    assert!(expected.contains('{'));
    // Cut before the motion lines.
    let cut = &SMALL[..SMALL.find("Frame Time").unwrap()];
    let (line, expected, found) = parse_err(cut);
    assert_eq!((line, found.as_str()), (18, "end of file"));
    assert!(expected.contains("Frame"));
    // Cut in the middle of the last motion line.
    let cut = &SMALL[..SMALL.rfind("90 0 0").unwrap()];
    let (line, expected, found) = parse_err(cut);
    assert_eq!(line, 20);
    assert!(expected.contains("9 values") && found == "6 values", "{expected} / {found}");
    // Last motion line missing entirely.
    let cut = &SMALL[..SMALL.find("0 0 0 90").unwrap()];
    let (line, expected, found) = parse_err(cut);
    assert_eq!(line, 19);
    assert!(expected.contains("2 frames") && found.starts_with("1 frames"), "{expected} / {found}");
}

#[test]
fn wrong_channel_count_on_a_motion_line() {
    let text = SMALL.replace("1 2 3 0 0 0 0 0 0", "1 2 3 0 0 0 0 0 0 7");
    let (line, expected, found) = parse_err(&text);
    assert_eq!(line, 19);
    assert!(expected.starts_with("9 values"));
    assert_eq!(found, "10 values");
}

#[test]
fn bad_channel_declarations() {
    let text = SMALL.replace("CHANNELS 3 Xrotation", "CHANNELS 7 Xrotation");
    let (line, expected, found) = parse_err(&text);
    assert_eq!((line, found.as_str()), (9, "7"));
    assert!(expected.contains("0 to 6"));
    let text = SMALL.replace("CHANNELS 3 Xrotation Yrotation", "CHANNELS 3 Xrotation Wrotation");
    let (line, expected, found) = parse_err(&text);
    assert_eq!((line, found.as_str()), (9, "Wrotation"));
    assert!(expected.contains("channel name"));
    let text = SMALL.replace("CHANNELS 3", "CHANNELS -3");
    assert_eq!(parse_err(&text).0, 9);
}

#[test]
fn non_numbers() {
    let text = SMALL.replace("OFFSET 0 -10 0", "OFFSET 0 ten 0");
    let (line, expected, found) = parse_err(&text);
    assert_eq!((line, found.as_str()), (8, "ten"));
    assert!(expected.contains("number"));
    let text = SMALL.replace("1 2 3 0 0 0 0 0 0", "1 2 3 0 0 0 0 x 0");
    let (line, expected, found) = parse_err(&text);
    assert_eq!((line, found.as_str()), (19, "x"));
    assert!(expected.contains("number"));
}

#[test]
fn nan_and_infinity() {
    for bad in ["nan", "NaN", "inf", "-infinity", "1e39"] {
        let text = SMALL.replace("1 2 3 0 0 0 0 0 0", &format!("1 2 3 0 {bad} 0 0 0 0"));
        let (line, expected, found) = parse_err(&text);
        assert_eq!((line, found.as_str()), (19, bad));
        assert!(expected.contains("finite"), "{expected}");
    }
    let text = SMALL.replace("OFFSET 0 -5 0", "OFFSET 0 NaN 0");
    let (line, expected, _) = parse_err(&text);
    assert_eq!(line, 12);
    assert!(expected.contains("finite"));
    let text = SMALL.replace("Frame Time: 0.05", "Frame Time: inf");
    assert_eq!(parse_err(&text).0, 18);
    let text = SMALL.replace("Frame Time: 0.05", "Frame Time: 0");
    let (line, expected, _) = parse_err(&text);
    assert_eq!(line, 18);
    assert!(expected.contains("positive"));
}

fn chain(depth: usize) -> String {
    let mut s = String::from("HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n");
    for i in 1..depth {
        s.push_str(&format!("JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"));
    }
    for _ in 0..depth {
        s.push_str("}\n");
    }
    s.push_str("MOTION\nFrames: 1\nFrame Time: 0.1\n");
    s.push_str(&vec!["0"; depth * 3].join(" "));
    s.push('\n');
    s
}

#[test]
fn hierarchy_too_deep() {
    let b = parse_bvh(&chain(MAX_DEPTH)).unwrap();
    assert_eq!(b.joints.len(), MAX_DEPTH);
    let (line, expected, found) = parse_err(&chain(MAX_DEPTH + 1));
    assert_eq!(line, 2 + 4 * MAX_DEPTH);
    assert!(expected.contains("depth at most 64"), "{expected}");
    assert_eq!(found, "depth 65");
    // A very deep file (100 000 levels) is refused at the limit, without recursion trouble.
    let (_, expected, _) = parse_err(&chain(100_000));
    assert!(expected.contains("depth"));
}

#[test]
fn too_many_joints() {
    let mut s = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\n");
    for i in 0..600 {
        s.push_str(&format!("JOINT c{i}\n{{\nOFFSET 0 1 0\n}}\n"));
    }
    s.push_str("}\nMOTION\nFrames: 0\nFrame Time: 0.1\n");
    let (line, expected, _) = parse_err(&s);
    assert_eq!(line, 5 + 4 * 511);
    assert!(expected.contains("at most 512 joints"));
}

#[test]
fn frame_count_mismatch() {
    let more = SMALL.replace("Frames: 2", "Frames: 3");
    let (line, expected, found) = parse_err(&more);
    assert_eq!(line, 20);
    assert!(expected.contains("3 frames") && found.starts_with("2 frames"));
    let fewer = SMALL.replace("Frames: 2", "Frames: 1");
    let (line, expected, found) = parse_err(&fewer);
    assert_eq!(line, 20);
    assert!(expected.contains("after 1 frames"), "{expected}");
    assert!(found.contains("motion data"));
    let (line, expected, found) = parse_err(&SMALL.replace("Frames: 2", "Frames: two"));
    assert_eq!((line, found.as_str()), (17, "two"));
    assert!(expected.contains("frame count"));
}

#[test]
fn absurd_frame_count_is_refused_before_any_data() {
    for n in ["1000001", "99999999999999999999", "18446744073709551615"] {
        let text = SMALL.replace("Frames: 2", &format!("Frames: {n}"));
        let (line, expected, found) = parse_err(&text);
        assert_eq!(line, 17);
        assert_eq!(found, n);
        assert!(expected.contains("frame count"), "{expected}");
    }
    // A huge but accepted declaration with two data lines: a mismatch, found after reading them.
    let text = SMALL.replace("Frames: 2", "Frames: 1000000");
    let (_, expected, found) = parse_err(&text);
    assert!(expected.contains("1000000 frames") && found.starts_with("2 frames"));
}

#[test]
fn misc_structure_errors() {
    let (line, expected, found) = parse_err("HIERARCHY\nMOTION\nFrames: 0\nFrame Time: 0.1\n");
    assert_eq!((line, found.as_str()), (2, "MOTION"));
    assert!(expected.contains("ROOT"));
    let (line, _, found) = parse_err("HIERARCHY\nROOT\n{\nOFFSET 0 0 0\n}\n");
    assert_eq!((line, found.as_str()), (2, "end of line"));
    let (line, _, found) = parse_err(&SMALL.replace("\tOFFSET 0 0 0\n", "\tOFFSET 0 0 0\n\tOFFSET 0 0 0\n"));
    assert_eq!((line, found.as_str()), (5, "a second OFFSET"));
    let (line, _, found) = parse_err(&SMALL.replace("End Site", "End Sight"));
    assert_eq!((line, found.as_str()), (10, "Sight"));
    let (line, _, found) = parse_err(&SMALL.replace("Frame Time: 0.05", "Frame Time: 0.05 1 2 3"));
    assert_eq!((line, found.as_str()), (18, "1"));
}

/// The dataset-1 clips listed as present in MANIFEST.tsv, with their declared frame counts.
fn manifest_dataset1() -> Vec<(String, usize)> {
    let m = std::fs::read_to_string(shared().join("data/bandai-namco/MANIFEST.tsv")).expect("MANIFEST.tsv");
    let mut lines = m.lines();
    let header: Vec<&str> = lines.next().unwrap().split('\t').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (cd, cf, cn, cs) = (col("dataset"), col("file"), col("frames"), col("status"));
    lines
        .map(|l| l.split('\t').collect::<Vec<_>>())
        .filter(|r| r[cd] == "dataset-1" && r[cs] == "ok")
        .map(|r| (r[cf].to_string(), r[cn].parse().unwrap()))
        .collect()
}

#[test]
fn all_dataset1_files_parse_with_manifest_frame_counts() {
    let clips = manifest_dataset1();
    assert_eq!(clips.len(), 174);
    let dir = shared().join("data/bandai-namco/dataset-1/data");
    let mut total = 0;
    for (file, frames) in &clips {
        let text = std::fs::read_to_string(dir.join(file)).unwrap();
        let b = parse_bvh(&text).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(b.frames, *frames, "{file}");
        assert_eq!(b.joints.len(), 22, "{file}");
        assert_eq!(b.num_channels(), 132, "{file}");
        assert!((b.frame_time - 0.0333333).abs() < 1e-7);
        total += b.frames;
    }
    assert_eq!(total, 31_914);
}

#[test]
fn bandai_namco_forward_kinematics_is_upright_in_cm() {
    let clips = manifest_dataset1();
    let (file, _) = clips.iter().find(|(f, _)| f == "dataset-1_walk_normal_001.bvh").unwrap();
    let text = std::fs::read_to_string(shared().join("data/bandai-namco/dataset-1/data").join(file)).unwrap();
    let b = parse_bvh(&text).unwrap();
    let p = b.global_positions(0);
    let idx = |n: &str| b.joint_index(n).unwrap();
    let (hips, head, toes_l, toes_r) = (idx("Hips"), idx("Head"), idx("Toes_L"), idx("Toes_R"));
    assert!((80.0..100.0).contains(&p[hips][1]), "hips y {}", p[hips][1]);
    assert!(p[head][1] > 130.0, "head y {}", p[head][1]);
    assert!(p[toes_l][1] < 15.0 && p[toes_r][1] < 15.0);
    // Left side on +X relative to the right side at the upper legs.
    assert!(p[idx("UpperLeg_L")][0] > p[idx("UpperLeg_R")][0]);
}
