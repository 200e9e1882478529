//! Golden tests against HumanML3D's own reference pair (`new_joints/012314.npy`,
//! `new_joint_vecs/012314.npy`) and statistics (`Mean.npy`, `Std.npy`).
//!
//! Needs `shared/data/humanml3d-reference/` (env `MOTIONLAB_SHARED`, or `../shared` beside the
//! workspace). Run with `-- --nocapture` to see the measured errors.

use std::path::PathBuf;

use motion::features::{self, ExtractMode, FeatureRow, Stats, FEATURE_DIM, GROUPS, LOCAL_VEL, RIC};
use motion::io::npy::read_npy_file;
use motion::quat::{normalize, Quat};
use motion::skeleton::{forward_kinematics, target_offsets, NUM_JOINTS};
use motion::Pose;

fn hml3d_dir() -> PathBuf {
    testdata::shared_path("data/humanml3d-reference/HumanML3D/new_joints/012314.npy");
    testdata::shared_path("data/humanml3d-reference/HumanML3D")
}

fn reference_joints() -> Vec<Pose> {
    read_npy_file(&hml3d_dir().join("new_joints/012314.npy")).unwrap().to_poses().unwrap()
}

fn reference_features() -> Vec<FeatureRow> {
    read_npy_file(&hml3d_dir().join("new_joint_vecs/012314.npy")).unwrap().to_rows::<FEATURE_DIM>().unwrap()
}

fn max_pose_error(a: &[Pose], b: &[Pose]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| p.iter().zip(q).flat_map(|(u, v)| (0..3).map(move |i| (u[i] - v[i]).abs())))
        .fold(0.0, f32::max)
}

/// Max absolute error per feature group over `rows` (and the row where it occurs).
fn group_errors(ours: &[FeatureRow], reference: &[FeatureRow], rows: std::ops::Range<usize>) -> Vec<(f32, usize)> {
    GROUPS
        .iter()
        .map(|(_, g)| {
            let mut worst = (0.0f32, 0usize);
            for t in rows.clone() {
                for c in g.clone() {
                    let e = (ours[t][c] - reference[t][c]).abs();
                    if e > worst.0 {
                        worst = (e, t);
                    }
                }
            }
            worst
        })
        .collect()
}

fn print_groups(title: &str, errs: &[(f32, usize)]) {
    println!("{title}");
    for ((name, g), (e, t)) in GROUPS.iter().zip(errs) {
        println!("  {name:<13} [{:>3}..{:>3})  max abs error {e:.3e}  (row {t})", g.start, g.end);
    }
}

#[test]
fn recovery_reproduces_new_joints() {
    let rows = reference_features();
    let joints = reference_joints();
    assert_eq!((rows.len(), joints.len()), (170, 170));
    let recovered = features::recover_joints(&rows);
    let err = max_pose_error(&recovered, &joints);
    println!("recover(new_joint_vecs/012314) vs new_joints/012314: max abs error {err:.3e} m over 170 x 22 x 3");
    assert!(err < 1e-4, "recovery error {err}");
    // The files are f32; a faithful recovery is at the level of their rounding.
    assert!(err < 1e-6, "recovery error {err} is above f32 rounding level");
}

/// The smoothing window of the facing filter (σ = 20 frames, radius 80, boundary "nearest").
const FILTER_RADIUS: usize = 80;

#[test]
fn extraction_reproduces_new_joint_vecs() {
    let joints = reference_joints();
    let reference = reference_features();
    let ours = features::extract_features(&joints, ExtractMode::Hml3d).unwrap();
    // 170 joint frames -> 169 rows; they correspond to reference rows 0..169.
    assert_eq!(ours.len(), 169);
    let all = group_errors(&ours, &reference, 0..169);
    print_groups("extract(new_joints/012314) vs new_joint_vecs/012314, all 169 rows:", &all);

    // Why the rows are not all equal: the reference was extracted from 171 canonical frames and
    // `new_joints` holds only the first 170 of them (recovered from the 170 rows). Everything in
    // row t depends on frames t and t+1 only, except the facing rotations r_t and r_{t+1}: they
    // come from a Gaussian filter (σ = 20, radius 80, edge mode "nearest") over the whole clip.
    // Where that window reaches past frame 169, our filter repeats frame 169 where the original
    // saw frame 170, so r_t drifts slightly, and with it every root-frame quantity (ω, root
    // velocity, ric, local velocity) and the first-bone rotation of each chain (6D). Rows whose
    // windows (for r_t and r_{t+1}) end inside the clip, t + 1 + 80 ≤ 169, are unaffected.
    let inside = 0..(169 - FILTER_RADIUS);
    let clean = group_errors(&ours, &reference, inside.clone());
    print_groups(&format!("rows {inside:?} (facing window inside the clip):"), &clean);
    for ((name, _), (e, t)) in GROUPS.iter().zip(&clean) {
        assert!(*e < 1e-4, "{name}: {e} at row {t} where the filter window is complete");
    }
    // Over all rows: root height, root velocity, local velocity and contacts stay within 1e-3
    // (measured 6.0e-8 .. 4.1e-4); ric reaches 6.8e-3 and rot 1.3e-2 on the last rows, which is
    // the boundary effect above (see `extraction_matches_with_the_missing_last_frame` for proof).
    let bound = |name: &str| match name {
        "ric" => 1e-2,
        "rot" => 2e-2,
        _ => 1e-3,
    };
    for ((name, _), (e, t)) in GROUPS.iter().zip(&all) {
        assert!(*e < bound(name), "{name}: {e} at row {t}");
    }
    assert_eq!(all[6].0, 0.0, "foot contacts must be identical");
}

