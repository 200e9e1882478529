//! Rig mapping on synthetic skeletons: one per naming vocabulary, built from the reference
//! skeleton's poses, in several units, up axes, facings and first-frame poses, with extra finger,
//! twist and prop joints. Each must map to the expected joints and reproduce the reference
//! positions within 1 mm; non-humanoids must get a mapping error naming what was missing.

mod vocab;

use motion::quat::Vec3;
use motion::retarget::{map_skeleton, Decided, SourceSkeleton, Unit};
use motion::skeleton::{JOINT_NAMES, NUM_JOINTS};
use motion::{MotionError, Pose};
use vocab::*;

#[test]
fn every_vocabulary_and_variant_maps_within_1mm() {
    let mut failures = Vec::new();
    println!("{:<46} {:<28} {:>9} {:>10}  unit / up", "vocabulary", "variant", "mapped", "max err");
    for voc in vocabularies() {
        let skel = skeleton_of(&voc);
        for v in variants() {
            let first = if v.tpose_first { t_pose() } else { zero_pose() };
            let map = match map_skeleton(&skel, &frame(&voc, &v, &first)) {
                Ok(m) => m,
                Err(e) => {
                    println!("{:<46} {:<28} {:>9}", voc.name, v.label, "NO");
                    failures.push(format!("{} / {}: {e}", voc.name, v.label));
                    continue;
                }
            };
            let rep = map.report();
            // Arbitrary units: the fitted scale must match the reference figure's size.
            let scale_fix = if v.unit == Unit::Arbitrary { rep.units_per_metre / v.per_metre } else { 1.0 };
            let mut err = 0.0f32;
            for pose in [first, moved_pose()] {
                let got = map.apply(&frame(&voc, &v, &pose));
                let got: Pose = std::array::from_fn(|j| motion::quat::scale(got[j], scale_fix));
                err = err.max(max_err(&got, &expected(&voc, &v, &pose)));
            }
            println!(
                "{:<46} {:<28} {:>9} {:>8.3}mm  {} / {}",
                voc.name,
                v.label,
                "yes",
                err * 1000.0,
                rep.unit.name(),
                rep.up_axis.name()
            );
            if err > 1e-3 {
                failures.push(format!("{} / {}: max error {:.2} mm\n{rep}", voc.name, v.label, err * 1000.0));
            }
            if rep.unit != v.unit || rep.up_axis != v.up {
                failures.push(format!("{} / {}: detected {:?} {:?}", voc.name, v.label, rep.unit, rep.up_axis));
            }
            if v.unit == Unit::Arbitrary && (scale_fix - 1.0).abs() > 0.02 {
                failures.push(format!(
                    "{} / {}: fitted {} units per metre, built with {}",
                    voc.name, v.label, rep.units_per_metre, v.per_metre
                ));
            }
            if rep.skip_first_frame != v.tpose_first {
                failures.push(format!("{} / {}: skip_first_frame = {}", voc.name, v.label, rep.skip_first_frame));
            }
            let fallback = rep.warnings.iter().any(|w| w.contains("names did not decide"));
            if fallback != voc.name.starts_with("unnamed") {
                failures
                    .push(format!("{} / {}: names-vs-geometry path unexpected: {:?}", voc.name, v.label, rep.warnings));
            }
            for &(j, n) in &voc.names {
                if rep.joints[j].source != n {
                    failures.push(format!(
                        "{} / {}: {} mapped to {}, expected {n}",
                        voc.name, v.label, JOINT_NAMES[j], rep.joints[j].source
                    ));
                }
            }
            let interp = (0..NUM_JOINTS)
                .filter(|&j| !matches!(voc.expected[j], At::J(k) if k == j) && !matches!(voc.expected[j], At::Ahead(_)))
                .count();
            let got_interp = rep.joints.iter().filter(|r| r.decided == Decided::Interpolated).count();
            // Joints placed at another source joint (no toes) are not interpolations.
            let placed = (0..NUM_JOINTS).filter(|&j| matches!(voc.expected[j], At::J(k) if k != j)).count();
            if got_interp != interp - placed {
                failures.push(format!(
                    "{} / {}: {got_interp} interpolated joints, expected {}",
                    voc.name,
                    v.label,
                    interp - placed
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn report_names_every_joint_and_prints_a_table() {
    let voc = vocabularies().into_iter().find(|v| v.name == "Bandai-Namco").unwrap();
    let v = variants()[1];
    let map = map_skeleton(&skeleton_of(&voc), &frame(&voc, &v, &zero_pose())).unwrap();
    let rep = map.report();
    assert_eq!(rep.joints.len(), NUM_JOINTS);
    assert_eq!(rep.joints[6].source, "interpolated (Spine, Chest, 0.500)");
    assert_eq!(rep.ignored, vec!["joint_Root".to_string()]);
    let text = rep.to_string();
    for needle in ["spine2", "interpolated (Spine, Chest, 0.500)", "unit: cm", "up axis: +Y", "Toes_L"] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }
    let json = serde_json::to_string(&rep).unwrap();
    assert!(json.contains("\"unit\":\"Centimetre\""), "{json}");
}

fn expect_mapping_error(skel: &SourceSkeleton, pos: &[Vec3], needles: &[&str]) {
    match map_skeleton(skel, pos) {
        Err(MotionError::Mapping(m)) => {
            for n in needles {
                assert!(m.contains(n), "error {m:?} does not mention {n:?}");
            }
        }
        Err(e) => panic!("wrong error kind: {e}"),
        Ok(m) => panic!("mapped a non-humanoid:\n{}", m.report()),
    }
}

fn skel(rows: &[(&str, Option<usize>, Vec3)]) -> (SourceSkeleton, Vec<Vec3>) {
    (
        SourceSkeleton {
            names: rows.iter().map(|r| r.0.to_string()).collect(),
            parents: rows.iter().map(|r| r.1).collect(),
        },
        rows.iter().map(|r| r.2).collect(),
    )
}

#[test]
fn a_chain_of_joints_is_not_a_humanoid() {
    let (s, p) = skel(&[
        ("Bone", None, [0.0, 0.0, 0.0]),
        ("Bone.001", Some(0), [0.0, 1.0, 0.0]),
        ("Bone.002", Some(1), [0.0, 2.0, 0.0]),
        ("Bone.003", Some(2), [0.0, 3.0, 0.0]),
    ]);
    expect_mapping_error(&s, &p, &["not a humanoid", "left ankle/foot", "head", "leg chains"]);
}

#[test]
fn an_upper_body_without_legs_is_refused() {
    let voc = vocabularies().into_iter().find(|v| v.name == "Mixamo/HumanIK").unwrap();
    let keep: Vec<usize> = (0..voc.joints.len())
        .filter(|&i| !["Leg", "Foot", "Toe"].iter().any(|k| voc.joints[i].0.contains(k)))
        .collect();
    let names: Vec<String> = keep.iter().map(|&i| voc.joints[i].0.clone()).collect();
    let full = skeleton_of(&voc);
    let parents = keep.iter().map(|&i| full.parents[i].map(|p| keep.iter().position(|&k| k == p).unwrap())).collect();
    let v = variants()[0];
    let f = frame(&voc, &v, &zero_pose());
    let pos: Vec<Vec3> = keep.iter().map(|&i| f[i]).collect();
    expect_mapping_error(&SourceSkeleton { names, parents }, &pos, &["left ankle/foot", "right ankle/foot"]);
}

#[test]
fn a_quadruped_is_refused() {
    // Mixamo-style names on a dog: horizontal spine along +Z, four legs down, a tail.
    let (s, p) = skel(&[
        ("Hips", None, [0.0, 0.6, 0.0]),
        ("Spine", Some(0), [0.0, 0.6, 0.3]),
        ("Chest", Some(1), [0.0, 0.6, 0.6]),
        ("Neck", Some(2), [0.0, 0.7, 0.75]),
        ("Head", Some(3), [0.0, 0.8, 0.9]),
        ("LeftShoulder", Some(2), [0.08, 0.55, 0.62]),
        ("LeftArm", Some(5), [0.1, 0.45, 0.62]),
        ("LeftForeArm", Some(6), [0.1, 0.25, 0.62]),
        ("LeftHand", Some(7), [0.1, 0.03, 0.62]),
        ("RightShoulder", Some(2), [-0.08, 0.55, 0.62]),
        ("RightArm", Some(9), [-0.1, 0.45, 0.62]),
        ("RightForeArm", Some(10), [-0.1, 0.25, 0.62]),
        ("RightHand", Some(11), [-0.1, 0.03, 0.62]),
        ("LeftUpLeg", Some(0), [0.1, 0.55, 0.0]),
        ("LeftLeg", Some(13), [0.1, 0.3, 0.05]),
        ("LeftFoot", Some(14), [0.1, 0.05, -0.02]),
        ("LeftToeBase", Some(15), [0.1, 0.0, 0.04]),
        ("RightUpLeg", Some(0), [-0.1, 0.55, 0.0]),
        ("RightLeg", Some(17), [-0.1, 0.3, 0.05]),
        ("RightFoot", Some(18), [-0.1, 0.05, -0.02]),
        ("RightToeBase", Some(19), [-0.1, 0.0, 0.04]),
        ("Tail1", Some(0), [0.0, 0.62, -0.2]),
        ("Tail2", Some(21), [0.0, 0.6, -0.4]),
    ]);
    expect_mapping_error(&s, &p, &["not an upright humanoid", "quadruped"]);
    // The same dog with meaningless names: still refused.
    let s2 =
        SourceSkeleton { names: (0..s.names.len()).map(|i| format!("Joint{i}")).collect(), parents: s.parents.clone() };
    assert!(matches!(map_skeleton(&s2, &p), Err(MotionError::Mapping(_))));
}

#[test]
fn malformed_input_gets_typed_errors() {
    let (s, p) = skel(&[("Hips", None, [0.0, 1.0, 0.0]), ("Spine", Some(0), [0.0, 1.2, 0.0])]);
    expect_mapping_error(&s, &p[..1], &["2 joints", "1 positions"]);
    let bad = SourceSkeleton { names: s.names.clone(), parents: vec![Some(1), Some(0)] };
    expect_mapping_error(&bad, &p, &["cycle"]);
    let bad = SourceSkeleton { names: s.names.clone(), parents: vec![None, Some(7)] };
    expect_mapping_error(&bad, &p, &["invalid parent"]);
    expect_mapping_error(&s, &[[0.0, f32::NAN, 0.0], [0.0, 1.0, 0.0]], &["non-finite"]);
    // A frame of the wrong length is reported by try_apply.
    let voc = vocabularies().into_iter().next().unwrap();
    let v = variants()[0];
    let map = map_skeleton(&skeleton_of(&voc), &frame(&voc, &v, &zero_pose())).unwrap();
    assert!(map.try_apply(&[[0.0; 3]; 3]).is_err());
    assert!(map.apply(&[[0.0; 3]; 3])[21][0].is_nan());
}

#[test]
fn mirrored_names_are_kept_but_warned() {
    // Names say left where the geometry says right.
    let voc = vocabularies().into_iter().find(|v| v.name == "SMPL").unwrap();
    let mut skel = skeleton_of(&voc);
    for n in skel.names.iter_mut() {
        *n = if let Some(r) = n.strip_prefix("L_") {
            format!("R_{r}")
        } else if let Some(r) = n.strip_prefix("R_") {
            format!("L_{r}")
        } else {
            n.clone()
        };
    }
    let v = variants()[0];
    let map = map_skeleton(&skel, &frame(&voc, &v, &zero_pose())).unwrap();
    let rep = map.report();
    assert!(rep.warnings.iter().any(|w| w.contains("disagree on left/right")), "{rep}");
    assert_eq!(rep.joints[1].source, "L_Hip");
}
