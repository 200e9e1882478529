//! HumanML3D's 263-dim motion feature: extraction from global joint positions (`process_file`),
//! recovery of joint positions from features (`recover_from_ric`), the facing filter, and
//! normalisation statistics (per-dimension mean, group-averaged std) plus joint-space statistics.
//!
//! Mode [`ExtractMode::Hml3d`] reproduces HumanML3D operation by operation, quirks included
//! (the swapped hip sign of the per-frame facing, `r_0` forced to identity, root velocity in
//! `r_{t+1}`, half-angle yaw velocity). The arithmetic follows the original's precision split:
//! the quaternion steps run in `f32` (the original routes them through `torch.float32`, in the same
//! operation order), the numpy steps in `f64` (facing direction, Gaussian filter, forward
//! kinematics sums, floor and origin). Feature layout, per row `t` (one row per frame transition):
//!
//! | columns | content |
//! |---|---|
//! | 0 | root yaw velocity ω (half angle, rad/frame) |
//! | 1..3 | root linear velocity (x, z) in the facing frame of `t+1` |
//! | 3 | root height |
//! | 4..67 | ric: joints 1..21 relative to the root's ground projection, facing +Z |
//! | 67..193 | rot: local rotations of joints 1..21 as 6D |
//! | 193..259 | local velocity of all 22 joints in the facing frame of `t` |
//! | 259..263 | foot contacts: left ankle, left foot, right ankle, right foot |

use std::ops::Range;
use std::path::Path;

use crate::io::npy::read_npy_file;
use crate::quat::{cross, dot, sub, Quat, Vec3};
use crate::skeleton::{
    Pose, FACE_JOINTS, FEET_LEFT, FEET_RIGHT, KINEMATIC_CHAIN, LEG_BONES, NUM_JOINTS, PARENTS, RAW_OFFSETS,
    TARGET_LENGTHS,
};
use crate::{MotionError, Result};

pub const FEATURE_DIM: usize = 263;
/// One feature row (`263` values).
pub type FeatureRow = [f32; FEATURE_DIM];

pub const ROOT_ROT_VEL: Range<usize> = 0..1;
pub const ROOT_LIN_VEL: Range<usize> = 1..3;
pub const ROOT_Y: Range<usize> = 3..4;
pub const RIC: Range<usize> = 4..67;
pub const ROT: Range<usize> = 67..193;
pub const LOCAL_VEL: Range<usize> = 193..259;
pub const CONTACTS: Range<usize> = 259..263;

/// The seven feature groups in column order (also the groups std is averaged over).
pub const GROUPS: [(&str, Range<usize>); 7] = [
    ("root_rot_vel", ROOT_ROT_VEL),
    ("root_lin_vel", ROOT_LIN_VEL),
    ("root_y", ROOT_Y),
    ("ric", RIC),
    ("rot", ROT),
    ("local_vel", LOCAL_VEL),
    ("contacts", CONTACTS),
];

/// Squared per-frame displacement below which a foot joint is in contact (`feet_thre`).
pub const FOOT_CONTACT_THRESHOLD: f64 = 0.002;
/// Gaussian smoothing of the per-frame facing direction, in frames (`smooth_forward`).
pub const FACING_SIGMA: f64 = 20.0;
/// scipy's default kernel truncation, in standard deviations.
pub const FILTER_TRUNCATE: f64 = 4.0;

/// Which variant of the extraction to run. Data prepared in different modes must never be mixed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ExtractMode {
    /// HumanML3D exactly, quirks included (the default, decision D7).
    #[default]
    Hml3d,
    /// Consistent hip sign in the per-frame facing and no forced identity at frame 0.
    /// Note that [`recover_joints`] then returns the motion rotated by the frame-0 facing.
    Fixed,
}

const FORMAT: &str = "features";

type DVec = [f64; 3];
type DPose = [DVec; NUM_JOINTS];

