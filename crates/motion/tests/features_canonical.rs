//! Feature-level checks that need no reference data: canonical orientation for any initial yaw,
//! invariance of the features to where and how a clip starts, mirroring, and the two modes.

use motion::features::{self, ExtractMode, CONTACTS, FEATURE_DIM, RIC};
use motion::mirror::mirror_poses;
use motion::quat::Quat;
use motion::skeleton::{forward_kinematics, target_offsets, NUM_JOINTS};
use motion::Pose;

/// A walking clip facing `yaw` at frame 0 (radians about +Y; 0 faces +Z), starting at `start`.
fn walk(frames: usize, yaw: f32, start: [f32; 2], scale: f32) -> Vec<Pose> {
    let offsets: [[f32; 3]; NUM_JOINTS] = target_offsets().map(|o| o.map(|x| x * scale));
    let x = [1.0, 0.0, 0.0];
    (0..frames)
        .map(|t| {
            let ph = t as f32 * 0.35;
            let mut q = [Quat::IDENTITY; NUM_JOINTS];
            q[0] = Quat::yaw(yaw + 0.01 * t as f32);
            q[1] = Quat::from_axis_angle(x, -0.45 * ph.sin());
            q[2] = Quat::from_axis_angle(x, 0.45 * ph.sin());
            q[4] = Quat::from_axis_angle(x, 0.3 + 0.3 * ph.cos());
            q[5] = Quat::from_axis_angle(x, 0.3 - 0.3 * ph.cos());
            q[16] = Quat::from_axis_angle([0.0, 0.0, 1.0], 0.3);
            q[17] = Quat::from_axis_angle([0.0, 0.0, 1.0], -0.3);
            q[18] = Quat::from_axis_angle(x, 0.35 * ph.sin());
            q[19] = Quat::from_axis_angle(x, -0.35 * ph.sin());
            let h = yaw + 0.005 * t as f32;
            let d = 0.045 * t as f32 * scale;
            let root = [start[0] + d * h.sin(), (0.9 + 0.015 * (2.0 * ph).cos()) * scale, start[1] + d * h.cos()];
            forward_kinematics(&q, root, &offsets)
        })
        .collect()
}

#[test]
fn left_hip_lies_on_plus_x_after_canonicalisation_for_any_yaw() {
    for yaw in [0.0f32, 0.7, 1.6, 2.5, std::f32::consts::PI, -0.4, -1.9, -2.9] {
        let clip = walk(40, yaw, [2.0, -3.0], 1.0);
        let (rows, g) = features::process(&clip, ExtractMode::Hml3d).unwrap();
        let (pelvis, lhip, rhip) = (g[0][0], g[0][1], g[0][2]);
        assert!(lhip[0] - pelvis[0] > 0.09, "yaw {yaw}: left hip at {lhip:?}, pelvis {pelvis:?}");
        assert!(rhip[0] - pelvis[0] < -0.09, "yaw {yaw}");
        assert!((lhip[2] - pelvis[2]).abs() < 1e-4, "yaw {yaw}: hips not across X");
        let f = features::facing_direction(&g[0]).unwrap();
        assert!((f[2] - 1.0).abs() < 1e-6, "yaw {yaw}: frame 0 faces {f:?}");
        // Origin and floor.
        assert!(pelvis[0].abs() < 1e-6 && pelvis[2].abs() < 1e-6);
        let floor = g.iter().flat_map(|p| p.iter().map(|v| v[1])).fold(f32::INFINITY, f32::min);
        assert!(floor.abs() < 1e-6);
        // The ric entry of the left hip (joint 1) in row 0 is on +X too, and the walk goes forward.
        assert!(rows[0][RIC.start] > 0.09, "yaw {yaw}");
        assert!(rows.iter().map(|r| r[2]).sum::<f32>() > 0.0);
    }
}

#[test]
fn features_do_not_depend_on_start_position_heading_or_body_size() {
    let a = features::extract_features(&walk(50, 0.3, [0.0, 0.0], 1.0), ExtractMode::Hml3d).unwrap();
    let b = features::extract_features(&walk(50, -2.2, [5.0, -7.5], 1.0), ExtractMode::Hml3d).unwrap();
    // A 1.3x larger body: uniform_skeleton rescales it (root track by the leg ratio).
    let c = features::extract_features(&walk(50, 0.3, [0.0, 0.0], 1.3), ExtractMode::Hml3d).unwrap();
    for other in [&b, &c] {
        let err = a
            .iter()
            .zip(other.iter())
            .flat_map(|(x, y)| x.iter().zip(y.iter()).map(|(p, q)| (p - q).abs()))
            .fold(0.0f32, f32::max);
        assert!(err < 1e-4, "max feature difference {err}");
    }
}

