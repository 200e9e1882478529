//! BVH export: rig structure, and export → import round trips on real motions.

use motion::io::amc::import_asf_amc;
use motion::io::bvh::{import_bvh, parse_bvh, Channel};
use motion::io::bvh_export::export_bvh;
use motion::io::npy::read_npy;
use motion::quat::{norm, sub};
use motion::skeleton::{JOINT_NAMES, PARENTS};
use motion::{JointMotion, Pose};
use std::path::PathBuf;

fn shared() -> PathBuf {
    testdata::shared()
}

fn hml3d_012314() -> JointMotion {
    let bytes = std::fs::read(shared().join("data/humanml3d-reference/HumanML3D/new_joints/012314.npy")).unwrap();
    JointMotion::new(20.0, read_npy(&bytes).unwrap().to_poses().unwrap())
}

/// Asserts equal lengths, then the largest joint distance.
fn max_error(a: &[Pose], b: &[Pose]) -> f32 {
    assert_eq!(a.len(), b.len());
    motion::skeleton::max_joint_distance(a, b)
}

#[test]
fn exported_rig_structure() {
    let m = hml3d_012314();
    let text = export_bvh(&m);
    let b = parse_bvh(&text).unwrap();
    assert_eq!(b.frames, m.len());
    assert!((b.frame_time - 0.05).abs() < 1e-7);
    assert_eq!(b.joints.len(), 22);
    assert_eq!(b.num_channels(), 6 + 21 * 3);
    let mut names: Vec<&str> = b.joints.iter().map(|j| j.name.as_str()).collect();
    names.sort();
    let mut ours = JOINT_NAMES.to_vec();
    ours.sort();
    assert_eq!(names, ours);
    // Parents are ours.
    for j in &b.joints[1..] {
        let ours = JOINT_NAMES.iter().position(|n| *n == j.name).unwrap();
        assert_eq!(b.joints[j.parent.unwrap()].name, JOINT_NAMES[PARENTS[ours]]);
        assert_eq!(j.channels.len(), 3);
        assert!(j.channels.iter().all(|c| c.is_rotation()));
    }
    assert_eq!(&b.joints[0].channels[..3], &[Channel::Xposition, Channel::Yposition, Channel::Zposition]);
    assert_eq!(b.joints.iter().filter(|j| j.end_site.is_some()).count(), 5);
    // Rest pose (all channels zero): legs and arms straight down, in centimetres.
    let zero = vec![0.0f32; b.joints.len()];
    let rest = b.forward_kinematics(
        &vec![motion::Quat::IDENTITY; b.joints.len()],
        &b.joints.iter().map(|j| j.offset).collect::<Vec<_>>(),
    );
    assert_eq!(zero.len(), 22);
    let at = |n: &str| rest[b.joint_index(n).unwrap()];
    for side in ["left", "right"] {
        let (hip, knee, ankle) =
            (at(&format!("{side}_hip")), at(&format!("{side}_knee")), at(&format!("{side}_ankle")));
        assert!(hip[1] > knee[1] + 30.0 && knee[1] > ankle[1] + 30.0, "{side} leg");
        assert!((hip[0] - knee[0]).abs() < 1e-3 && (knee[2] - ankle[2]).abs() < 1e-3, "{side} leg straight down");
        let (sh, el, wr) =
            (at(&format!("{side}_shoulder")), at(&format!("{side}_elbow")), at(&format!("{side}_wrist")));
        assert!(sh[1] > el[1] + 20.0 && el[1] > wr[1] + 20.0, "{side} arm hangs");
    }
    assert!(at("left_hip")[0] > 0.0 && at("right_hip")[0] < 0.0);
}

#[test]
fn round_trip_humanml3d_clip_within_a_millimetre() {
    let m = hml3d_012314();
    let back = import_bvh(&export_bvh(&m)).unwrap();
    assert_eq!(back.fps, 20.0);
    let err = max_error(&m.poses, &back.poses);
    eprintln!("round trip 012314 ({} frames): max joint error {:.3e} m", m.len(), err);
    assert!(err < 1e-3, "max error {err} m");
}

#[test]
fn round_trip_bandai_namco_import_within_a_millimetre() {
    let text = std::fs::read_to_string(shared().join("data/bandai-namco/dataset-1/data/dataset-1_walk_normal_001.bvh"))
        .unwrap();
    let m = import_bvh(&text).unwrap();
    let back = import_bvh(&export_bvh(&m)).unwrap();
    let err = max_error(&m.poses, &back.poses);
    eprintln!("round trip BN walk_normal_001 ({} frames): max joint error {:.3e} m", m.len(), err);
    assert!(err < 1e-3, "max error {err} m");
}

/// CMU's spine and collar bones move the hips/neck/collar points relative to each other, which
/// a rig with fixed offsets cannot follow exactly: the error stays small but is not zero.
#[test]
fn round_trip_cmu_walk_stays_close() {
    let dir = shared().join("data/cmu-asfamc/subjects/16");
    let m = import_asf_amc(
        &std::fs::read_to_string(dir.join("16.asf")).unwrap(),
        &std::fs::read_to_string(dir.join("16_15.amc")).unwrap(),
    )
    .unwrap();
    let back = import_bvh(&export_bvh(&m)).unwrap();
    let err = max_error(&m.poses, &back.poses);
    let mean: f32 =
        m.poses.iter().zip(&back.poses).flat_map(|(p, q)| p.iter().zip(q).map(|(u, v)| norm(sub(*u, *v)))).sum::<f32>()
            / (m.len() * 22) as f32;
    eprintln!("round trip CMU 16_15 ({} frames): max joint error {err:.4} m, mean {mean:.4} m", m.len());
    assert!(err < 0.05 && mean < 0.01, "max {err}, mean {mean}");
}

#[test]
fn angles_are_continuous_and_the_file_is_stable() {
    let m = hml3d_012314();
    assert_eq!(export_bvh(&m), export_bvh(&m));
    let bn = |f: &str| {
        import_bvh(&std::fs::read_to_string(shared().join("data/bandai-namco/dataset-1/data").join(f)).unwrap())
            .unwrap()
    };
    let cmu = shared().join("data/cmu-asfamc/subjects/05");
    let dance = import_asf_amc(
        &std::fs::read_to_string(cmu.join("05.asf")).unwrap(),
        &std::fs::read_to_string(cmu.join("05_02.amc")).unwrap(),
    )
    .unwrap();
    let clips = [
        ("012314", m),
        ("BN dance-short", bn("dataset-1_dance-short_normal_001.bvh")),
        ("BN kick", bn("dataset-1_kick_normal_001.bvh")),
        ("CMU 05_02", dance),
    ];
    for (name, m) in clips {
        let b = parse_bvh(&export_bvh(&m)).unwrap();
        let n = b.num_channels();
        let mut worst = 0.0f32;
        for f in 1..b.frames {
            for c in 3..n {
                worst = worst.max((b.data[f * n + c] - b.data[(f - 1) * n + c]).abs());
            }
        }
        eprintln!("{name}: largest channel step between frames {worst:.1}°");
        assert!(worst < 90.0, "{name}: a channel jumps {worst}° between two frames");
    }
}

#[test]
fn empty_motion_exports_a_valid_rig() {
    let text = export_bvh(&JointMotion::new(20.0, vec![]));
    let b = parse_bvh(&text).unwrap();
    assert_eq!((b.frames, b.joints.len()), (0, 22));
}