/// Finite and strictly positive (false for NaN).
fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn to_f64(v: Vec3) -> DVec {
    [v[0] as f64, v[1] as f64, v[2] as f64]
}
fn to_f32(v: DVec) -> Vec3 {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

/// `qmul` in torch's operation order (`terms = r ⊗ᵀ q`, then the same sums): `q ⊗ r`.
fn qmul(q: Quat, r: Quat) -> Quat {
    let (q0, q1, q2, q3) = (q.w, q.x, q.y, q.z);
    let (r0, r1, r2, r3) = (r.w, r.x, r.y, r.z);
    Quat {
        w: r0 * q0 - r1 * q1 - r2 * q2 - r3 * q3,
        x: r0 * q1 + r1 * q0 - r2 * q3 + r3 * q2,
        y: r0 * q2 + r1 * q3 + r2 * q0 - r3 * q1,
        z: r0 * q3 - r1 * q2 + r2 * q1 + r3 * q0,
    }
}

/// `quaternion_to_cont6d`: first two columns of the rotation matrix, normalising by `|q|²`.
fn cont6d(q: Quat) -> [f32; 6] {
    let (r, i, j, k) = (q.w, q.x, q.y, q.z);
    let two_s = 2.0 / (r * r + i * i + j * j + k * k);
    [
        1.0 - two_s * (j * j + k * k),
        two_s * (i * j + k * r),
        two_s * (i * k - j * r),
        two_s * (i * j - k * r),
        1.0 - two_s * (i * i + k * k),
        two_s * (j * k + i * r),
    ]
}

/// `v / |v|` computed as numpy does (divide, not multiply by the reciprocal); `None` for a zero
/// or non-finite length.
fn unit_f32(v: Vec3) -> Option<Vec3> {
    let n = dot(v, v).sqrt();
    (n > 0.0 && n.is_finite()).then(|| [v[0] / n, v[1] / n, v[2] / n])
}

/// `v / |v|` in f64 (the `forward` normalisations of the original).
fn unit_f64(v: DVec) -> Option<DVec> {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (n > 0.0 && n.is_finite()).then(|| [v[0] / n, v[1] / n, v[2] / n])
}

/// numpy's pairwise summation (`np.sum` of a contiguous f64 array), so the kernel weights
/// normalise to the same bits as scipy's.
fn pairwise_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut s = 0.0;
        for &x in a {
            s += x;
        }
        s
    } else if n <= 128 {
        let mut r = [a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]];
        let mut i = 8;
        while i < n - n % 8 {
            for k in 0..8 {
                r[k] += a[i + k];
            }
            i += 8;
        }
        let mut s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &a[i..] {
            s += x;
        }
        s
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum(&a[..n2]) + pairwise_sum(&a[n2..])
    }
}

/// `scipy.ndimage.gaussian_filter1d(x, sigma, mode='nearest', truncate=truncate)` on one signal,
/// with scipy's kernel (`exp(-0.5/σ²·x²)` over `±int(truncate·σ + 0.5)`, normalised by its sum) and
/// its symmetric-kernel summation order, so results agree to the last bit with the same `exp`.
pub fn gaussian_filter1d_nearest(input: &[f64], sigma: f64, truncate: f64) -> Vec<f64> {
    let n = input.len();
    if n == 0 || !positive(sigma) {
        return input.to_vec();
    }
    // Bounded: a radius beyond the signal length clamps to edge values anyway, so the kernel is
    // never longer than needed (weights further out only see the edge value).
    let radius = (truncate * sigma + 0.5) as usize;
    let k = -0.5 / (sigma * sigma);
    let phi: Vec<f64> = (-(radius as i64)..=radius as i64).map(|x| (k * (x * x) as f64).exp()).collect();
    let total = pairwise_sum(&phi);
    let w: Vec<f64> = phi.iter().map(|p| p / total).collect();
    let at = |i: i64| input[i.clamp(0, n as i64 - 1) as usize];
    (0..n as i64)
        .map(|i| {
            let mut acc = at(i) * w[radius];
            for j in (1..=radius as i64).rev() {
                acc += (at(i - j) + at(i + j)) * w[radius - j as usize];
            }
            acc
        })
        .collect()
}

/// Across vector of the facing direction: hip term + shoulder term. `quirk` reproduces
/// `inverse_kinematics_np`, which unpacks `[2, 1, 17, 16]` as (l_hip, r_hip, ...) and so uses
/// `P1 − P2` for the hips.
fn across_f32(p: &Pose, quirk: bool) -> Vec3 {
    let [r_hip, l_hip, sdr_r, sdr_l] = FACE_JOINTS;
    let hips = if quirk { sub(p[l_hip], p[r_hip]) } else { sub(p[r_hip], p[l_hip]) };
    let a = sub(p[sdr_r], p[sdr_l]);
    [hips[0] + a[0], hips[1] + a[1], hips[2] + a[2]]
}

