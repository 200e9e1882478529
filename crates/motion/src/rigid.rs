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
//!
//! [`fit_rigid_meeting`] fits a generated motion whose joints were put on hinted targets (hint
//! projection): the fit would pull a hinted wrist, foot or head off its target where the rigid
//! limb is shorter or longer than the generated one, so each hinted joint is brought back onto
//! its target inside the rigid skeleton (FABRIK on the chain from the nearest fixed branch, the
//! rest of the body as fitted) and the rotations are solved again. The fitted motion then meets
//! the hint wherever the rigid limb reaches, and the files written from it are the same motion.

use serde::Serialize;

use crate::constraints::JointTarget;
use crate::io::bvh_export::{solve_motion, solve_motion_on};
use crate::quat::{add, norm, scale, sub, Quat, Vec3};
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
    rigid_fit_of(m, solve_motion(&m.poses))
}

/// [`fit_rigid`] onto the skeleton of another motion (`skeleton`: its bone lengths and branch
/// geometry), e.g. the source of an edit or the poses of pinned keyframes, so that the result
/// keeps that figure's proportions and can meet its poses exactly. An empty `skeleton` is
/// [`fit_rigid`].
pub fn fit_rigid_on(m: &JointMotion, skeleton: &[Pose]) -> RigidFit {
    rigid_fit_of(m, solve_motion_on(&m.poses, skeleton))
}