/// Rebuilds the canonical frame 170 that `new_joints` lacks from the reference's last row
/// (`G[170] = G[169] + r_169⁻¹ ⊗ u[169]`, r_169 from the integrated yaw), then extracts from the
/// 171 frames the original saw. All 170 rows then agree at f32 rounding level, rotations included:
/// the residual differences above are the facing filter's boundary, not the implementation.
#[test]
fn extraction_matches_with_the_missing_last_frame() {
    let mut joints = reference_joints();
    let reference = reference_features();
    let theta: f64 = reference[..169].iter().map(|r| r[0] as f64).sum();
    let r169_inv = Quat::new(theta.cos() as f32, 0.0, -(theta.sin() as f32), 0.0);
    let last = joints[169];
    let u = &reference[169][LOCAL_VEL];
    let next: Pose = std::array::from_fn(|j| {
        let d = r169_inv.rotate([u[3 * j], u[3 * j + 1], u[3 * j + 2]]);
        [last[j][0] + d[0], last[j][1] + d[1], last[j][2] + d[2]]
    });
    joints.push(next);
    let ours = features::extract_features(&joints, ExtractMode::Hml3d).unwrap();
    assert_eq!(ours.len(), 170);
    let errs = group_errors(&ours, &reference, 0..170);
    print_groups("extract(new_joints + reconstructed frame 170) vs new_joint_vecs, all 170 rows:", &errs);
    for ((name, _), (e, t)) in GROUPS.iter().zip(&errs) {
        assert!(*e < 5e-5, "{name}: {e} at row {t}");
    }
    assert_eq!(errs[6].0, 0.0);
}

#[test]
fn mean_and_std_load_and_round_trip() {
    let dir = hml3d_dir();
    let stats = Stats::from_npy_files(&dir.join("Mean.npy"), &dir.join("Std.npy")).unwrap();
    assert_eq!((stats.mean.len(), stats.std.len()), (FEATURE_DIM, FEATURE_DIM));
    // Std is constant inside each group, with HumanML3D's values.
    let expected = [0.01283, 0.01693, 0.15377, 0.12224, 0.29969, 0.01947, 0.35593];
    for ((name, g), e) in GROUPS.iter().zip(expected) {
        for c in g.clone() {
            assert!((stats.std[c] - e).abs() < 1e-5, "{name}: std[{c}] = {}", stats.std[c]);
        }
    }
    assert!((stats.mean[3] - 0.9386).abs() < 1e-4);
    let original = reference_features();
    let mut rows = original.clone();
    stats.normalize(&mut rows);
    // A normalised clip of the training set is roughly standard.
    let ric_mean = rows.iter().map(|r| r[RIC].iter().sum::<f32>() / 63.0).sum::<f32>() / rows.len() as f32;
    assert!(ric_mean.abs() < 2.0);
    assert!(rows.iter().zip(&original).any(|(a, b)| a != b));
    stats.denormalize(&mut rows);
    let err = rows
        .iter()
        .zip(&original)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs() / (1.0 + y.abs())))
        .fold(0.0f32, f32::max);
    println!("normalise -> denormalise with HumanML3D Mean/Std: max relative error {err:.3e}");
    assert!(err < 1e-5);
    // A file of the wrong shape is refused with a typed error.
    let wrong = Stats::from_npy_files(&dir.join("new_joint_vecs/012314.npy"), &dir.join("Std.npy"));
    assert!(matches!(wrong, Err(motion::MotionError::Invalid { .. })), "{wrong:?}");
}

