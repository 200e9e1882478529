//! ASF/AMC: the 15 CMU trials, units and conventions, CRLF, and every kind of bad input.

use motion::io::amc::{import_asf_amc, parse_amc, parse_asf, Asf};
use motion::quat::{cross, normalize, sub, Quat};
use motion::{MotionError, Pose};
use std::path::PathBuf;

fn shared() -> PathBuf {
    testdata::shared()
}

fn cmu(subject: &str, file: &str) -> String {
    std::fs::read_to_string(shared().join("data/cmu-asfamc/subjects").join(subject).join(file)).unwrap()
}

/// (trial, subject, frames at 120 fps, description) from descriptions.tsv.
fn trials() -> Vec<(String, String, usize, String)> {
    let t = std::fs::read_to_string(shared().join("data/cmu-asfamc/descriptions.tsv")).unwrap();
    let mut lines = t.lines();
    let header: Vec<&str> = lines.next().unwrap().split('\t').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (ct, cs, cf, cd) = (col("trial"), col("subject"), col("frames"), col("description"));
    lines
        .map(|l| l.split('\t').collect::<Vec<_>>())
        .map(|r| (r[ct].to_string(), r[cs].to_string(), r[cf].parse().unwrap(), r[cd].to_string()))
        .collect()
}

fn parse_err_asf(text: &str) -> (usize, String, String) {
    match parse_asf(text) {
        Err(MotionError::Parse { format: "ASF", line, expected, found }) => (line, expected, found),
        other => panic!("expected an ASF parse error, got {other:?}"),
    }
}

fn parse_err_amc(text: &str, asf: &Asf) -> (usize, String, String) {
    match parse_amc(text, asf) {
        Err(MotionError::Parse { format: "AMC", line, expected, found }) => (line, expected, found),
        other => panic!("expected an AMC parse error, got {other:?}"),
    }
}

/// Mean forward speed (m/s) after turning frame 0 to face +Z, and the left hip's x there.
fn canonical_checks(poses: &[Pose], fps: f32) -> (f32, f32) {
    let p0 = &poses[0];
    let a = normalize([
        (p0[2][0] - p0[1][0]) + (p0[17][0] - p0[16][0]),
        0.0,
        (p0[2][2] - p0[1][2]) + (p0[17][2] - p0[16][2]),
    ]);
    let q = Quat::between(normalize(cross([0.0, 1.0, 0.0], a)), [0.0, 0.0, 1.0]);
    let hip = q.rotate(sub(p0[1], p0[0]));
    let d = q.rotate(sub(poses[poses.len() - 1][0], p0[0]));
    (hip[0], d[2] / ((poses.len() - 1) as f32 / fps))
}

#[test]
fn all_fifteen_trials_import_with_the_declared_frame_counts() {
    let list = trials();
    assert_eq!(list.len(), 15);
    for (trial, subject, frames, _) in &list {
        let asf_text = cmu(subject, &format!("{subject}.asf"));
        let amc_text = cmu(subject, &format!("{trial}.amc"));
        let asf = parse_asf(&asf_text).unwrap_or_else(|e| panic!("{subject}.asf: {e}"));
        assert_eq!(asf.bones.len(), 30, "{subject}.asf");
        assert!((asf.metres_per_unit() - 0.056_444_4).abs() < 1e-6);
        let amc = parse_amc(&amc_text, &asf).unwrap_or_else(|e| panic!("{trial}.amc: {e}"));
        assert_eq!(amc.frames, *frames, "{trial}");
        assert_eq!(amc.first_frame_number, 1);
        assert_eq!(amc.stride, 62);
        let m = import_asf_amc(&asf_text, &amc_text).unwrap();
        assert_eq!(m.fps, 20.0);
        assert_eq!(m.len(), frames.div_ceil(6), "{trial}");
        // Frame k of the output is source frame 6k.
        let k = m.len() - 1;
        assert_eq!(m.poses[k], motion::io::amc::cmu_pose(&asf, &amc, 6 * k).unwrap());
    }
}