#[test]
fn uniform_skeleton_sets_reference_bone_lengths() {
    let big = walk(5, 1.0, [0.0, 0.0], 1.25);
    let u = features::uniform_skeleton(&big).unwrap();
    for p in &u {
        for j in 1..NUM_JOINTS {
            let par = motion::skeleton::PARENTS[j];
            let l = motion::quat::norm(motion::quat::sub(p[j], p[par]));
            assert!((l - motion::skeleton::TARGET_LENGTHS[j]).abs() < 1e-5, "joint {j}: {l}");
        }
    }
    // Root track scaled by the leg ratio 1/1.25.
    assert!((u[4][0][1] - big[4][0][1] / 1.25).abs() < 1e-5);
    assert!(features::uniform_skeleton(&big[..1]).is_err());
}

#[test]
fn mirrored_clip_gives_mirrored_features() {
    // The reference skeleton is slightly asymmetric (e.g. shoulder bones 0.1316 vs 0.1230 m), and
    // uniform_skeleton gives the mirrored clip's left side the left lengths, so the mirror image is
    // only approximately the mirrored features: the bounds below allow for those millimetres.
    let clip = walk(60, 0.9, [1.0, 1.0], 1.0);
    let a = features::extract_features(&clip, ExtractMode::Hml3d).unwrap();
    let m = features::extract_features(&mirror_poses(&clip), ExtractMode::Hml3d).unwrap();
    let mut worst = [0.0f32; 5];
    let mut contact_mismatch = 0;
    for (ra, rm) in a.iter().zip(&m) {
        // Yaw velocity and sideways velocity change sign, forward velocity and height do not.
        worst[0] = worst[0].max((ra[0] + rm[0]).abs());
        worst[1] = worst[1].max((ra[1] + rm[1]).abs());
        worst[2] = worst[2].max((ra[2] - rm[2]).abs());
        worst[3] = worst[3].max((ra[3] - rm[3]).abs());
        // The ric position of the left wrist (joint 20) mirrors the right wrist (21).
        let (l, r) = (RIC.start + 3 * 19, RIC.start + 3 * 20);
        worst[4] = worst[4].max((rm[l] + ra[r]).abs()).max((rm[l + 1] - ra[r + 1]).abs());
        // Left contacts of the mirror are the right contacts of the original.
        let c = CONTACTS.start;
        let swapped = [ra[c + 2], ra[c + 3], ra[c], ra[c + 1]];
        contact_mismatch += (0..4).filter(|&k| rm[c + k] != swapped[k]).count();
    }
    println!("mirror vs original: |Δω| {:.1e}, |Δvx| {:.1e}, |Δvz| {:.1e}, |Δy| {:.1e}, wrist ric {:.1e} m, contact mismatches {contact_mismatch}/{}",
        worst[0], worst[1], worst[2], worst[3], worst[4], 4 * a.len());
    assert!(worst[0] < 1e-3 && worst[1] < 2e-3 && worst[2] < 2e-3, "{worst:?}");
    assert!(worst[3] < 5e-3 && worst[4] < 2e-2, "{worst:?}");
    assert!(contact_mismatch <= a.len() / 10, "{contact_mismatch} contact flags differ");
    assert!(a.iter().flat_map(|r| r[CONTACTS].iter()).any(|&c| c == 1.0), "the walk has foot contacts");
    assert!(a.iter().flat_map(|r| r[CONTACTS].iter()).any(|&c| c == 0.0), "and swing phases");
}

#[test]
fn modes_differ_as_documented() {
    let clip = walk(60, 0.0, [0.0, 0.0], 1.0);
    let (h, g) = features::process(&clip, ExtractMode::Hml3d).unwrap();
    let (f, g2) = features::process(&clip, ExtractMode::Fixed).unwrap();
    // Steps 1-4 are the same in both modes (step 1's IK facing only changes rounding).
    let dg = g
        .iter()
        .zip(&g2)
        .flat_map(|(p, q)| p.iter().zip(q).map(|(u, v)| motion::quat::norm(motion::quat::sub(*u, *v))));
    assert!(dg.fold(0.0f32, f32::max) < 1e-5);
    assert_eq!(h.len(), f.len());
    assert!(h.iter().all(|r| r.len() == FEATURE_DIM));
    // Hml3d forces r_0 = identity, so recovery reproduces G; Fixed does not force it, and its
    // recovery comes out rotated about the vertical by the frame-0 facing offset.
    let err = |rows: &[[f32; FEATURE_DIM]]| {
        features::recover_joints(rows)
            .iter()
            .zip(&g)
            .flat_map(|(p, q)| p.iter().zip(q).map(|(u, v)| motion::quat::norm(motion::quat::sub(*u, *v))))
            .fold(0.0f32, f32::max)
    };
    assert!(err(&h) < 1e-4);
    assert!(err(&f) > 1e-3);
    // The foot contacts and root height do not depend on the facing at all.
    for (a, b) in h.iter().zip(&f) {
        assert_eq!(a[CONTACTS], b[CONTACTS]);
        assert_eq!(a[3], b[3]);
    }
}