#[test]
fn stats_from_features_average_std_inside_groups() {
    let rows = reference_features();
    let half = rows.len() / 2;
    let stats = Stats::from_features(&[&rows[..half], &rows[half..]]).unwrap();
    for (_, g) in GROUPS.iter() {
        assert!(stats.std[g.clone()].iter().all(|s| *s == stats.std[g.start] && *s > 0.0));
    }
    // Mean per dimension, exactly the column average.
    let m4: f64 = rows.iter().map(|r| r[4] as f64).sum::<f64>() / rows.len() as f64;
    assert!((stats.mean[4] as f64 - m4).abs() < 1e-6);
    // The ric group std is the average of the 63 per-dimension stds.
    let dim_std = |c: usize| {
        let m: f64 = rows.iter().map(|r| r[c] as f64).sum::<f64>() / rows.len() as f64;
        (rows.iter().map(|r| (r[c] as f64 - m).powi(2)).sum::<f64>() / rows.len() as f64).sqrt()
    };
    let ric: f64 = RIC.map(dim_std).sum::<f64>() / 63.0;
    assert!((stats.std[RIC.start] as f64 - ric).abs() < 1e-6);
    assert!(Stats::from_features(&[]).is_err());
}

/// A synthetic walk: turning root, swinging legs and arms, bobbing pelvis (local rotations, FK).
pub fn synthetic_walk(frames: usize, yaw0: f32) -> Vec<Pose> {
    let offsets = target_offsets();
    (0..frames)
        .map(|t| {
            let ph = t as f32 * 0.3;
            let yaw = yaw0 + 0.012 * t as f32;
            let mut q = [Quat::IDENTITY; NUM_JOINTS];
            q[0] = Quat::yaw(yaw);
            let x = [1.0, 0.0, 0.0];
            q[1] = Quat::from_axis_angle(x, -0.5 * ph.sin());
            q[2] = Quat::from_axis_angle(x, 0.5 * ph.sin());
            q[4] = Quat::from_axis_angle(x, 0.6 * (0.5 + 0.5 * (ph + 1.0).sin()));
            q[5] = Quat::from_axis_angle(x, 0.6 * (0.5 - 0.5 * (ph + 1.0).sin()));
            q[7] = Quat::from_axis_angle(x, -0.2 * ph.cos());
            q[3] = Quat::from_axis_angle(normalize([0.2, 1.0, 0.0]), 0.1 * ph.sin());
            q[16] = Quat::from_axis_angle([0.0, 0.0, 1.0], 0.25).mul(Quat::from_axis_angle(x, 0.4 * ph.sin()));
            q[17] = Quat::from_axis_angle([0.0, 0.0, 1.0], -0.25).mul(Quat::from_axis_angle(x, -0.4 * ph.sin()));
            q[18] = Quat::from_axis_angle(x, -0.3);
            q[19] = Quat::from_axis_angle(x, -0.3 - 0.1 * ph.cos());
            q[15] = Quat::from_axis_angle(x, 0.1);
            // Walk along the (turning) facing direction.
            let dist = 0.05 * t as f32;
            let heading = yaw0 + 0.006 * t as f32;
            let root = [1.3 + dist * heading.sin(), 0.93 + 0.02 * (2.0 * ph).sin(), -0.7 + dist * heading.cos()];
            forward_kinematics(&q, root, &offsets)
        })
        .collect()
}

#[test]
fn extract_then_recover_reproduces_the_canonical_positions() {
    let walk = synthetic_walk(90, 0.8);
    let (rows, g) = features::process(&walk, ExtractMode::Hml3d).unwrap();
    assert_eq!((rows.len(), g.len()), (89, 90));
    let recovered = features::recover_joints(&rows);
    let err = max_pose_error(&recovered, &g[..89]);
    println!("synthetic walk (90 frames): recover(extract(P)) vs canonical G: max abs error {err:.3e} m");
    assert!(err < 1e-4, "{err}");
    // The walk moves forward in its own frame (positive mean forward root velocity).
    let fwd = rows.iter().map(|r| r[2]).sum::<f32>() / rows.len() as f32;
    assert!((fwd - 0.05).abs() < 0.01, "forward speed {fwd}");
    // It turns left (the body yaws by +0.012 rad/frame about +Y). ω is the rate of r_t, which maps
    // world to facing, so a left turn gives ω < 0, at about half the body's rate (half angles).
    let w = rows[1..].iter().map(|r| r[0]).sum::<f32>() / (rows.len() - 1) as f32;
    println!("synthetic walk: mean ω {w:.5} (body yaw rate +0.012 rad/frame), mean forward velocity {fwd:.4} m/frame");
    assert!(w < -0.003 && w > -0.012, "yaw velocity {w}");
}