#[test]
fn walks_and_the_run_are_upright_in_metres_and_travel_forward() {
    for (trial, subject, _, desc) in trials() {
        if !(desc.contains("walk") || desc == "run") || desc.contains("playground") {
            continue;
        }
        let m =
            import_asf_amc(&cmu(&subject, &format!("{subject}.asf")), &cmu(&subject, &format!("{trial}.amc"))).unwrap();
        let p = &m.poses[0];
        let floor = p.iter().map(|j| j[1]).fold(f32::INFINITY, f32::min);
        let height = p[15][1] - floor;
        assert!((1.3..1.9).contains(&height), "{trial}: head {height} m above the lowest joint");
        let (hip_x, forward) = canonical_checks(&m.poses, m.fps);
        assert!(hip_x > 0.03, "{trial}: left hip x {hip_x}");
        assert!(forward > 0.3, "{trial} ({desc}): forward speed {forward} m/s");
        // Rotation conventions: in a walk the lowest foot joint follows the floor. Some captures
        // have a slightly tilted floor (07_05 rises 13 cm over 4 m), so the height is compared
        // with its straight-line fit over time: every frame within 5 cm of it.
        let lows: Vec<f32> =
            m.poses.iter().map(|p| [7, 8, 10, 11].iter().map(|&j| p[j][1]).fold(f32::INFINITY, f32::min)).collect();
        if desc.contains("walk") {
            let n = lows.len() as f32;
            let mt = (n - 1.0) / 2.0;
            let my = lows.iter().sum::<f32>() / n;
            let sxy: f32 = lows.iter().enumerate().map(|(t, y)| (t as f32 - mt) * (y - my)).sum();
            let sxx: f32 = (0..lows.len()).map(|t| (t as f32 - mt).powi(2)).sum();
            let slope = sxy / sxx;
            let worst =
                lows.iter().enumerate().map(|(t, y)| (y - my - slope * (t as f32 - mt)).abs()).fold(0.0, f32::max);
            assert!(worst < 0.05, "{trial}: lowest foot joint {worst} m off the floor line");
        }
        // Joint map: collars are bone midpoints, so they lie between spine3's neighbourhood and the shoulders.
        let d_collar = sub(p[16], p[13]);
        assert!((d_collar[0] * d_collar[0] + d_collar[1] * d_collar[1] + d_collar[2] * d_collar[2]).sqrt() > 0.03);
    }
}

#[test]
fn crlf_subject_13_and_converted_files_agree() {
    let asf = parse_asf(&cmu("13", "13.asf")).unwrap();
    assert!(cmu("13", "13.asf").contains("\r\n"));
    let amc = parse_amc(&cmu("13", "13_30.amc"), &asf).unwrap();
    assert_eq!(amc.frames, 2465);
    let lf_asf = cmu("09", "09.asf");
    let lf_amc = cmu("09", "09_06.amc");
    let a = import_asf_amc(&lf_asf, &lf_amc).unwrap();
    let b = import_asf_amc(&lf_asf.replace('\n', "\r\n"), &lf_amc.replace('\n', "\r\n")).unwrap();
    assert_eq!(a, b);
}

#[test]
fn axis_written_as_minus_180_or_180_is_the_same_rotation() {
    let text = cmu("05", "05.asf");
    assert!(text.contains("axis -180 30 90"));
    let amc = cmu("05", "05_03.amc");
    let a = import_asf_amc(&text, &amc).unwrap();
    let b = import_asf_amc(&text.replace("axis -180 30 90", "axis 180 30 90"), &amc).unwrap();
    let max = a
        .poses
        .iter()
        .zip(&b.poses)
        .flat_map(|(p, q)| p.iter().zip(q).flat_map(|(u, v)| (0..3).map(move |i| (u[i] - v[i]).abs())))
        .fold(0.0f32, f32::max);
    assert!(max < 1e-4, "max difference {max} m");
}

/// A minimal ASF: root, one bone along +Y with one DOF, then a child along +X.
const ASF_MINI: &str = ":version 1.10
:name test
:units
  mass 1.0
  length 1.0
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name up
     direction 0 1 0
     length 10
     axis 0 0 0 XYZ
    dof rz
    limits (-180.0 180.0)
  end
  begin
     id 2
     name side
     direction 1 0 0
     length 5
     axis 0 0 90 XYZ
    dof rx ry
    limits (-180.0 180.0)
           (-180.0 180.0)
  end
:hierarchy
  begin
    root up
    up side
  end
