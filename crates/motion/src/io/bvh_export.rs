//! BVH export of a 22-joint motion as an animatable rig: joint rotations found by inverse
//! kinematics from the joint positions, so Blender, Maya, MotionBuilder or Unity tools can drive
//! a skinned character with it.
//!
//! The written rig:
//! - hierarchy = our 22 joints with their names (`pelvis` ... `right_wrist`), depth first;
//!   `pelvis` is the ROOT with 6 channels (positions, then rotations), every other joint has 3
//!   rotation channels; the five leaves (feet, head, wrists) end in an End Site;
//! - unit **centimetres** ([`UNITS_PER_METRE`]), Y up, `Frame Time` = `1 / fps`;
//! - rest pose (all rotations zero) = the zero pose of HumanML3D's `raw` directions (legs and
//!   arms straight down, feet and head pointing +Z) with the motion's own bone lengths (mean over
//!   frames). Where a joint has several children (pelvis: hips and spine1; spine3: neck and
//!   collars) their rest offsets are the motion's own mean geometry in that joint's frame, so
//!   the triangle they form is the motion's, not an idealised one;
//! - rotation channel order per joint: `Zrotation Xrotation Yrotation`, unless the motion takes
//!   that joint near gimbal lock (middle angle beyond 60°), where the order keeping the middle
//!   angle smallest is used; angles are unwrapped frame to frame (no ±360° jumps).
//!
//! IK per frame (joints parent first): each joint's global rotation takes the rest direction of
//! its (first) child bone exactly onto the direction from the already reconstructed joint to the
//! observed child, and resolves the twist about that bone with a secondary direction: knees and
//! hips from the foot direction (and the shin), ankles from the shin, spine from the hip and
//! shoulder lines, neck from the shoulder line, upper arms from the forearm (elbow bend), with the
//! joint's previous-frame orientation as a fallback where the geometry is degenerate (straight
//! arm, pointed foot); collars take the least twist relative to the chest, forearms turn about
//! the upper arm's hinge axis.
//!
//! Re-importing the file reproduces the joint positions exactly (up to float rounding) when the
//! motion has constant bone lengths and rigid pelvis and chest triangles, as every motion made by
//! forward kinematics of a 22-joint rig does (HumanML3D data, Bandai-Namco imports). Otherwise
//! (e.g. generated motions with drifting bone lengths) the rig is the least-surprise projection:
//! each bone points at its observed child.

use crate::quat::{add, cross, dot, norm, normalize, scale, sub, Quat, Vec3};
use crate::skeleton::{JOINT_NAMES, NUM_JOINTS, PARENTS, RAW_OFFSETS, TARGET_LENGTHS};
use crate::{JointMotion, Pose};
use std::fmt::Write;

/// File units per metre: the BVH is written in centimetres.
pub const UNITS_PER_METRE: f32 = 100.0;

/// Depth-first order of the written hierarchy (and of the channels in each frame line).
const DFS: [usize; NUM_JOINTS] = [0, 1, 4, 7, 10, 2, 5, 8, 11, 3, 6, 9, 12, 15, 13, 16, 18, 20, 14, 17, 19, 21];

/// End Site offsets (metres, along the leaf's rest direction) for the five leaves.
fn end_site(j: usize) -> Option<f32> {
    match j {
        10 | 11 => Some(0.06),
        15 => Some(0.10),
        20 | 21 => Some(0.08),
        _ => None,
    }
}

fn children(j: usize) -> impl Iterator<Item = usize> {
    (1..NUM_JOINTS).filter(move |&c| PARENTS[c] == j)
}

