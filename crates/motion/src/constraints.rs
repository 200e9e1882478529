//! Projection of feature rows onto joint-position constraints: the rows that are closest to
//! given rows (in the sense below) while their recovered joints pass exactly through given
//! global positions.
//!
//! The 263-d feature stores the root track as per-frame velocities and the other joints relative
//! to the root (see [`crate::features`]), so a position constraint is met in two parts:
//! - **pelvis points** move the root track: the planar offset between the wanted and the current
//!   root position is interpolated linearly between constrained frames (zero at frame 0, where
//!   the representation pins the root to the origin; held after the last constrained frame) and
//!   the root velocities are rewritten to follow the shifted track under the rows' own headings;
//!   the root height is set on the constrained frames.
//! - **other joints** get their root-relative (`ric`) position rewritten on the constrained
//!   frames, in the facing frame of that frame, after the root has moved.
//!
//! Heading, rotations, local velocities and contacts are left as they are: used inside a flow
//! sampler, the model reconciles them with the moved positions in the following steps.

use crate::features::{headings, recover_joints, yaw_inv_rotate, FeatureRow, RIC};
use crate::skeleton::NUM_JOINTS;
use crate::{MotionError, Result};

/// One controlled point: the global position (metres, Y up, the frame the features are
/// recovered in) that `joint` must take on `frame`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointTarget {
    pub frame: usize,
    pub joint: usize,
    pub position: [f32; 3],
    /// Whether the height (`position[1]`) is a constraint too; `false` for a path drawn on the
    /// floor, whose height is only a placeholder.
    pub height: bool,
}

impl JointTarget {
    /// A point constrained in all three coordinates.
    pub fn at(frame: usize, joint: usize, position: [f32; 3]) -> Self {
        JointTarget { frame, joint, position, height: true }
    }
}

/// `qrot(q, v)` for `q = (cos θ, 0, sin θ, 0)`: the inverse of `yaw_inv_rotate(θ, ·)`.
pub(crate) fn yaw_rotate(theta: f64, v: [f64; 3]) -> [f64; 3] {
    yaw_inv_rotate(-theta, v)
}