";

const AMC_MINI: &str = "#!OML:ASF test
:FULLY-SPECIFIED
:DEGREES
1
root 1 2 3 0 0 0
up 0
side 0 0
2
root 0 0 0 0 0 0
up 90
side 90 0
3
root 0 0 0 0 0 0
up 0
side 90 90
";

#[test]
fn forward_kinematics_conventions_on_a_small_skeleton() {
    let asf = parse_asf(ASF_MINI).unwrap();
    let amc = parse_amc(AMC_MINI, &asf).unwrap();
    assert_eq!((amc.frames, amc.stride), (3, 9));
    let close = |a: [f32; 3], b: [f32; 3]| (0..3).all(|i| (a[i] - b[i]).abs() < 1e-4);
    // Frame 1, zero angles: rest directions times lengths, from the root translation.
    let (root, pts) = asf.bone_points(amc.frame(0), true);
    assert!(close(root, [1.0, 2.0, 3.0]));
    assert!(close(pts[0].1, [1.0, 12.0, 3.0]));
    assert!(close(pts[1].1, [6.0, 12.0, 3.0]));
    // Frame 2: 'up' rotates 90° about its z: (0,10,0) -> (-10,0,0); 'side' (local frame = Rz(90))
    // rotates 90° about its local x, which is global y after 'up': direction (1,0,0) -> Rz(90)·Rx(90)·Rz(-90)
    // in up's frame; the result must keep the bone length and be perpendicular to the new y axis.
    let (_, pts) = asf.bone_points(amc.frame(1), true);
    assert!(close(pts[0].1, [-10.0, 0.0, 0.0]), "{:?}", pts[0].1);
    let side = sub(pts[1].1, pts[1].0);
    assert!(close(side, [0.0, -5.0, 0.0]) || close(side, [0.0, 0.0, -5.0]) || close(side, [0.0, 0.0, 5.0]), "{side:?}");
    // Exact value: G_side = Rz(90)·[Rz(90)·Rx(90)·Rz(-90)] ; Rz(-90)(1,0,0) = (0,-1,0); Rx(90) -> (0,0,-1);
    // Rz(90) -> (0,0,-1); Rz(90) -> (0,0,-1).
    assert!(close(side, [0.0, 0.0, -5.0]), "{side:?}");
    // Frame 3: two DOFs, applied in the listed order (rx first): M = Ry(90)·Rx(90).
    // Rz(-90)(1,0,0) = (0,-1,0); Rx(90) -> (0,0,-1); Ry(90) -> (-1,0,0); Rz(90) -> (0,-1,0).
    // (The other order would give (0,0,-5).)
    let (_, pts) = asf.bone_points(amc.frame(2), true);
    assert!(close(sub(pts[1].1, pts[1].0), [0.0, -5.0, 0.0]), "{:?}", sub(pts[1].1, pts[1].0));
}

#[test]
fn asf_bad_input() {
    let (line, _, found) = parse_err_asf("");
    assert_eq!((line, found.as_str()), (1, "an empty file"));
    let (line, expected, _) = parse_err_asf("HIERARCHY\nROOT Hips\n");
    assert_eq!(line, 1);
    assert!(expected.contains("not an ASF"));
    let (line, expected, found) = parse_err_asf(&ASF_MINI.replace("length 10", "length ten"));
    assert_eq!((line, found.as_str()), (17, "ten"));
    assert!(expected.contains("number"));
    let (line, expected, found) = parse_err_asf(&ASF_MINI.replace("direction 1 0 0", "direction 1 nan 0"));
    assert_eq!((line, found.as_str()), (25, "nan"));
    assert!(expected.contains("finite"));
    let (line, _, found) = parse_err_asf(&ASF_MINI.replace("direction 1 0 0", "direction 1 0"));
    assert_eq!((line, found.as_str()), (25, "end of line"));
    let (line, expected, _) = parse_err_asf(&ASF_MINI.replace("axis 0 0 90 XYZ", "axis 0 0 90 XXY"));
    assert_eq!(line, 27);
    assert!(expected.contains("permutation"));
    let (line, _, found) = parse_err_asf(&ASF_MINI.replace("dof rx ry", "dof rx rw"));
    assert_eq!((line, found.as_str()), (28, "rw"));
    let (line, _, found) = parse_err_asf(&ASF_MINI.replace("    up side\n", "    up hand\n"));
    assert_eq!((line, found.as_str()), (35, "hand"));
    let (_, expected, found) = parse_err_asf(&ASF_MINI.replace("    up side\n", ""));
    assert!(expected.contains("connected") && found.contains("side"));
    let (line, expected, _) = parse_err_asf(&ASF_MINI.replace("     length 5\n", ""));
    assert_eq!(line, 30);
    assert!(expected.contains("'length'") && expected.contains("line 22"), "{expected}");
    // Truncated inside a bone block.
    let cut = &ASF_MINI[..ASF_MINI.find("    dof rx ry").unwrap()];
    let (_, expected, found) = parse_err_asf(cut);
    assert!(expected.contains("'end'") && found == "end of file");
    // Cycle: two bones parent each other and nothing hangs from the root.
    let cyc = ASF_MINI.replace("    root up\n    up side\n", "    up side\n    side up\n");
    let (_, expected, _) = parse_err_asf(&cyc);
    assert!(expected.contains("connected"));
}