/// Rotation taking `rest_p` exactly onto `obs_p` and, about that axis, `rest_s` as close as
/// possible to `obs_s`. Falls back to the swing alone when `obs_s` is parallel to `obs_p`.
pub(crate) fn align(rest_p: Vec3, obs_p: Vec3, rest_s: Vec3, obs_s: Vec3) -> Quat {
    let q1 = Quat::between(rest_p, obs_p);
    let a = normalize(obs_p);
    let v = q1.rotate(rest_s);
    let v = sub(v, scale(a, dot(v, a)));
    let s = sub(obs_s, scale(a, dot(obs_s, a)));
    if norm(v) < 1e-6 || norm(s) < 1e-6 * (1.0 + norm(obs_s)) {
        return q1;
    }
    let angle = dot(a, cross(v, s)).atan2(dot(v, s));
    Quat::from_axis_angle(a, angle).mul(q1).normalized()
}

/// Unit vector of `a`, or `fallback` when `a` is (nearly) zero.
fn unit_or(a: Vec3, fallback: Vec3) -> Vec3 {
    let n = norm(a);
    if n > 1e-9 {
        scale(a, 1.0 / n)
    } else {
        fallback
    }
}

const X: Vec3 = [1.0, 0.0, 0.0];
const Y: Vec3 = [0.0, 1.0, 0.0];
const Z: Vec3 = [0.0, 0.0, 1.0];

/// Rest frame of a branching joint from the observed positions: primary child exactly along
/// `Y`, the left-minus-right line of the two side children as close as possible to `X`.
fn branch_rotation(p: &Pose, j: usize, up: usize, left: usize, right: usize) -> Quat {
    let up_dir = sub(p[up], p[j]);
    let across = sub(p[left], p[right]);
    if norm(up_dir) < 1e-9 {
        return align(X, unit_or(across, X), Y, Y);
    }
    align(Y, up_dir, X, across)
}

/// Secondary (twist) reference of a single-child joint: `(rest, observed, fallback weight)`.
/// The observed direction gets `weight ×` the fallback (the joint's own previous-frame frame,
/// else its parent's) added, which decides where the geometry is degenerate. Limb references
/// weigh the previous frame as much as a clear bend, so a nearly straight limb (or a pointed
/// foot) that bends again slightly the other way does not flip the twist.
fn twist_reference(j: usize, p: &Pose, g_parent: Quat) -> (Vec3, Vec3, f32) {
    let d = |a: usize, b: usize| unit_or(sub(p[b], p[a]), [0.0; 3]);
    match j {
        // Thighs: the foot direction and the bent-back shin.
        1 | 2 => {
            let (knee, ankle, foot) = if j == 1 { (4, 7, 10) } else { (5, 8, 11) };
            (Z, add(d(ankle, foot), scale(d(knee, ankle), -1.0)), 1.0)
        }
        // Shins: the foot direction.
        4 | 5 => {
            let (ankle, foot) = if j == 4 { (7, 10) } else { (8, 11) };
            (Z, d(ankle, foot), 1.0)
        }
        // Ankles (bone to the toes): the shin, pointing up to the knee.
        7 | 8 => {
            let knee = if j == 7 { 4 } else { 5 };
            (Y, d(j, knee), 1.0)
        }
        // Lower spine: the hip line; middle spine: hip and shoulder lines together.
        3 => (X, d(2, 1), 0.1),
        6 => (X, add(d(2, 1), d(17, 16)), 0.1),
        // Neck (bone to the head): the shoulder line.
        12 => (X, d(17, 16), 0.1),
        // Upper arms: the forearm (elbow bend towards +Z in the rest frame). The previous frame
        // weighs as much as a right-angle bend, so the twist follows a clear bend but does not
        // flip when a nearly straight arm bends again slightly the other way.
        16 | 17 => {
            let (elbow, wrist) = if j == 16 { (18, 20) } else { (19, 21) };
            (Z, d(elbow, wrist), 1.0)
        }
        // Forearms: a hinge, the upper arm's X axis (the upper arm's twist puts the bend in its
        // Y-Z plane, so this stays perpendicular to the forearm even when fully flexed).
        _ => (X, g_parent.rotate(X), 0.0),
    }
}