fn degenerate(frame: usize, what: &str) -> MotionError {
    MotionError::invalid(FORMAT, format!("frame {frame}: {what}"))
}

/// Root rotations `r_t` (world → facing frame, pure yaw) of `inverse_kinematics_np`.
fn facing_rotations(joints: &[Pose], mode: ExtractMode, smooth: bool) -> Result<Vec<Quat>> {
    let mut fx = Vec::with_capacity(joints.len());
    let mut fz = Vec::with_capacity(joints.len());
    for (t, p) in joints.iter().enumerate() {
        let a = unit_f32(across_f32(p, mode == ExtractMode::Hml3d))
            .ok_or_else(|| degenerate(t, "hips and shoulders give no across direction"))?;
        // forward = ŷ × across, computed by numpy in f64: (a_z, 0, −a_x).
        fx.push(a[2] as f64);
        fz.push(-(a[0] as f64));
    }
    if smooth {
        fx = gaussian_filter1d_nearest(&fx, FACING_SIGMA, FILTER_TRUNCATE);
        fz = gaussian_filter1d_nearest(&fz, FACING_SIGMA, FILTER_TRUNCATE);
    }
    let mut out = Vec::with_capacity(joints.len());
    for t in 0..joints.len() {
        let f = unit_f64([fx[t], 0.0, fz[t]]).ok_or_else(|| degenerate(t, "the facing direction is undefined"))?;
        out.push(Quat::between(to_f32(f), [0.0, 0.0, 1.0]));
    }
    if mode == ExtractMode::Hml3d {
        if let Some(r0) = out.first_mut() {
            *r0 = Quat::IDENTITY;
        }
    }
    Ok(out)
}

/// `inverse_kinematics_np`: per frame, index 0 holds `r_t`, index `c` the local rotation of
/// the bone ending at joint `c` (`R⁻¹ ⊗ qbetween(raw_c, bone)` along each chain, `R` from `r_t`).
fn inverse_kinematics(joints: &[Pose], mode: ExtractMode, smooth: bool) -> Result<Vec<[Quat; NUM_JOINTS]>> {
    let roots = facing_rotations(joints, mode, smooth)?;
    let mut out = Vec::with_capacity(joints.len());
    for (t, (p, &root)) in joints.iter().zip(&roots).enumerate() {
        let mut q = [Quat::IDENTITY; NUM_JOINTS];
        q[0] = root;
        for chain in KINEMATIC_CHAIN {
            let mut r = root;
            for w in chain.windows(2) {
                let (a, c) = (w[0], w[1]);
                let b = unit_f32(sub(p[c], p[a]))
                    .ok_or_else(|| degenerate(t, &format!("joints {a} and {c} coincide (zero-length bone)")))?;
                let local = qmul(r.conj(), Quat::between(RAW_OFFSETS[c], b));
                q[c] = local;
                r = qmul(r, local);
            }
        }
        out.push(q);
    }
    Ok(out)
}

fn check_input(poses: &[Pose]) -> Result<()> {
    if poses.len() < 2 {
        return Err(MotionError::TooShort { frames: poses.len(), min: 2 });
    }
    for (t, p) in poses.iter().enumerate() {
        if let Some(j) = p.iter().position(|v| !v.iter().all(|x| x.is_finite())) {
            return Err(degenerate(t, &format!("joint {j} has a non-finite coordinate")));
        }
    }
    Ok(())
}

