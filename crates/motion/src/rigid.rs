//! One rigid skeleton from the model to the file: [`fit_rigid`] fits a motion's joint positions
//! onto a skeleton with constant bone lengths, the motion's own (median over frames), with the
//! pelvis and chest triangles of its mean geometry. Rotations are solved frame by frame exactly
//! as the BVH exporter solves them ([`crate::io::bvh_export`]), so the fitted motion is what a
//! written BVH file holds: showing the fitted motion in a viewport and writing the file give the
//! same rigid motion, and re-importing the file reproduces it within float rounding.
//!
//! A motion that already is rigid (forward kinematics of a 22-joint rig with fixed offsets:
//! HumanML3D data, Bandai-Namco imports) comes back unchanged; one whose bone lengths drift
//! (generated motions) or whose pelvis and chest points move independently (CMU's skeleton) is
//! projected onto the rig, and [`FitResidual`] says by how much.

use serde::Serialize;

use crate::io::bvh_export::solve_motion;
use crate::quat::{norm, sub, Quat, Vec3};
use crate::skeleton::{NUM_JOINTS, PARENTS};
use crate::{JointMotion, Pose};

/// Joint groups for residual summaries: (name, joints).
pub const JOINT_GROUPS: [(&str, &[usize]); 4] = [
    ("trunk and head", &[0, 3, 6, 9, 12, 15]),
    ("legs", &[1, 2, 4, 5, 7, 8, 10, 11]),
    ("collars and shoulders", &[13, 14, 16, 17]),
    ("elbows and wrists", &[18, 19, 20, 21]),
];

/// How far the fitted motion is from the given positions, metres.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FitResidual {
    /// Mean over frames, per joint.
    pub mean_m: [f32; NUM_JOINTS],
    /// Largest over frames, per joint.
    pub max_m: [f32; NUM_JOINTS],
}

impl FitResidual {
    /// Residual between two motions of equal length (frames beyond the shorter are ignored).
    pub fn between(fitted: &[Pose], observed: &[Pose]) -> FitResidual {
        let mut mean = [0.0f64; NUM_JOINTS];
        let mut max_m = [0.0f32; NUM_JOINTS];
        let n = fitted.len().min(observed.len());
        for (p, q) in fitted.iter().zip(observed).take(n) {
            for j in 0..NUM_JOINTS {
                let d = norm(sub(p[j], q[j]));
                mean[j] += d as f64;
                max_m[j] = max_m[j].max(d);
            }
        }
        let mean_m = std::array::from_fn(|j| if n > 0 { (mean[j] / n as f64) as f32 } else { 0.0 });
        FitResidual { mean_m, max_m }
    }

    /// `(group, mean, worst)` per [`JOINT_GROUPS`] entry, metres.
    pub fn groups(&self) -> Vec<(&'static str, f32, f32)> {
        JOINT_GROUPS
            .iter()
            .map(|(name, js)| {
                let mean = js.iter().map(|&j| self.mean_m[j]).sum::<f32>() / js.len() as f32;
                let worst = js.iter().map(|&j| self.max_m[j]).fold(0.0, f32::max);
                (*name, mean, worst)
            })
            .collect()
    }

    /// Mean over joints and frames, and the largest value, metres.
    pub fn overall(&self) -> (f32, f32) {
        (self.mean_m.iter().sum::<f32>() / NUM_JOINTS as f32, self.max_m.iter().cloned().fold(0.0, f32::max))
    }
}

/// A motion fitted onto a rigid skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct RigidFit {
    /// The fitted motion (same frame rate and length as the input).
    pub motion: JointMotion,
    /// Rest offsets of the rig (metres, parent frame; index 0 unused), as the BVH export writes
    /// them (HumanML3D rest directions, the motion's bone lengths and branch geometry).
    pub offsets: [Vec3; NUM_JOINTS],
    /// Bone lengths of the rig (metres; index 0 unused): the median over frames.
    pub bone_lengths: [f32; NUM_JOINTS],
    /// Local rotations per frame (`[0]` is the root's global rotation; the rest are relative to
    /// the parent, BVH sense), the rotations the BVH export writes.
    pub local_rotations: Vec<[Quat; NUM_JOINTS]>,
    /// Fitted against given positions.
    pub residual: FitResidual,
}

/// Fits `m` onto its rigid skeleton (see the module documentation). Frames with non-finite
/// positions fit to non-finite positions; an empty motion gives an empty fit.
pub fn fit_rigid(m: &JointMotion) -> RigidFit {
    let solved = solve_motion(&m.poses);
    let offsets = solved.rig.offsets;
    let bone_lengths = std::array::from_fn(|j| if j == 0 { 0.0 } else { norm(offsets[j]) });
    let residual = FitResidual::between(&solved.fitted, &m.poses);
    RigidFit {
        motion: JointMotion::new(m.fps, solved.fitted),
        offsets,
        bone_lengths,
        local_rotations: solved.locals,
        residual,
    }
}

/// Bone-length spread of a motion: per bone, the standard deviation over frames, metres (index 0
/// unused). Zero for a rigid motion.
pub fn bone_length_spread(m: &JointMotion) -> [f32; NUM_JOINTS] {
    std::array::from_fn(|j| {
        if j == 0 || m.poses.is_empty() {
            return 0.0;
        }
        let l: Vec<f64> = m.poses.iter().map(|p| norm(sub(p[j], p[PARENTS[j]])) as f64).collect();
        let mean = l.iter().sum::<f64>() / l.len() as f64;
        (l.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / l.len() as f64).sqrt() as f32
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{forward_kinematics, target_offsets};

    #[test]
    fn a_rigid_motion_fits_onto_itself_and_lengths_are_medians() {
        let poses: Vec<Pose> = (0..20)
            .map(|k| {
                let mut local = [Quat::IDENTITY; NUM_JOINTS];
                local[0] = Quat::yaw(0.05 * k as f32);
                local[4] = Quat::from_axis_angle([1.0, 0.0, 0.0], -0.03 * k as f32);
                local[18] = Quat::from_axis_angle([1.0, 0.0, 0.0], 0.04 * k as f32);
                forward_kinematics(&local, [0.0, 0.9, 0.01 * k as f32], &target_offsets())
            })
            .collect();
        let m = JointMotion::new(20.0, poses);
        let fit = fit_rigid(&m);
        assert!(fit.residual.overall().1 < 1e-5, "{:?}", fit.residual);
        for j in 1..NUM_JOINTS {
            assert!((fit.bone_lengths[j] - crate::skeleton::TARGET_LENGTHS[j]).abs() < 1e-5);
        }
        // A stretched frame does not move the median; the fit keeps the rig's length there.
        let mut m2 = m.clone();
        m2.poses[3][20] = crate::quat::add(m2.poses[3][20], [0.0, -0.1, 0.0]);
        let fit2 = fit_rigid(&m2);
        assert!((fit2.bone_lengths[20] - crate::skeleton::TARGET_LENGTHS[20]).abs() < 1e-5);
        let l = norm(sub(fit2.motion.poses[3][20], fit2.motion.poses[3][18]));
        assert!((l - crate::skeleton::TARGET_LENGTHS[20]).abs() < 1e-5);
        assert!(bone_length_spread(&fit2.motion).iter().all(|s| *s < 1e-5));
        assert!(fit_rigid(&JointMotion::new(20.0, vec![])).motion.is_empty());
    }
}