/// The rig: rest offsets (metres, parent frame) of every joint.
pub(crate) struct Rig {
    pub(crate) offsets: [Vec3; NUM_JOINTS],
}

/// Rest offsets from the motion's own bone lengths (median over frames, finite lengths only)
/// and branching geometry (mean over frames).
fn build_rig(poses: &[Pose]) -> Rig {
    let mut lengths = TARGET_LENGTHS;
    if !poses.is_empty() {
        let mut v: Vec<f32> = Vec::with_capacity(poses.len());
        for (j, len) in lengths.iter_mut().enumerate().skip(1) {
            v.clear();
            v.extend(poses.iter().map(|p| norm(sub(p[j], p[PARENTS[j]]))).filter(|x| x.is_finite()));
            if v.is_empty() {
                continue;
            }
            v.sort_by(f32::total_cmp);
            let n = v.len();
            *len = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
        }
    }
    let mut offsets: [Vec3; NUM_JOINTS] = std::array::from_fn(|j| scale(RAW_OFFSETS[j], lengths[j]));
    if !poses.is_empty() {
        for (j, up, left, right) in [(0usize, 3usize, 1usize, 2usize), (9, 12, 13, 14)] {
            let mut acc = [[0.0f64; 3]; 3];
            for p in poses {
                let inv = branch_rotation(p, j, up, left, right).inv();
                for (k, c) in [up, left, right].into_iter().enumerate() {
                    let o = inv.rotate(sub(p[c], p[j]));
                    for a in 0..3 {
                        acc[k][a] += o[a] as f64;
                    }
                }
            }
            let n = poses.len() as f64;
            for (k, c) in [up, left, right].into_iter().enumerate() {
                offsets[c] = [(acc[k][0] / n) as f32, (acc[k][1] / n) as f32, (acc[k][2] / n) as f32];
            }
        }
    }
    Rig { offsets }
}

/// Global joint rotations of one frame (BVH sense: joint `j`'s rotation turns its children's
/// offsets), aiming each bone from the reconstructed parent position at the observed child.
fn solve_frame(
    rig: &Rig,
    p: &Pose,
    prev: Option<&([Quat; NUM_JOINTS], [Quat; NUM_JOINTS])>,
) -> ([Quat; NUM_JOINTS], Pose) {
    let mut g = [Quat::IDENTITY; NUM_JOINTS];
    let mut r: Pose = [[0.0; 3]; NUM_JOINTS]; // reconstructed positions
    r[0] = p[0];
    for &j in DFS.iter() {
        if j != 0 {
            let par = PARENTS[j];
            r[j] = add(r[par], g[par].rotate(rig.offsets[j]));
        }
        let g_parent = if j == 0 { Quat::IDENTITY } else { g[PARENTS[j]] };
        let kids: Vec<usize> = children(j).collect();
        g[j] = match kids.len() {
            0 => g_parent,
            1 => {
                let c = kids[0];
                let obs = sub(p[c], r[j]);
                if norm(obs) < 1e-9 {
                    // Degenerate bone: keep the previous frame's local rotation.
                    g_parent.mul(prev.map_or(Quat::IDENTITY, |(_, l)| l[j]))
                } else if matches!(j, 13 | 14) {
                    // Collars: the least twist relative to the chest (pure swing of its frame).
                    let from = g_parent.rotate(rig.offsets[c]);
                    Quat::between(from, obs).mul(g_parent).normalized()
                } else {
                    let (rest_s, obs_s, w) = twist_reference(j, p, g_parent);
                    let fallback = prev.map_or(g_parent, |(g, _)| g[j]).rotate(rest_s);
                    align(rig.offsets[c], obs, rest_s, add(obs_s, scale(fallback, w)))
                }
            }
            _ => {
                let (up, left, right) = if j == 0 { (3, 1, 2) } else { (12, 13, 14) };
                let obs_up = sub(p[up], r[j]);
                let across = sub(p[left], p[right]);
                let rest_across = sub(rig.offsets[left], rig.offsets[right]);
                if norm(obs_up) < 1e-9 {
                    align(rest_across, unit_or(across, X), rig.offsets[up], Y)
                } else {
                    align(rig.offsets[up], obs_up, rest_across, across)
                }
            }
        };
    }
    (g, r)
}