/// Step 1 in f64: retarget to the reference bone lengths (IK, then FK with the target offsets).
fn uniform_skeleton_f64(poses: &[Pose], mode: ExtractMode) -> Result<Vec<DPose>> {
    let p0 = &poses[0];
    let bone = |j: usize| {
        let d = sub(p0[j], p0[PARENTS[j]]);
        dot(d, d).sqrt()
    };
    let [l1, l2] = LEG_BONES;
    let src_leg = bone(l1) + bone(l2);
    if !positive(src_leg as f64) {
        return Err(degenerate(0, "the right leg has zero length, cannot scale the skeleton"));
    }
    let tgt_leg = TARGET_LENGTHS[l1] + TARGET_LENGTHS[l2];
    let scale = tgt_leg / src_leg;
    let offsets: [Vec3; NUM_JOINTS] = std::array::from_fn(|j| {
        let r = RAW_OFFSETS[j];
        [r[0] * TARGET_LENGTHS[j], r[1] * TARGET_LENGTHS[j], r[2] * TARGET_LENGTHS[j]]
    });
    let quats = inverse_kinematics(poses, mode, false)?;
    Ok(poses
        .iter()
        .zip(&quats)
        .map(|(p, q)| {
            let mut out = [[0.0f64; 3]; NUM_JOINTS];
            out[0] = to_f64([p[0][0] * scale, p[0][1] * scale, p[0][2] * scale]);
            for chain in KINEMATIC_CHAIN {
                let mut r = q[0];
                for w in chain.windows(2) {
                    let (a, c) = (w[0], w[1]);
                    r = qmul(r, q[c]);
                    let o = to_f64(r.rotate(offsets[c]));
                    out[c] = [o[0] + out[a][0], o[1] + out[a][1], o[2] + out[a][2]];
                }
            }
            out
        })
        .collect())
}

/// Step 1 alone: the motion retargeted to the reference skeleton (bone directions kept, bone
/// lengths set to [`TARGET_LENGTHS`], root track scaled by the leg-length ratio).
pub fn uniform_skeleton(poses: &[Pose]) -> Result<Vec<Pose>> {
    check_input(poses)?;
    Ok(uniform_skeleton_f64(poses, ExtractMode::Hml3d)?.iter().map(|p| p.map(to_f32)).collect())
}

/// Steps 1–4: retarget, floor, origin, face +Z. Returns the canonical global positions `G`.
fn canonicalise(poses: &[Pose], mode: ExtractMode) -> Result<Vec<Pose>> {
    let mut pos = uniform_skeleton_f64(poses, mode)?;
    // 2. Floor.
    let floor = pos.iter().flat_map(|p| p.iter().map(|v| v[1])).fold(f64::INFINITY, f64::min);
    for p in pos.iter_mut() {
        for v in p.iter_mut() {
            v[1] -= floor;
        }
    }
    // 3. Origin (the facing of step 4 is taken from frame 0 before the shift; differences only).
    let init = pos[0];
    let (ox, oz) = (init[0][0], init[0][2]);
    for p in pos.iter_mut() {
        for v in p.iter_mut() {
            v[0] -= ox;
            v[2] -= oz;
        }
    }
    // 4. Face +Z, with the consistent hip sign.
    let [r_hip, l_hip, sdr_r, sdr_l] = FACE_JOINTS;
    let across = [0, 1, 2].map(|i| (init[r_hip][i] - init[l_hip][i]) + (init[sdr_r][i] - init[sdr_l][i]));
    let across = unit_f64(across).ok_or_else(|| degenerate(0, "hips and shoulders give no across direction"))?;
    let forward = unit_f64([across[2], 0.0, -across[0]])
        .ok_or_else(|| degenerate(0, "the across direction is vertical, facing undefined"))?;
    let q0 = Quat::between(to_f32(forward), [0.0, 0.0, 1.0]);
    Ok(pos.iter().map(|p| p.map(|v| q0.rotate(to_f32(v)))).collect())
}