#[test]
fn amc_bad_input() {
    let asf = parse_asf(ASF_MINI).unwrap();
    let (line, _, found) = parse_err_amc("", &asf);
    assert_eq!((line, found.as_str()), (1, "an empty file"));
    let (line, expected, _) = parse_err_amc("HIERARCHY\n", &asf);
    assert_eq!(line, 1);
    assert!(expected.contains("not an AMC"));
    let (line, expected, found) = parse_err_amc(&AMC_MINI.replace("up 90", "up 90 1"), &asf);
    assert_eq!((line, found.as_str()), (10, "2 values"));
    assert!(expected.contains("1 values for 'up'"));
    let (line, _, found) = parse_err_amc(&AMC_MINI.replace("up 90", "up x"), &asf);
    assert_eq!((line, found.as_str()), (10, "x"));
    let (line, expected, found) = parse_err_amc(&AMC_MINI.replace("up 90", "up inf"), &asf);
    assert_eq!((line, found.as_str()), (10, "inf"));
    assert!(expected.contains("finite"));
    let (line, _, found) = parse_err_amc(&AMC_MINI.replace("up 90", "arm 90"), &asf);
    assert_eq!((line, found.as_str()), (10, "arm"));
    let (line, expected, _) = parse_err_amc(&AMC_MINI.replace("up 90\n", "up 90\nup 90\n"), &asf);
    assert_eq!(line, 11);
    assert!(expected.contains("once per frame"));
    // A missing bone line, reported at its frame.
    let (line, expected, found) = parse_err_amc(&AMC_MINI.replace("up 0\n", ""), &asf);
    assert_eq!((line, found.as_str()), (4, "the next frame"));
    assert!(expected.contains("'up' in frame 1"), "{expected}");
    // Frame numbers must be contiguous.
    let (line, expected, found) = parse_err_amc(&AMC_MINI.replace("\n2\n", "\n3\n"), &asf);
    assert_eq!((line, found.as_str()), (8, "3"));
    assert!(expected.contains("frame number 2"));
    // Truncated: last frame cut after its root line.
    let cut = &AMC_MINI[..AMC_MINI.find("up 90").unwrap()];
    let (line, expected, found) = parse_err_amc(cut, &asf);
    assert_eq!((line, found.as_str()), (9, "end of file"));
    assert!(expected.contains("in frame 2"));
    // Bone lines before any frame number.
    let (line, expected, _) = parse_err_amc(":DEGREES\nroot 0 0 0 0 0 0\n", &asf);
    assert_eq!(line, 2);
    assert!(expected.contains("frame number"));
    // Header only: no frames, a short motion on import.
    assert!(matches!(
        import_asf_amc(ASF_MINI, ":FULLY-SPECIFIED\n:DEGREES\n"),
        Err(MotionError::TooShort { frames: 0, .. })
    ));
    // Our small skeleton lacks the CMU bones: a mapping error naming them.
    match import_asf_amc(ASF_MINI, AMC_MINI) {
        Err(MotionError::Mapping(m)) => assert!(m.contains("lfemur")),
        other => panic!("{other:?}"),
    }
}