/// A motion solved onto its rig: per frame the local rotations (root included: `local[0]` is the
/// root's global rotation) and the rig's joint positions (forward kinematics of those rotations
/// from the observed pelvis), which is what a written BVH file reproduces.
pub(crate) struct Solved {
    pub(crate) rig: Rig,
    pub(crate) locals: Vec<[Quat; NUM_JOINTS]>,
    pub(crate) fitted: Vec<Pose>,
}

/// Builds the rig of `poses` and solves every frame onto it (see the module documentation).
pub(crate) fn solve_motion(poses: &[Pose]) -> Solved {
    solve_motion_on(poses, poses)
}

/// Solves every frame of `poses` onto the rig of `skeleton` (its bone lengths and branch
/// geometry; `poses` itself for [`solve_motion`]): an edit keeps the figure it edits.
pub(crate) fn solve_motion_on(poses: &[Pose], skeleton: &[Pose]) -> Solved {
    let rig = build_rig(if skeleton.is_empty() { poses } else { skeleton });
    let mut locals = Vec::with_capacity(poses.len());
    let mut fitted = Vec::with_capacity(poses.len());
    let mut prev: Option<([Quat; NUM_JOINTS], [Quat; NUM_JOINTS])> = None;
    for p in poses {
        let (g, r) = solve_frame(&rig, p, prev.as_ref());
        let l: [Quat; NUM_JOINTS] =
            std::array::from_fn(|j| if j == 0 { g[0] } else { g[PARENTS[j]].inv().mul(g[j]).normalized() });
        locals.push(l);
        fitted.push(r);
        prev = Some((g, l));
    }
    Solved { rig, locals, fitted }
}