/// Rewrites `rows` (denormalised features) so that the joints recovered from them pass through
/// every target; see the module doc for what changes. A pelvis target on frame 0 can only set
/// the height there (the representation starts the root at the origin). Errors on a target
/// outside the rows or a non-finite position; no target leaves the rows unchanged.
pub fn project_onto_targets(rows: &mut [FeatureRow], targets: &[JointTarget]) -> Result<()> {
    let n = rows.len();
    for (i, t) in targets.iter().enumerate() {
        if t.frame >= n || t.joint >= NUM_JOINTS {
            return Err(MotionError::invalid(
                "joint targets",
                format!(
                    "target {i}: joint {} on frame {} is outside the motion ({n} frames, {NUM_JOINTS} joints)",
                    t.joint, t.frame
                ),
            ));
        }
        if t.position.iter().any(|v| !v.is_finite()) {
            return Err(MotionError::invalid(
                "joint targets",
                format!("target {i}: position {:?} is not finite", t.position),
            ));
        }
    }
    if targets.is_empty() || n == 0 {
        return Ok(());
    }
    // Headings θ_t and the current root track P_t, integrated as in `recover_joints`.
    let theta = headings(rows);
    let track: Vec<[f64; 2]> = recover_joints(rows).iter().map(|p| [p[0][0] as f64, p[0][2] as f64]).collect();

    // Planar offsets at the anchors: frame 0 (always 0) and every pelvis target after it.
    let mut anchors: Vec<(usize, [f64; 2])> = vec![(0, [0.0, 0.0])];
    let mut pelvis: Vec<&JointTarget> = targets.iter().filter(|t| t.joint == 0).collect();
    pelvis.sort_by_key(|t| t.frame);
    for t in &pelvis {
        if t.height {
            rows[t.frame][3] = t.position[1];
        }
        if t.frame == 0 {
            continue;
        }
        let o = [t.position[0] as f64 - track[t.frame][0], t.position[2] as f64 - track[t.frame][1]];
        match anchors.last_mut() {
            Some(last) if last.0 == t.frame => last.1 = o, // a repeated frame: the last one wins
            _ => anchors.push((t.frame, o)),
        }
    }
    if anchors.len() > 1 {
        let offset = |f: usize| -> [f64; 2] {
            let k = anchors.partition_point(|a| a.0 <= f);
            if k == anchors.len() {
                return anchors[k - 1].1;
            }
            let ((f0, o0), (f1, o1)) = (anchors[k - 1], anchors[k]);
            let w = (f - f0) as f64 / (f1 - f0) as f64;
            [o0[0] + w * (o1[0] - o0[0]), o0[1] + w * (o1[1] - o0[1])]
        };
        let moved: Vec<[f64; 2]> = (0..n)
            .map(|f| {
                let o = offset(f);
                [track[f][0] + o[0], track[f][1] + o[1]]
            })
            .collect();
        // Row t−1's velocity carries the root from t−1 to t, in the facing frame of t.
        for t in 1..n {
            let d = [moved[t][0] - moved[t - 1][0], 0.0, moved[t][1] - moved[t - 1][1]];
            let v = yaw_rotate(theta[t], d);
            rows[t - 1][1] = v[0] as f32;
            rows[t - 1][2] = v[2] as f32;
        }
    }
    // Root-relative joints, against the (possibly moved) root.
    let track: Vec<[f64; 2]> = recover_joints(rows).iter().map(|p| [p[0][0] as f64, p[0][2] as f64]).collect();
    for t in targets.iter().filter(|t| t.joint > 0) {
        let f = t.frame;
        let c = RIC.start + 3 * (t.joint - 1);
        let y = if t.height { t.position[1] } else { rows[f][c + 1] };
        let rel = [t.position[0] as f64 - track[f][0], y as f64, t.position[2] as f64 - track[f][1]];
        let r = yaw_rotate(theta[f], rel);
        rows[f][c] = r[0] as f32;
        rows[f][c + 1] = r[1] as f32;
        rows[f][c + 2] = r[2] as f32;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::FEATURE_DIM;

    /// A walk that turns: forward velocity 0.03 m/frame, yaw 0.01 rad/frame, arms out.
    fn turning_walk(n: usize) -> Vec<FeatureRow> {
        (0..n)
            .map(|t| {
                let mut r = [0f32; FEATURE_DIM];
                r[0] = 0.01;
                r[2] = 0.03;
                r[3] = 0.9 + 0.02 * (t as f32 * 0.3).sin();
                for j in 1..NUM_JOINTS {
                    let c = RIC.start + 3 * (j - 1);
                    r[c] = 0.05 * j as f32;
                    r[c + 1] = 0.9 + 0.03 * j as f32;
                    r[c + 2] = 0.01 * t as f32;
                }
                r
            })
            .collect()
    }

    fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }

    #[test]
    fn pelvis_path_is_met_on_every_constrained_frame() {
        let mut rows = turning_walk(60);
        // A straight line along +X, 2 m in 60 frames, at 0.95 m height, on every 3rd frame.
        let targets: Vec<JointTarget> =
            (0..60).step_by(3).map(|f| JointTarget::at(f, 0, [f as f32 / 30.0, 0.95, 0.0])).collect();
        let before = recover_joints(&rows);
        project_onto_targets(&mut rows, &targets).unwrap();
        let after = recover_joints(&rows);
        for t in &targets {
            assert!(
                dist(after[t.frame][0], t.position) < 1e-4,
                "frame {}: {:?} vs {:?}",
                t.frame,
                after[t.frame][0],
                t.position
            );
        }
        // It really moved: before, the walk went along +Z.
        assert!(dist(before[57][0], targets[19].position) > 1.0);
        // Heading and the body relative to the root are untouched.
        for (a, b) in rows.iter().zip(turning_walk(60).iter()) {
            assert_eq!(a[0], b[0]);
            assert_eq!(&a[RIC], &b[RIC]);
        }
    }

    #[test]
    fn offsets_interpolate_between_sparse_pelvis_points_and_hold_after() {
        let mut rows = turning_walk(50);
        let before = recover_joints(&rows);
        let goal = [before[20][0][0] + 1.0, 0.9, before[20][0][2]];
        project_onto_targets(&mut rows, &[JointTarget::at(20, 0, goal)]).unwrap();
        let after = recover_joints(&rows);
        assert!(dist(after[20][0], goal) < 1e-4);
        // Half-way to frame 20 the track moved by half the offset; after it, by all of it.
        assert!((after[10][0][0] - before[10][0][0] - 0.5).abs() < 1e-4);
        assert!((after[40][0][0] - before[40][0][0] - 1.0).abs() < 1e-4);
        assert!(after[0][0][0].abs() < 1e-6 && after[0][0][2].abs() < 1e-6, "the root starts at the origin");
    }

    #[test]
    fn a_hand_and_a_full_keyframe_are_met_with_the_root_moved() {
        let mut rows = turning_walk(40);
        let mut targets = vec![JointTarget::at(5, 21, [0.4, 1.5, 0.2])];
        // A keyframe: all 22 joints on frame 30, a pose 0.5 m to the side of the current one.
        let key = recover_joints(&rows)[30];
        for (j, p) in key.iter().enumerate() {
            targets.push(JointTarget::at(30, j, [p[0] + 0.5, p[1], p[2] - 0.2]));
        }
        project_onto_targets(&mut rows, &targets).unwrap();
        let after = recover_joints(&rows);
        for t in &targets {
            assert!(dist(after[t.frame][t.joint], t.position) < 1e-4, "joint {} frame {}", t.joint, t.frame);
        }
    }

    #[test]
    fn a_floor_path_leaves_the_height_alone() {
        let mut rows = turning_walk(30);
        let heights: Vec<f32> = rows.iter().map(|r| r[3]).collect();
        let targets: Vec<JointTarget> = (0..30)
            .map(|f| JointTarget { frame: f, joint: 0, position: [0.0, 5.0, f as f32 * 0.02], height: false })
            .collect();
        project_onto_targets(&mut rows, &targets).unwrap();
        let after = recover_joints(&rows);
        for t in &targets {
            let p = after[t.frame][0];
            assert!((p[0] - t.position[0]).abs() < 1e-4 && (p[2] - t.position[2]).abs() < 1e-4, "frame {}", t.frame);
            assert_eq!(p[1], heights[t.frame], "height kept on frame {}", t.frame);
        }
    }

    #[test]
    fn bad_targets_are_refused_and_none_change_nothing() {
        let mut rows = turning_walk(10);
        let orig = rows.clone();
        assert!(project_onto_targets(&mut rows, &[JointTarget::at(10, 0, [0.0; 3])]).is_err());
        assert!(project_onto_targets(&mut rows, &[JointTarget::at(1, 22, [0.0; 3])]).is_err());
        assert!(project_onto_targets(&mut rows, &[JointTarget::at(1, 3, [f32::NAN, 0.0, 0.0])]).is_err());
        project_onto_targets(&mut rows, &[]).unwrap();
        assert_eq!(rows, orig);
    }
}