/// Runs steps 1–10 on `T ≥ 2` poses (20 fps, metres, Y up): returns the `T−1` feature rows and the
/// `T` canonicalised global positions `G` (retargeted, on the floor, at the origin, facing +Z).
pub fn process(poses: &[Pose], mode: ExtractMode) -> Result<(Vec<FeatureRow>, Vec<Pose>)> {
    check_input(poses)?;
    let g = canonicalise(poses, mode)?;
    let n = g.len() - 1;
    // 6. IK with the smoothed facing (r_t) and the local rotations.
    let quats = inverse_kinematics(&g, mode, true)?;
    let feet = [FEET_LEFT[0], FEET_LEFT[1], FEET_RIGHT[0], FEET_RIGHT[1]];
    let mut rows = Vec::with_capacity(n);
    for t in 0..n {
        let (cur, next) = (&g[t], &g[t + 1]);
        let (r, r1) = (quats[t][0], quats[t + 1][0]);
        let mut row = [0.0f32; FEATURE_DIM];
        // 7. Root velocities: ω in r_{t+1} ⊗ r_t⁻¹, linear velocity in r_{t+1}.
        row[0] = qmul(r1, r.conj()).y.asin();
        let v = r1.rotate(sub(next[0], cur[0]));
        row[1] = v[0];
        row[2] = v[2];
        // 8. RIC: relative to the root's ground projection, rotated by r_t.
        let local = |j: usize| r.rotate([cur[j][0] - cur[0][0], cur[j][1], cur[j][2] - cur[0][2]]);
        row[3] = local(0)[1];
        for j in 1..NUM_JOINTS {
            row[RIC.start + 3 * (j - 1)..RIC.start + 3 * j].copy_from_slice(&local(j));
        }
        for j in 1..NUM_JOINTS {
            row[ROT.start + 6 * (j - 1)..ROT.start + 6 * j].copy_from_slice(&cont6d(quats[t][j]));
        }
        // 9. Local velocity in r_t.
        for j in 0..NUM_JOINTS {
            let u = r.rotate(sub(next[j], cur[j]));
            row[LOCAL_VEL.start + 3 * j..LOCAL_VEL.start + 3 * j + 3].copy_from_slice(&u);
        }
        // 5. Foot contacts: squared displacement (summed x, y, z in f32) below the threshold.
        for (k, &j) in feet.iter().enumerate() {
            let d = sub(next[j], cur[j]);
            let s = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            row[CONTACTS.start + k] = if (s as f64) < FOOT_CONTACT_THRESHOLD { 1.0 } else { 0.0 };
        }
        if let Some(c) = row.iter().position(|x| !x.is_finite()) {
            return Err(degenerate(t, &format!("feature column {c} is not finite")));
        }
        rows.push(row);
    }
    Ok((rows, g))
}

/// Feature rows of a motion (`T` poses → `T−1` rows); see [`process`].
pub fn extract_features(poses: &[Pose], mode: ExtractMode) -> Result<Vec<FeatureRow>> {
    Ok(process(poses, mode)?.0)
}

/// `recover_from_ric`: global joint positions from (denormalised) feature rows, one pose per row.
/// Yaw and root track are integrated from the velocities (in f64); the 6D channels are unused.
pub fn recover_joints(rows: &[FeatureRow]) -> Vec<Pose> {
    let mut out = Vec::with_capacity(rows.len());
    let (mut theta, mut rx, mut rz) = (0.0f64, 0.0f64, 0.0f64);
    for (t, row) in rows.iter().enumerate() {
        if t > 0 {
            let prev = &rows[t - 1];
            theta += prev[0] as f64;
            // Δ_t = q_t⁻¹ ⊗ (v.x, 0, v.z) with q_t = (cos θ, 0, sin θ, 0).
            let d = yaw_inv_rotate(theta, [prev[1] as f64, 0.0, prev[2] as f64]);
            rx += d[0];
            rz += d[2];
        }
        let pose: Pose = std::array::from_fn(|j| {
            if j == 0 {
                return [rx as f32, row[3], rz as f32];
            }
            let c = RIC.start + 3 * (j - 1);
            let p = yaw_inv_rotate(theta, [row[c] as f64, row[c + 1] as f64, row[c + 2] as f64]);
            [(p[0] + rx) as f32, p[1] as f32, (p[2] + rz) as f32]
        });
        out.push(pose);
    }
    out
}

/// The cumulated heading θ_t of every row (θ_0 = 0, θ_t = θ_{t−1} + ω_{t−1}), as
/// [`recover_joints`] integrates it.
pub(crate) fn headings(rows: &[FeatureRow]) -> Vec<f64> {
    let mut theta = vec![0f64; rows.len()];
    for t in 1..rows.len() {
        theta[t] = theta[t - 1] + rows[t - 1][0] as f64;
    }
    theta
}

/// `qrot(qinv(q), v)` for `q = (cos θ, 0, sin θ, 0)` (θ is the cumulated half angle).
pub(crate) fn yaw_inv_rotate(theta: f64, v: DVec) -> DVec {
    let (w, y) = (theta.cos(), -theta.sin());
    // v + 2·(w·(u × v) + u × (u × v)), u = (0, y, 0).
    let uv = [y * v[2], 0.0, -y * v[0]];
    let uuv = [y * uv[2], 0.0, -y * uv[0]];
    [v[0] + 2.0 * (w * uv[0] + uuv[0]), v[1], v[2] + 2.0 * (w * uv[2] + uuv[2])]
}