/// Row-major f64 matrix of a quaternion.
pub(crate) fn mat64(q: Quat) -> [[f64; 3]; 3] {
    let (w, x, y, z) = (q.w as f64, q.x as f64, q.y as f64, q.z as f64);
    let n = (w * w + x * x + y * y + z * z).sqrt();
    let (w, x, y, z) = (w / n, x / n, y / n, z / n);
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// The six Tait-Bryan channel orders `(i, j, k)`: `R = R_i·R_j·R_k`. ZXY first (preferred).
const ORDERS: [[usize; 3]; 6] = [[2, 0, 1], [0, 1, 2], [1, 2, 0], [2, 1, 0], [1, 0, 2], [0, 2, 1]];

fn parity(o: [usize; 3]) -> f64 {
    if (o[1] + 3 - o[0]) % 3 == 1 {
        1.0
    } else {
        -1.0
    }
}

/// `sin` of the middle angle of `m` in order `o`.
fn middle_sin(m: &[[f64; 3]; 3], o: [usize; 3]) -> f64 {
    (parity(o) * m[o[0]][o[2]]).clamp(-1.0, 1.0)
}

/// Euler angles (radians, in channel order) with `R = R_i(a)·R_j(b)·R_k(c)` for order `o`.
pub(crate) fn euler_from_mat(m: &[[f64; 3]; 3], o: [usize; 3]) -> [f64; 3] {
    let [i, j, k] = o;
    let s = parity(o);
    let b = middle_sin(m, o).asin();
    if b.cos() > 1e-7 {
        let a = (-s * m[j][k]).atan2(m[k][k]);
        let c = (-s * m[i][j]).atan2(m[i][i]);
        [a, b, c]
    } else {
        // Gimbal lock: put all of the remaining rotation on the first axis.
        let rj = axis_mat(j, -b);
        let n = mat_mul(m, &rj);
        let (u, v) = ((i + 1) % 3, (i + 2) % 3);
        [n[v][u].atan2(n[u][u]), b, 0.0]
    }
}

fn axis_mat(axis: usize, angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    match axis {
        0 => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        1 => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}

/// Degrees, unwrapped towards `prev` (the other Euler solution is used when it is closer).
pub(crate) fn continuous_degrees(e: [f64; 3], prev: Option<[f64; 3]>) -> [f64; 3] {
    use std::f64::consts::PI;
    let deg = |v: [f64; 3]| v.map(f64::to_degrees);
    let Some(prev) = prev else { return deg(e) };
    let unwrap = |v: f64, p: f64| v + 360.0 * ((p - v) / 360.0).round();
    let fit = |cand: [f64; 3]| {
        let c = deg(cand);
        let u = [unwrap(c[0], prev[0]), unwrap(c[1], prev[1]), unwrap(c[2], prev[2])];
        let cost: f64 = (0..3).map(|a| (u[a] - prev[a]).abs()).sum();
        (u, cost)
    };
    let (u1, c1) = fit(e);
    let (u2, c2) = fit([e[0] + PI, PI - e[1], e[2] + PI]);
    if c2 + 1e-9 < c1 {
        u2
    } else {
        u1
    }
}

fn axis_name(a: usize) -> &'static str {
    ["Xrotation", "Yrotation", "Zrotation"][a]
}

/// A number for the file: fixed point, trailing zeros trimmed; non-finite values are written as 0.
pub(crate) fn num(out: &mut String, v: f64, decimals: usize) {
    let v = if v.is_finite() { v } else { 0.0 };
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.') } else { &s };
    let s = if s == "-0" { "0" } else { s };
    out.push_str(s);
}

/// Writes `m` as a BVH rig (see the module documentation for the layout).
///
/// The file holds exactly the rigid motion [`crate::rigid::fit_rigid`] returns for `m` (same rig,
/// same rotations): re-importing it gives that fitted motion back, within float rounding.
pub fn export_bvh(m: &JointMotion) -> String {
    let solved = solve_motion(&m.poses);
    let rig = solved.rig;
    // Local rotations per frame (f64 matrices), root included.
    let locals: Vec<[[[f64; 3]; 3]; NUM_JOINTS]> =
        solved.locals.iter().map(|l| std::array::from_fn(|j| mat64(l[j]))).collect();
    // Channel order per joint: ZXY unless it comes within 30° of gimbal lock.
    let orders: [[usize; 3]; NUM_JOINTS] = std::array::from_fn(|j| {
        let worst = |o: [usize; 3]| locals.iter().map(|l| middle_sin(&l[j], o).abs()).fold(0.0f64, f64::max);
        if worst(ORDERS[0]) <= 0.866 {
            ORDERS[0]
        } else {
            let mut best = ORDERS[0];
            for o in ORDERS {
                if worst(o) < worst(best) - 1e-9 {
                    best = o;
                }
            }
            best
        }
    });

    let mut out = String::with_capacity(4096 + m.poses.len() * NUM_JOINTS * 30);
    out.push_str("HIERARCHY\n");
    // Hierarchy, depth first, with explicit indentation.
    let depth = |j: usize| {
        let mut d = 0;
        let mut k = j;
        while k != 0 {
            k = PARENTS[k];
            d += 1;
        }
        d
    };
    let mut open: Vec<usize> = Vec::new(); // stack of joints whose block is open
    for &j in DFS.iter() {
        while let Some(&top) = open.last() {
            if j != 0 && PARENTS[j] == top {
                break;
            }
            open.pop();
            let _ = writeln!(out, "{}}}", "  ".repeat(depth(top)));
        }
        let ind = "  ".repeat(depth(j));
        if j == 0 {
            let _ = writeln!(out, "ROOT {}", JOINT_NAMES[0]);
        } else {
            let _ = writeln!(out, "{ind}JOINT {}", JOINT_NAMES[j]);
        }
        let _ = writeln!(out, "{ind}{{");
        let o = if j == 0 { [0.0; 3] } else { scale(rig.offsets[j], UNITS_PER_METRE) };
        out.push_str(&ind);
        out.push_str("  OFFSET");
        for v in o {
            out.push(' ');
            num(&mut out, v as f64, 6);
        }
        out.push('\n');
        let rot = orders[j].map(axis_name).join(" ");
        if j == 0 {
            let _ = writeln!(out, "{ind}  CHANNELS 6 Xposition Yposition Zposition {rot}");
        } else {
            let _ = writeln!(out, "{ind}  CHANNELS 3 {rot}");
        }
        if let Some(len) = end_site(j) {
            let e = scale(RAW_OFFSETS[j], len * UNITS_PER_METRE);
            let _ = writeln!(out, "{ind}  End Site\n{ind}  {{");
            out.push_str(&ind);
            out.push_str("    OFFSET");
            for v in e {
                out.push(' ');
                num(&mut out, v as f64, 6);
            }
            let _ = writeln!(out, "\n{ind}  }}");
        }
        open.push(j);
    }
    while let Some(top) = open.pop() {
        let _ = writeln!(out, "{}}}", "  ".repeat(depth(top)));
    }
    let fps = if m.fps.is_finite() && m.fps > 0.0 { m.fps } else { crate::FPS };
    let _ = writeln!(out, "MOTION\nFrames: {}", m.poses.len());
    out.push_str("Frame Time: ");
    num(&mut out, 1.0 / fps as f64, 7);
    out.push('\n');

    let mut prev_angles: [Option<[f64; 3]>; NUM_JOINTS] = [None; NUM_JOINTS];
    for (local, fitted) in locals.iter().zip(&solved.fitted) {
        for (n, &j) in DFS.iter().enumerate() {
            if n > 0 {
                out.push(' ');
            }
            if j == 0 {
                for v in fitted[0] {
                    num(&mut out, (v * UNITS_PER_METRE) as f64, 5);
                    out.push(' ');
                }
            }
            let e = continuous_degrees(euler_from_mat(&local[j], orders[j]), prev_angles[j]);
            prev_angles[j] = Some(e);
            for (a, v) in e.iter().enumerate() {
                if a > 0 {
                    out.push(' ');
                }
                num(&mut out, *v, 6);
            }
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_decomposition_round_trips_for_every_order() {
        let qs = [
            Quat::from_axis_angle(normalize([0.3, -0.5, 0.8]), 1.1),
            Quat::from_axis_angle(normalize([1.0, 0.1, 0.0]), -1.5),
            Quat::from_axis_angle(normalize([0.0, 1.0, 1.0]), 2.9),
            Quat::from_axis_angle(X, std::f32::consts::FRAC_PI_2),
        ];
        for q in qs {
            let m = mat64(q);
            for o in ORDERS {
                let e = euler_from_mat(&m, o);
                let r = mat_mul(&mat_mul(&axis_mat(o[0], e[0]), &axis_mat(o[1], e[1])), &axis_mat(o[2], e[2]));
                for i in 0..3 {
                    for k in 0..3 {
                        assert!((r[i][k] - m[i][k]).abs() < 1e-6, "order {o:?}: {r:?} vs {m:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn align_is_exact_on_the_primary_and_resolves_twist() {
        let q = align(Y, [0.0, 0.0, 2.0], X, [0.0, 1.0, 0.3]);
        let p = q.rotate(Y);
        assert!((p[2] - 1.0).abs() < 1e-6);
        let s = q.rotate(X);
        assert!((s[1] - 1.0).abs() < 1e-5, "{s:?}");
    }

    #[test]
    fn unwrapping_avoids_jumps() {
        let e =
            continuous_degrees([179f64.to_radians() - 2.0 * std::f64::consts::PI, 0.1, 0.0], Some([178.0, 0.1, 0.0]));
        assert!((e[0] - 179.0).abs() < 1e-9);
    }
}
