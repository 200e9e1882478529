//! The 22-joint HumanML3D skeleton (the first 22 SMPL joints): names, parents, kinematic
//! chains, IK rest directions (`raw`), target bone lengths, named index sets, and forward
//! kinematics from local rotations.

use crate::quat::{add, scale, Quat, Vec3};

pub const NUM_JOINTS: usize = 22;

/// A pose: the 22 global joint positions of one frame, metres, Y up.
pub type Pose = [Vec3; NUM_JOINTS];

pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
];

/// Parent of each joint; the pelvis has none (`usize::MAX`).
pub const PARENTS: [usize; NUM_JOINTS] =
    [usize::MAX, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19];

/// `t2m_kinematic_chain`: right leg, left leg, spine, right arm, left arm.
pub const KINEMATIC_CHAIN: [&[usize]; 5] =
    [&[0, 2, 5, 8, 11], &[0, 1, 4, 7, 10], &[0, 3, 6, 9, 12, 15], &[9, 14, 17, 19, 21], &[9, 13, 16, 18, 20]];

/// `t2m_raw_offsets`: unit rest direction of each bone (zero pose of the rotation features).
pub const RAW_OFFSETS: [Vec3; NUM_JOINTS] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, 1.0],
    [0.0, 1.0, 0.0],
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
];

/// Target bone lengths in metres (HumanML3D `t2m_tgt_skel_id` offsets, measured on
/// `new_joints/012314.npy`: mean over its 170 frames, whose spread is 2e-6 m, so about 1e-7 m
/// accurate; DESIGN's table rounds them to 0.1 mm). Index 0 (the root) has no bone.
pub const TARGET_LENGTHS: [f32; NUM_JOINTS] = [
    0.0, 0.10307397, 0.10988336, 0.13156822, 0.3936232, 0.39018822, 0.14319022, 0.432433, 0.4256434, 0.05736474,
    0.14338179, 0.14941905, 0.21936005, 0.13748679, 0.1433828, 0.10303921, 0.13161395, 0.12298439, 0.2568399,
    0.26309186, 0.26601183, 0.2698763,
];

/// `face_joint_indx` = (r_hip, l_hip, sdr_r, sdr_l).
pub const FACE_JOINTS: [usize; 4] = [2, 1, 17, 16];
/// Left foot joints (ankle, toe) and right foot joints, for contacts.
pub const FEET_LEFT: [usize; 2] = [7, 10];
pub const FEET_RIGHT: [usize; 2] = [8, 11];
/// Joints whose bone lengths define the leg length used to scale a source skeleton.
pub const LEG_BONES: [usize; 2] = [5, 8];

/// Left/right joint pairs swapped by mirroring (HumanML3D `raw_pose_processing`).
pub const MIRROR_RIGHT: [usize; 8] = [2, 5, 8, 11, 14, 17, 19, 21];
pub const MIRROR_LEFT: [usize; 8] = [1, 4, 7, 10, 13, 16, 18, 20];

/// Joints a trajectory condition commonly controls (OmniControl protocol): pelvis, feet, head, wrists.
pub const CONTROL_JOINTS: [usize; 6] = [0, 10, 11, 15, 20, 21];

/// The permutation that swaps every left joint with its right twin.
pub fn mirror_permutation() -> [usize; NUM_JOINTS] {
    let mut p: [usize; NUM_JOINTS] = std::array::from_fn(|i| i);
    for (l, r) in MIRROR_LEFT.iter().zip(MIRROR_RIGHT.iter()) {
        p[*l] = *r;
        p[*r] = *l;
    }
    p
}

/// Bone offsets (parent to child, in the parent's rest frame) of a skeleton with the given lengths.
pub fn offsets_from_lengths(lengths: &[f32; NUM_JOINTS]) -> [Vec3; NUM_JOINTS] {
    std::array::from_fn(|j| scale(RAW_OFFSETS[j], lengths[j]))
}

/// The reference skeleton's bone offsets.
pub fn target_offsets() -> [Vec3; NUM_JOINTS] {
    offsets_from_lengths(&TARGET_LENGTHS)
}

/// Forward kinematics with HumanML3D's convention (`Skeleton.forward_kinematics_np`):
/// `local[j]` is stored at the child index; along each chain `R ← R ⊗ local[j]` and
/// `P_j = P_parent + R ⊗ offset_j`. `local[0]` is the root rotation.
pub fn forward_kinematics(local: &[Quat; NUM_JOINTS], root: Vec3, offsets: &[Vec3; NUM_JOINTS]) -> Pose {
    let mut pose = [[0.0f32; 3]; NUM_JOINTS];
    pose[0] = root;
    for chain in KINEMATIC_CHAIN.iter() {
        let mut r = local[0];
        for k in 1..chain.len() {
            let j = chain[k];
            r = r.mul(local[j]);
            pose[j] = add(pose[chain[k - 1]], r.rotate(offsets[j]));
        }
    }
    pose
}

/// The largest distance between the same joint on the same frame of two motions (metres): how far
/// apart two runs of one generation or a file and its re-import are. Motions of different lengths
/// are infinitely far apart.
pub fn max_joint_distance(a: &[Pose], b: &[Pose]) -> f32 {
    if a.len() != b.len() {
        return f32::INFINITY;
    }
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| p.iter().zip(q).map(|(u, v)| crate::quat::norm(crate::quat::sub(*u, *v))))
        .fold(0.0, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chains_agree_with_parents() {
        for chain in KINEMATIC_CHAIN {
            for w in chain.windows(2) {
                assert_eq!(PARENTS[w[1]], w[0]);
            }
        }
        let p = mirror_permutation();
        assert!((0..NUM_JOINTS).all(|j| p[p[j]] == j));
        assert_eq!(p[20], 21);
    }

    #[test]
    fn zero_pose_has_target_lengths() {
        let pose = forward_kinematics(&[Quat::IDENTITY; NUM_JOINTS], [0.0, 1.0, 0.0], &target_offsets());
        for j in 1..NUM_JOINTS {
            let d = crate::quat::norm(crate::quat::sub(pose[j], pose[PARENTS[j]]));
            assert!((d - TARGET_LENGTHS[j]).abs() < 1e-6);
        }
        // Legs straight down in the zero pose.
        assert!(pose[7][1] < pose[4][1] && pose[4][1] < pose[1][1]);
    }
}