/// Normalisation statistics of the 263-d features: `X̃ = (X − mean) / std`.
#[derive(Clone, Debug, PartialEq)]
pub struct Stats {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

/// A group std below this is replaced by 1 (a constant group is only centred).
pub const MIN_STD: f64 = 1e-8;

impl Stats {
    /// HumanML3D's rule (`cal_mean_variance`): per-dimension mean; per-dimension population std,
    /// averaged inside each of the seven [`GROUPS`]. Sums in f64. Errors when there are no rows.
    pub fn from_features(clips: &[&[FeatureRow]]) -> Result<Stats> {
        let count: usize = clips.iter().map(|c| c.len()).sum();
        if count == 0 {
            return Err(MotionError::invalid(FORMAT, "no feature rows to compute statistics from"));
        }
        let mut sum = vec![0.0f64; FEATURE_DIM];
        for row in clips.iter().flat_map(|c| c.iter()) {
            for (s, &x) in sum.iter_mut().zip(row.iter()) {
                *s += x as f64;
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / count as f64).collect();
        let mut sq = vec![0.0f64; FEATURE_DIM];
        for row in clips.iter().flat_map(|c| c.iter()) {
            for ((s, &x), m) in sq.iter_mut().zip(row.iter()).zip(&mean) {
                let d = x as f64 - m;
                *s += d * d;
            }
        }
        let dim_std: Vec<f64> = sq.iter().map(|s| (s / count as f64).sqrt()).collect();
        let mut std = vec![0.0f32; FEATURE_DIM];
        for (_, g) in GROUPS.iter() {
            let avg = dim_std[g.clone()].iter().sum::<f64>() / g.len() as f64;
            let avg = if avg < MIN_STD || !avg.is_finite() { 1.0 } else { avg };
            std[g.clone()].iter_mut().for_each(|s| *s = avg as f32);
        }
        let stats = Stats { mean: mean.iter().map(|&m| m as f32).collect(), std };
        stats.check("computed statistics")?;
        Ok(stats)
    }

    /// Reads HumanML3D-style `Mean.npy` and `Std.npy` (shape `(263,)`, float32).
    pub fn from_npy_files(mean_path: &Path, std_path: &Path) -> Result<Stats> {
        let load = |p: &Path| -> Result<Vec<f32>> {
            let a = read_npy_file(p)?;
            if a.shape != [FEATURE_DIM] {
                return Err(MotionError::invalid(
                    "npy",
                    format!("{}: expected shape ({FEATURE_DIM},), found {:?}", p.display(), a.shape),
                ));
            }
            Ok(a.data)
        };
        let stats = Stats { mean: load(mean_path)?, std: load(std_path)? };
        stats.check(&format!("{} / {}", mean_path.display(), std_path.display()))?;
        Ok(stats)
    }

    /// Writes `Mean.npy` and `Std.npy` in HumanML3D's layout.
    pub fn write_npy_files(&self, mean_path: &Path, std_path: &Path) -> Result<()> {
        crate::io::npy::write_npy_file(mean_path, &[self.mean.len()], &self.mean)?;
        crate::io::npy::write_npy_file(std_path, &[self.std.len()], &self.std)
    }

    fn check(&self, what: &str) -> Result<()> {
        if self.mean.len() != FEATURE_DIM || self.std.len() != FEATURE_DIM {
            return Err(MotionError::invalid(FORMAT, format!("{what}: statistics need {FEATURE_DIM} entries")));
        }
        if let Some(i) = self.mean.iter().position(|m| !m.is_finite()) {
            return Err(MotionError::invalid(FORMAT, format!("{what}: mean[{i}] is not finite")));
        }
        if let Some(i) = self.std.iter().position(|&s| !positive(s as f64)) {
            return Err(MotionError::invalid(FORMAT, format!("{what}: std[{i}] = {} is not positive", self.std[i])));
        }
        Ok(())
    }

    /// `X ← (X − mean) / std`, in place.
    pub fn normalize(&self, rows: &mut [FeatureRow]) {
        for row in rows {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = (*x - m) / s;
            }
        }
    }