fn rigid_fit_of(m: &JointMotion, solved: crate::io::bvh_export::Solved) -> RigidFit {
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

/// [`fit_rigid_on`] of `m` (onto `skeleton`'s rig; empty: `m`'s own), then every target joint brought back onto its target inside the rigid
/// skeleton (see the module documentation) and the rotations solved again from those poses; the
/// residual is against `m`. Pelvis targets need nothing: the fit keeps the root's positions. A
/// target outside the motion or not finite is skipped (the caller validated them already); one
/// the rigid limb cannot reach is approached as far as the limb stretches.
pub fn fit_rigid_meeting(m: &JointMotion, targets: &[JointTarget], skeleton: &[Pose]) -> RigidFit {
    let fit = fit_rigid_on(m, skeleton);
    let mut poses = fit.motion.poses.clone();
    let mut moved = false;
    // Per frame, parents before children (joint indices put every parent first), so that a
    // target below another one (a toe below an ankle) turns only the bones below it.
    let mut order: Vec<&JointTarget> = targets
        .iter()
        .filter(|t| {
            t.joint > 0 && t.joint < NUM_JOINTS && t.frame < poses.len() && t.position.iter().all(|v| v.is_finite())
        })
        .collect();
    order.sort_by_key(|t| (t.frame, t.joint));
    let mut pinned = [false; NUM_JOINTS];
    let mut frame = usize::MAX;
    for t in order {
        if t.frame != frame {
            frame = t.frame;
            pinned = [false; NUM_JOINTS];
        }
        let pose = &mut poses[t.frame];
        let goal = if t.height { t.position } else { [t.position[0], pose[t.joint][1], t.position[2]] };
        moved |= reach(pose, t.joint, goal, !t.height, &pinned);
        pinned[t.joint] = true;
    }
    if !moved {
        return fit;
    }
    let mut refit = fit_rigid(&JointMotion::new(m.fps, poses));
    refit.residual = FitResidual::between(&refit.motion.poses, &m.poses);
    refit
}

/// The largest distance of a target joint from its target (height ignored where the target
/// has none), metres; 0 without targets.
pub fn target_miss(poses: &[Pose], targets: &[JointTarget]) -> f32 {
    targets
        .iter()
        .filter(|t| t.frame < poses.len() && t.joint < NUM_JOINTS)
        .map(|t| {
            let q = poses[t.frame][t.joint];
            let d = sub(q, t.position);
            if t.height {
                norm(d)
            } else {
                d[0].hypot(d[2])
            }
        })
        .fold(0.0, f32::max)
}

/// Joints with more than one child (the pelvis and the upper spine): an IK chain stops below
/// them, so their children keep the branch geometry the rig was solved with.
fn is_branch(j: usize) -> bool {
    (1..NUM_JOINTS).filter(|&c| PARENTS[c] == j).count() > 1
}

/// FABRIK iterations and the distance (m) at which a reachable target counts as met.
const FABRIK_ITERATIONS: usize = 500;
const FABRIK_TOLERANCE: f32 = 1e-5;

/// Moves `joint` of `pose` to `goal` by turning the bones of its chain: the joints from `joint`
/// up to the first one whose parent is a branch (which stays fixed; for the head and the neck,
/// up to the spine's first joint above the pelvis), or up to a `pinned` ancestor (met already on
/// this frame, which stays fixed). Bone lengths are kept; joints beside the chain turn with it,
/// joints below the target joint move with it. With `free_height` (a floor point) a goal out of
/// reach at its height is moved up or down to the nearest height the chain reaches above that
/// floor point. Returns whether anything moved.
fn reach(pose: &mut Pose, joint: usize, mut goal: Vec3, free_height: bool, pinned: &[bool; NUM_JOINTS]) -> bool {
    // chain[0] is the fixed root, chain[k] the target joint.
    let mut chain = vec![joint];
    // The head and the neck bend the spine from above the pelvis (the chest and what hangs
    // from it turn with the spine); every other chain stops below a branch.
    let through_chest = matches!(joint, 12 | 15);
    loop {
        let j = *chain.last().expect("non-empty");
        let p = PARENTS[j];
        if j == 0 || p == 0 || is_branch(p) && !through_chest {
            break;
        }
        chain.push(p);
        if pinned[p] {
            break;
        }
    }
    chain.reverse();
    if chain.len() < 2 || chain[0] == 0 {
        return false;
    }
    let before = *pose;
    let lengths: Vec<f32> = chain.windows(2).map(|w| norm(sub(pose[w[1]], pose[w[0]]))).collect();
    let mut p: Vec<Vec3> = chain.iter().map(|&j| pose[j]).collect();
    let root = p[0];
    let k = p.len() - 1;
    let total: f32 = lengths.iter().sum();
    if free_height && norm(sub(goal, root)) > total {
        let h = (goal[0] - root[0]).hypot(goal[2] - root[2]);
        let l = total * 0.9999;
        if h < l {
            goal[1] = root[1] + (goal[1] - root[1]).signum() * (l * l - h * h).sqrt();
        }
    }
    let place = |from: Vec3, toward: Vec3, len: f32| -> Vec3 {
        let d = sub(toward, from);
        let n = norm(d);
        if n < 1e-9 {
            from
        } else {
            add(from, scale(d, len / n))
        }
    };
    if norm(sub(goal, root)) >= total {
        // Out of reach: the chain straightens toward the goal.
        for i in 1..=k {
            p[i] = place(p[i - 1], goal, lengths[i - 1]);
        }
    } else {
        for _ in 0..FABRIK_ITERATIONS {
            if norm(sub(p[k], goal)) < FABRIK_TOLERANCE {
                break;
            }
            p[k] = goal;
            for i in (0..k).rev() {
                p[i] = place(p[i + 1], p[i], lengths[i]);
            }
            p[0] = root;
            for i in 1..=k {
                p[i] = place(p[i - 1], p[i], lengths[i - 1]);
            }
        }
    }
    for (i, &j) in chain.iter().enumerate() {
        pose[j] = p[i];
    }
    // Joints beside the chain (hanging from a chain joint) turn with the chain bone that leaves
    // that joint, so a branch keeps its shape (the chest's collars turn with the spine); joints
    // below the target joint move with it. Joint indices put every parent before its children.
    let index = |j: usize| chain.iter().position(|&c| c == j);
    let mut turn: [Option<Quat>; NUM_JOINTS] = [None; NUM_JOINTS];
    for j in 1..NUM_JOINTS {
        let par = PARENTS[j];
        if index(j).is_some() {
            continue;
        }
        let r = match index(par) {
            Some(0) => None, // beside the fixed root: stays
            Some(i) if i + 1 < chain.len() => {
                let next = chain[i + 1];
                Some(Quat::between(sub(before[next], before[par]), sub(pose[next], pose[par])))
            }
            Some(_) => Some(Quat::IDENTITY), // below the target joint
            None => turn[par],
        };
        if let Some(r) = r {
            pose[j] = add(pose[par], r.rotate(sub(before[j], before[par])));
            turn[j] = Some(r);
        }
    }
    pose.iter().zip(&before).any(|(a, b)| a != b)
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

    /// A walk-like rigid motion whose right wrist (21) and left foot (10) were stretched to
    /// targets, as hint projection leaves a generated motion.
    fn stretched() -> (JointMotion, Vec<JointTarget>) {
        let mut poses: Vec<Pose> = (0..30)
            .map(|k| {
                let mut local = [Quat::IDENTITY; NUM_JOINTS];
                local[0] = Quat::yaw(0.03 * k as f32);
                local[17] = Quat::from_axis_angle([0.0, 0.0, 1.0], -1.0);
                local[19] = Quat::from_axis_angle([1.0, 0.0, 0.0], 0.05 * k as f32);
                local[1] = Quat::from_axis_angle([1.0, 0.0, 0.0], 0.02 * k as f32);
                forward_kinematics(&local, [0.0, 0.9, 0.02 * k as f32], &target_offsets())
            })
            .collect();
        let mut targets = Vec::new();
        for f in (0..30).step_by(5) {
            // 4 cm further out along the forearm, 3 cm off to the side: reachable by bending less.
            let w = crate::quat::add(poses[f][21], [0.03, -0.02, 0.01]);
            poses[f][21] = w;
            targets.push(JointTarget::at(f, 21, w));
            let t = crate::quat::add(poses[f][10], [0.0, 0.02, 0.03]);
            poses[f][10] = t;
            targets.push(JointTarget::at(f, 10, t));
        }
        (JointMotion::new(20.0, poses), targets)
    }

    #[test]
    fn hinted_joints_are_met_again_inside_the_rigid_skeleton() {
        let (m, targets) = stretched();
        let plain = fit_rigid(&m);
        assert!(target_miss(&plain.motion.poses, &targets) > 0.01, "the plain fit pulls them off");
        let fit = fit_rigid_meeting(&m, &targets, &[]);
        assert!(target_miss(&fit.motion.poses, &targets) < 1e-3, "{}", target_miss(&fit.motion.poses, &targets));
        // Still one rigid skeleton, the same one, and the solved rotations reproduce the poses.
        assert!(bone_length_spread(&fit.motion).iter().all(|s| *s < 1e-4), "{:?}", bone_length_spread(&fit.motion));
        for j in 1..NUM_JOINTS {
            assert!((fit.bone_lengths[j] - plain.bone_lengths[j]).abs() < 1e-4, "bone {j}");
        }
        let again = fit_rigid(&fit.motion);
        assert!(again.residual.overall().1 < 1e-4, "a file of it is it: {:?}", again.residual.overall());
        // Only the hinted chains moved: the head and the other arm are as fitted.
        for (a, b) in fit.motion.poses.iter().zip(&plain.motion.poses) {
            for j in [15, 20, 18, 16, 2, 5, 8, 11] {
                assert!(norm(sub(a[j], b[j])) < 1e-4, "joint {j} moved");
            }
        }
    }

    #[test]
    fn a_motion_fitted_on_another_figure_takes_its_bone_lengths() {
        let (m, _) = stretched();
        // A figure 10 % taller.
        let tall: Vec<Pose> = fit_rigid(&m).motion.poses.iter().map(|p| p.map(|v| scale(v, 1.1))).collect();
        let fit = fit_rigid_on(&m, &tall);
        let own = fit_rigid(&m);
        for j in 1..NUM_JOINTS {
            assert!((fit.bone_lengths[j] - 1.1 * own.bone_lengths[j]).abs() < 1e-4, "bone {j}");
        }
        assert!(bone_length_spread(&fit.motion).iter().all(|s| *s < 1e-4));
        // The file of it is it (its own median rig is the figure's).
        assert!(fit_rigid(&fit.motion).residual.overall().1 < 1e-4);
    }

    #[test]
    fn a_toe_below_a_hinted_ankle_turns_only_the_foot() {
        let (m, _) = stretched();
        let plain = fit_rigid(&m);
        let p = &plain.motion.poses[7];
        let ankle = crate::quat::add(p[7], [0.02, 0.01, 0.03]);
        let toe = crate::quat::add(p[10], [0.04, 0.0, 0.05]);
        let targets = [JointTarget::at(7, 10, toe), JointTarget::at(7, 7, ankle)];
        let fit = fit_rigid_meeting(&m, &targets, &[]);
        let q = &fit.motion.poses[7];
        assert!(norm(sub(q[7], ankle)) < 1e-3, "ankle {}", norm(sub(q[7], ankle)));
        // The toe is met as far as the foot bone reaches from the met ankle.
        let foot = fit.bone_lengths[10];
        let expect = (norm(sub(toe, ankle)) - foot).abs();
        assert!((norm(sub(q[10], toe)) - expect).abs() < 2e-3, "toe {} vs {expect}", norm(sub(q[10], toe)));
        assert!(bone_length_spread(&fit.motion).iter().all(|s| *s < 1e-4));
    }

    #[test]
    fn a_head_target_bends_the_spine_and_the_chest_turns_with_it() {
        let (m, _) = stretched();
        let plain = fit_rigid(&m);
        let p = plain.motion.poses[4];
        let goal = crate::quat::add(p[15], [0.0, -0.05, 0.15]); // a nod and a lean forward
        let fit = fit_rigid_meeting(&m, &[JointTarget::at(4, 15, goal)], &[]);
        let q = fit.motion.poses[4];
        assert!(norm(sub(q[15], goal)) < 1e-3, "head {}", norm(sub(q[15], goal)));
        assert!(norm(sub(q[9], p[9])) > 0.01, "the spine bends");
        // The chest triangle keeps its shape: the collars' distances to the neck are the same.
        for c in [13, 14] {
            assert!((norm(sub(q[c], q[12])) - norm(sub(p[c], p[12]))).abs() < 1e-4, "collar {c}");
        }
        assert!(norm(sub(q[1], p[1])) < 1e-6 && norm(sub(q[3], p[3])) < 1e-6, "the pelvis and spine1 stay");
        assert!(bone_length_spread(&fit.motion).iter().all(|s| *s < 1e-4));
        assert!(fit_rigid(&fit.motion).residual.overall().1 < 1e-4, "a file of it is it");
    }

    #[test]
    fn an_unreachable_target_is_approached_as_far_as_the_limb_stretches() {
        let (m, _) = stretched();
        let plain = fit_rigid(&m);
        // The chain of a wrist starts at its collar (the chest, a branch, holds the collars).
        let collar = plain.motion.poses[0][14];
        let far = crate::quat::add(collar, [-2.0, 0.0, 0.0]);
        let fit = fit_rigid_meeting(&m, &[JointTarget::at(0, 21, far)], &[]);
        let arm = fit.bone_lengths[17] + fit.bone_lengths[19] + fit.bone_lengths[21];
        let d = norm(sub(fit.motion.poses[0][21], collar));
        assert!((d - arm).abs() < 1e-3, "straight arm: {d} against {arm}");
        assert!(norm(sub(fit.motion.poses[0][14], collar)) < 1e-4, "the collar stays");
        assert!(bone_length_spread(&fit.motion).iter().all(|s| *s < 1e-4));
        // Floor targets (no height) leave the height to the fit.
        let floor = JointTarget { height: false, ..JointTarget::at(0, 10, [0.1, 5.0, 0.1]) };
        let f = fit_rigid_meeting(&m, &[floor], &[]);
        assert!((f.motion.poses[0][10][1] - plain.motion.poses[0][10][1]).abs() < 0.05);
    }
}