    /// `X ← X · std + mean`, in place.
    pub fn denormalize(&self, rows: &mut [FeatureRow]) {
        for row in rows {
            for ((x, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                *x = *x * s + m;
            }
        }
    }
}

/// Joint-space statistics for hints: per joint and axis mean/std of recovered global joints.
#[derive(Clone, Debug, PartialEq)]
pub struct JointStats {
    pub mean: [[f32; 3]; NUM_JOINTS],
    pub std: [[f32; 3]; NUM_JOINTS],
}

impl JointStats {
    /// Mean and population std over every frame of every clip (f64 sums; std below
    /// [`MIN_STD`] becomes 1).
    pub fn from_joints(clips: &[&[Pose]]) -> Result<JointStats> {
        let count: usize = clips.iter().map(|c| c.len()).sum();
        if count == 0 {
            return Err(MotionError::invalid(FORMAT, "no joint frames to compute statistics from"));
        }
        let poses = || clips.iter().flat_map(|c| c.iter());
        let mut sum = [[0.0f64; 3]; NUM_JOINTS];
        for p in poses() {
            for j in 0..NUM_JOINTS {
                for a in 0..3 {
                    sum[j][a] += p[j][a] as f64;
                }
            }
        }
        let mean = sum.map(|s| s.map(|x| x / count as f64));
        let mut sq = [[0.0f64; 3]; NUM_JOINTS];
        for p in poses() {
            for j in 0..NUM_JOINTS {
                for a in 0..3 {
                    let d = p[j][a] as f64 - mean[j][a];
                    sq[j][a] += d * d;
                }
            }
        }
        let std = sq.map(|s| {
            s.map(|x| {
                let s = (x / count as f64).sqrt();
                if s < MIN_STD || !s.is_finite() {
                    1.0
                } else {
                    s as f32
                }
            })
        });
        if mean.iter().flatten().any(|m| !m.is_finite()) {
            return Err(MotionError::invalid(FORMAT, "joint mean is not finite (non-finite input)"));
        }
        Ok(JointStats { mean: mean.map(|m| m.map(|x| x as f32)), std })
    }

    /// Reads `mean_motion.npy`/`std_motion.npy`-style files of shape `(22, 3)`.
    pub fn from_npy_files(mean_path: &Path, std_path: &Path) -> Result<JointStats> {
        let load = |p: &Path| -> Result<[[f32; 3]; NUM_JOINTS]> {
            let a = read_npy_file(p)?;
            if a.shape != [NUM_JOINTS, 3] || a.data.iter().any(|x| !x.is_finite()) {
                return Err(MotionError::invalid(
                    "npy",
                    format!("{}: expected finite values of shape ({NUM_JOINTS}, 3), found {:?}", p.display(), a.shape),
                ));
            }
            Ok(std::array::from_fn(|j| [a.data[3 * j], a.data[3 * j + 1], a.data[3 * j + 2]]))
        };
        let s = JointStats { mean: load(mean_path)?, std: load(std_path)? };
        if s.std.iter().flatten().any(|&x| !positive(x as f64)) {
            return Err(MotionError::invalid("npy", format!("{}: std must be positive", std_path.display())));
        }
        Ok(s)
    }

    pub fn write_npy_files(&self, mean_path: &Path, std_path: &Path) -> Result<()> {
        let flat = |a: &[[f32; 3]; NUM_JOINTS]| a.iter().flatten().copied().collect::<Vec<f32>>();
        crate::io::npy::write_npy_file(mean_path, &[NUM_JOINTS, 3], &flat(&self.mean))?;
        crate::io::npy::write_npy_file(std_path, &[NUM_JOINTS, 3], &flat(&self.std))
    }

    /// `P ← (P − mean) / std` per joint and axis, in place.
    pub fn normalize(&self, poses: &mut [Pose]) {
        for p in poses {
            for ((v, m), s) in p.iter_mut().zip(&self.mean).zip(&self.std) {
                for a in 0..3 {
                    v[a] = (v[a] - m[a]) / s[a];
                }
            }
        }
    }

    /// `P ← P · std + mean` per joint and axis, in place.
    pub fn denormalize(&self, poses: &mut [Pose]) {
        for p in poses {
            for ((v, m), s) in p.iter_mut().zip(&self.mean).zip(&self.std) {
                for a in 0..3 {
                    v[a] = v[a] * s[a] + m[a];
                }
            }
        }
    }
}

/// The facing direction of a pose (unit, on the ground plane), with the consistent hip sign:
/// `normalise(ŷ × ((P2 − P1) + (P17 − P16)))`. Used by import checks.
pub fn facing_direction(p: &Pose) -> Option<Vec3> {
    let a = unit_f32(across_f32(p, false))?;
    unit_f32(cross([0.0, 1.0, 0.0], a))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairwise_sum_matches_a_plain_sum_closely() {
        for n in [0usize, 1, 7, 8, 9, 127, 128, 129, 161, 1000] {
            let a: Vec<f64> = (0..n).map(|i| ((i * 7919) % 101) as f64 * 0.37 - 11.0).collect();
            let plain: f64 = a.iter().sum();
            assert!((pairwise_sum(&a) - plain).abs() < 1e-9, "n = {n}");
        }
    }

    #[test]
    fn gaussian_filter_properties() {
        // Constant in, constant out; the kernel sums to one.
        let c = gaussian_filter1d_nearest(&[2.5; 30], 20.0, 4.0);
        assert!(c.iter().all(|x| (x - 2.5).abs() < 1e-12));
        // A step: monotone, symmetric about the middle, edges pulled towards the far side.
        let step: Vec<f64> = (0..200).map(|i| if i < 100 { 0.0 } else { 1.0 }).collect();
        let s = gaussian_filter1d_nearest(&step, 20.0, 4.0);
        assert!(s.windows(2).all(|w| w[1] >= w[0]));
        for i in 0..100 {
            assert!((s[i] + s[199 - i] - 1.0).abs() < 1e-12);
        }
        assert!((s[99] - 0.5 + (s[100] - 0.5)).abs() < 1e-12 && s[99] < 0.5 && s[99] > 0.4);
        // Known values of scipy.ndimage.gaussian_filter1d(np.arange(10.), 2, mode='nearest').
        let r = gaussian_filter1d_nearest(&(0..10).map(|i| i as f64).collect::<Vec<_>>(), 2.0, 4.0);
        let scipy = [
            0.7809814544085034,
            1.380718778340876,
            2.1564249448684665,
            3.0526822521408987,
            4.011483532845462,
            4.988516467154538,
            5.947317747859102,
            6.843575055131534,
            7.619281221659125,
            8.219018545591496,
        ];
        for (a, b) in r.iter().zip(scipy) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        // sigma 20 as used on the facing direction, on a 170-frame signal:
        // x = sin(0.05 t)·0.01 t, scipy gives y[0], y[37], y[169] below.
        let x: Vec<f64> = (0..170).map(|t| (t as f64 * 0.05).sin() * t as f64 * 0.01).collect();
        let y = gaussian_filter1d_nearest(&x, 20.0, 4.0);
        for (i, v) in [(0, 0.060677708454103925), (37, 0.18084767612750474), (169, 1.3455298611614173)] {
            assert!((y[i] - v).abs() < 1e-13, "y[{i}] = {} vs {v}", y[i]);
        }
    }

    #[test]
    fn torch_order_qmul_agrees_with_hamilton_product() {
        let a = Quat::from_axis_angle(crate::quat::normalize([0.3, 1.0, -0.2]), 0.7);
        let b = Quat::from_axis_angle(crate::quat::normalize([-1.0, 0.1, 0.5]), 2.1);
        let (p, q) = (qmul(a, b), a.mul(b));
        assert!((p.dot(q) - 1.0).abs() < 1e-6);
        let six = cont6d(a);
        let m = a.to_mat3();
        assert!((six[0] - m[0][0]).abs() < 1e-6 && (six[4] - m[1][1]).abs() < 1e-6 && (six[5] - m[2][1]).abs() < 1e-6);
    }

    #[test]
    fn too_short_and_non_finite_inputs_are_errors() {
        let pose = crate::skeleton::forward_kinematics(
            &[Quat::IDENTITY; NUM_JOINTS],
            [0.0, 0.9, 0.0],
            &crate::skeleton::target_offsets(),
        );
        assert!(matches!(extract_features(&[pose], ExtractMode::Hml3d), Err(MotionError::TooShort { .. })));
        assert!(matches!(extract_features(&[], ExtractMode::Hml3d), Err(MotionError::TooShort { .. })));
        let mut bad = pose;
        bad[7][1] = f32::NAN;
        assert!(matches!(extract_features(&[pose, bad], ExtractMode::Hml3d), Err(MotionError::Invalid { .. })));
        let collapsed = [[0.0f32; 3]; NUM_JOINTS];
        assert!(extract_features(&[collapsed, collapsed], ExtractMode::Hml3d).is_err());
        assert!(extract_features(&[pose, pose, pose], ExtractMode::Hml3d).is_ok());
    }
}
