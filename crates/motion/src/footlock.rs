//! Foot locking: a clean-up of generated feature rows that holds a foot still while it is on
//! the floor, the way animators fix foot sliding by hand.
//!
//! A foot is *planted* on every frame its toe joint is below [`FootLock::height`]. Over each run
//! of planted frames the toe's ground position is pinned to the run's mean; for
//! [`FootLock::blend`] frames before and after a run the shift fades out linearly, so the foot
//! does not jump when it leaves or meets the floor. The shift moves the ankle and the toe
//! together, and the knee is re-solved by two-bone IK from the hip (thigh and shin keep their
//! lengths; the knee bends in the plane it had). Where the leg cannot reach the pin on some
//! frame of a run (the body travels further than a leg reaches while the toe stays on the
//! floor: a generated walk that shuffles, a root carried along a sketched path), the run is
//! split into stances the leg can hold, with a short step between two stances: the foot rises
//! a few centimetres and swings from one pin to the next instead of sliding. A stance too short
//! to split that the leg still cannot hold (a generated jog whose toe stays down for 8 frames
//! while the hips travel a metre) is cut to its longest stretch the leg does hold: the foot
//! touches down later and lifts off sooner, swinging over the frames cut, so the contact is as
//! long as the leg allows, as a runner's is. Where no stretch of the run can be held, its shift
//! is scaled down to what every frame reaches, so the foot slides slower instead of jumping.
//!
//! Only the root-relative positions (`ric`) of the knee, ankle and toe change (their height on
//! the steps only), with their local velocities and the foot-contact channels; the root, the
//! other joints, the heading and the rotation channels are left as they are. Joint positions
//! recovered from the rows ([`crate::features::recover_joints`]) are what the studio plays and
//! exports.
//!
//! A leg with a constrained (hinted) knee, ankle or toe anywhere near a run keeps that run as it
//! is, so foot locking never moves a point the user pinned.

use crate::constraints::{yaw_rotate, JointTarget};
use crate::features::{headings, recover_joints, FeatureRow, CONTACTS, LOCAL_VEL, RIC};
use crate::{MotionError, Pose, Result};

/// Settings of [`lock_feet`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FootLock {
    /// A toe below this height (metres) is planted.
    pub height: f32,
    /// Frames over which the shift fades in before and out after a run.
    pub blend: usize,
    /// Shortest run of planted frames that is locked.
    pub min_run: usize,
}

impl Default for FootLock {
    /// 5 cm (the floor band of the foot-skating ratio), 3 frames of blend, runs of 2 frames.
    fn default() -> Self {
        FootLock { height: 0.05, blend: 3, min_run: 2 }
    }
}

/// What [`lock_feet`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct FootLockReport {
    /// Runs of planted frames that were locked, over both feet.
    pub runs: usize,
    /// Runs left alone because a hint constrains that leg near them.
    pub kept_for_hints: usize,
    /// Frames whose leg was moved (blend frames included), over both feet.
    pub frames_moved: usize,
    /// Runs whose shift was scaled down because the leg could not reach the pin on some frame
    /// (the foot then still slides, at (1 − scale) of its speed).
    pub shortened: usize,
    /// Sum over locked runs of the scale kept (1: fully pinned); over `runs`, the mean.
    pub kept_fraction_sum: f64,
    /// Steps put into planted runs the leg could not hold on one point (each such run is split
    /// into stances, counted in `runs`, with a step between them).
    pub steps_added: usize,
    /// Stances cut to the frames the leg holds (the foot touches down later or lifts off
    /// earlier than the model put it down: a shorter contact instead of a slide).
    pub stances_cut: usize,
}

/// One leg: hip, knee, ankle, toe, and the contact channels of its ankle and toe.
struct Leg {
    hip: usize,
    knee: usize,
    ankle: usize,
    toe: usize,
    contacts: [usize; 2],
}

const LEGS: [Leg; 2] = [
    Leg { hip: 1, knee: 4, ankle: 7, toe: 10, contacts: [0, 1] },
    Leg { hip: 2, knee: 5, ankle: 8, toe: 11, contacts: [2, 3] },
];

fn sub(a: [f32; 3], b: [f32; 3]) -> [f64; 3] {
    [(a[0] - b[0]) as f64, (a[1] - b[1]) as f64, (a[2] - b[2]) as f64]
}
fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Two-bone IK: the knee and ankle that put the ankle as close to `goal` as a thigh of `l1` and
/// a shin of `l2` allow, bending in the plane of the current `knee`. Returns (knee, ankle).
fn two_bone(hip: [f32; 3], knee: [f32; 3], goal: [f64; 3], l1: f64, l2: f64) -> ([f64; 3], [f64; 3]) {
    let h = [hip[0] as f64, hip[1] as f64, hip[2] as f64];
    let to_goal = [goal[0] - h[0], goal[1] - h[1], goal[2] - h[2]];
    let dist = norm(to_goal).max(1e-9);
    let u = [to_goal[0] / dist, to_goal[1] / dist, to_goal[2] / dist];
    let (lo, hi) = ((l1 - l2).abs() + 1e-6, l1 + l2 - 1e-6);
    let d = dist.clamp(lo, hi);
    // The bend direction: the current knee's offset, perpendicular to the hip-goal line.
    let k = sub(knee, hip);
    let along = dot(k, u);
    let mut p = [k[0] - along * u[0], k[1] - along * u[1], k[2] - along * u[2]];
    let pn = norm(p);
    if pn < 1e-9 {
        // A straight leg: bend forward-ish, perpendicular to u.
        let f = if u[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [1.0, 0.0, 0.0] };
        let a = dot(f, u);
        p = [f[0] - a * u[0], f[1] - a * u[1], f[2] - a * u[2]];
    }
    let pn = norm(p).max(1e-12);
    let p = [p[0] / pn, p[1] / pn, p[2] / pn];
    let cos = ((l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d)).clamp(-1.0, 1.0);
    let sin = (1.0 - cos * cos).sqrt();
    let knee = [0, 1, 2].map(|i| h[i] + l1 * (cos * u[i] + sin * p[i]));
    let ankle = [0, 1, 2].map(|i| h[i] + d * u[i]);
    (knee, ankle)
}

/// The largest `s` in [0, 1] (in steps of 1/64) such that the leg reaches every ankle goal
/// `ankle + s'·δ`, `s' ≤ s` (planar shift, height kept): `|l1 − l2| ≤ |w + s'·δ| ≤ l1 + l2` with
/// `w = ankle − hip`. `s = 0`, the frame's own ankle, always is.
fn reach(p: &Pose, leg: &Leg, delta: [f64; 2]) -> f64 {
    let l1 = norm(sub(p[leg.knee], p[leg.hip]));
    let l2 = norm(sub(p[leg.ankle], p[leg.knee]));
    let w = sub(p[leg.ankle], p[leg.hip]);
    let (lo, hi) = ((l1 - l2).abs() + 1e-5, l1 + l2 - 1e-5);
    let ok = |s: f64| (lo..=hi).contains(&norm([w[0] + s * delta[0], w[1], w[2] + s * delta[1]]));
    let mut best = 0.0;
    for k in 1..=64 {
        let s = k as f64 / 64.0;
        if !ok(s) {
            break;
        }
        best = s;
    }
    best
}

/// Shortest stance a run is split into (0.2 s at 20 fps).
const MIN_STANCE: usize = 4;
/// Frames of the step between two stances of one split run (0.15 s: a quick step; the frames
/// of the run it replaces were on the floor).
const STEP_FRAMES: usize = 3;
/// Height (m) the toe rises above the planted band in the middle of a step.
const STEP_CLEARANCE: f64 = 0.03;

/// The ground point a stance `[s, e]` pins the toe to: the toe's mean position over it.
fn pin_of(poses: &[Pose], leg: &Leg, s: usize, e: usize) -> [f64; 2] {
    let len = (e - s + 1) as f64;
    [
        (s..=e).map(|t| poses[t][leg.toe][0] as f64).sum::<f64>() / len,
        (s..=e).map(|t| poses[t][leg.toe][2] as f64).sum::<f64>() / len,
    ]
}

/// How much of the pin of `[s, e]` the leg reaches on every frame of it (1: all of it).
fn stance_scale(poses: &[Pose], leg: &Leg, s: usize, e: usize) -> f64 {
    let pin = pin_of(poses, leg, s, e);
    (s..=e)
        .map(|t| reach(&poses[t], leg, [pin[0] - poses[t][leg.toe][0] as f64, pin[1] - poses[t][leg.toe][2] as f64]))
        .fold(1.0, f64::min)
}

/// The stances of a planted run: the run itself where the leg holds its foot on one pin; else
/// the run cut where both halves are held best, [`STEP_FRAMES`] frames of the cut left for a
/// step, each half cut again while it cannot be held and is long enough. A figure whose toe
/// stays on the floor while the body travels further than the leg reaches (a generated walk
/// that shuffles, a root carried along a path) then steps instead of sliding.
fn stances(poses: &[Pose], leg: &Leg, s: usize, e: usize) -> Vec<(usize, usize)> {
    let len = e + 1 - s;
    if len < 2 * MIN_STANCE + STEP_FRAMES || stance_scale(poses, leg, s, e) >= 1.0 {
        return vec![(s, e)];
    }
    // The cut k: stances [s, k − 1] and [k + STEP_FRAMES, e].
    let mut best = (s + MIN_STANCE, f64::NEG_INFINITY);
    for k in s + MIN_STANCE..=e + 1 - MIN_STANCE - STEP_FRAMES {
        let held = stance_scale(poses, leg, s, k - 1).min(stance_scale(poses, leg, k + STEP_FRAMES, e));
        if held > best.1 {
            best = (k, held);
        }
    }
    let k = best.0;
    let mut out = stances(poses, leg, s, k - 1);
    out.extend(stances(poses, leg, k + STEP_FRAMES, e));
    out
}

/// The frames of a stance `[s, e]` the foot can stay on: the stance itself where the leg holds
/// its pin on every frame; else its longest stretch of at least `min_len` frames that the leg
/// holds fully (of two alike, the one whose toe slid least), or `None` where no stretch is held.
/// A generated run that keeps its toe on the floor for 8 frames while the hips travel a metre
/// (a jog whose feet drag) then gets the short contact a runner's leg allows. The search tries
/// every stretch, cubic in the stance's length; the stances it gets from [`stances`] that the leg
/// does not hold are under `2 · MIN_STANCE + STEP_FRAMES` (11) frames, longer ones being split.
fn held_stretch(poses: &[Pose], leg: &Leg, s: usize, e: usize, min_len: usize) -> Option<(usize, usize)> {
    if stance_scale(poses, leg, s, e) >= 1.0 {
        return Some((s, e));
    }
    let slid = |a: usize, b: usize| -> f64 {
        let pin = pin_of(poses, leg, a, b);
        (a..=b).map(|t| (pin[0] - poses[t][leg.toe][0] as f64).hypot(pin[1] - poses[t][leg.toe][2] as f64)).sum()
    };
    let mut best: Option<((usize, usize), f64)> = None;
    for len in (min_len.max(2)..=e - s).rev() {
        for a in s..=e + 1 - len {
            let b = a + len - 1;
            if stance_scale(poses, leg, a, b) >= 1.0 {
                let d = slid(a, b);
                if best.is_none_or(|(_, d0)| d < d0) {
                    best = Some(((a, b), d));
                }
            }
        }
        if best.is_some() {
            break;
        }
    }
    best.map(|(w, _)| w)
}

/// Runs `[start, end]` (inclusive) of consecutive frames where `planted` holds, at least
/// `min_run` long.
fn runs_of(planted: &[bool], min_run: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut t = 0;
    while t < planted.len() {
        if !planted[t] {
            t += 1;
            continue;
        }
        let s = t;
        while t < planted.len() && planted[t] {
            t += 1;
        }
        if t - s >= min_run.max(1) {
            out.push((s, t - 1));
        }
    }
    out
}

/// The pose-level foot lock [`lock_feet`] applies (see the module doc): the poses with planted
/// feet held, and what was done. Thigh, shin and foot keep their lengths on every frame, so a
/// rigid motion stays rigid.
/// A foot is planted where the toe of `contact` (the same motion, or another version of it) is
/// below the height.
fn lock_poses(poses: &[Pose], contact: &[Pose], keep: &[JointTarget], opts: &FootLock) -> (Vec<Pose>, FootLockReport) {
    let n = poses.len();
    let mut report = FootLockReport::default();
    let mut moved: Vec<Pose> = poses.to_vec();
    if n < 2 {
        return (moved, report);
    }
    let b = opts.blend;
    for leg in &LEGS {
        let planted: Vec<bool> =
            (0..n).map(|t| contact.get(t).unwrap_or(&poses[t])[leg.toe][1] < opts.height).collect();
        // Per frame: the foot's shift (x, y, z) and its weight (1 inside a stance, 2 on a step).
        let mut shift: Vec<Option<([f64; 3], f64)>> = vec![None; n];
        for (s, e) in runs_of(&planted, opts.min_run) {
            let (lo, hi) = (s.saturating_sub(b), (e + b).min(n - 1));
            let hinted =
                keep.iter().any(|k| (lo..=hi).contains(&k.frame) && [leg.knee, leg.ankle, leg.toe].contains(&k.joint));
            if hinted {
                report.kept_for_hints += 1;
                continue;
            }
            // The stances, each cut to the frames its leg can hold (the rest of it is lifted
            // off the floor below, as a touch-down, a lift-off or a longer step).
            let parts: Vec<(usize, usize)> = stances(poses, leg, s, e)
                .into_iter()
                .map(|(ps, pe)| match held_stretch(poses, leg, ps, pe, opts.min_run) {
                    Some(w) if w != (ps, pe) => {
                        report.stances_cut += 1;
                        w
                    }
                    _ => (ps, pe),
                })
                .collect();
            report.steps_added += parts.len() - 1;
            // Where each stance leaves the foot: (first frame's, last frame's) toe on the floor.
            let mut ends: Vec<([f64; 2], [f64; 2])> = Vec::with_capacity(parts.len());
            for (i, &(ps, pe)) in parts.iter().enumerate() {
                report.runs += 1;
                // Blends fade in before the first stance and out after the last; between
                // stances the step below moves the foot.
                let lo = if i == 0 && ps == s { lo } else { ps };
                let hi = if i + 1 == parts.len() && pe == e { hi } else { pe };
                let pin = pin_of(poses, leg, ps, pe);
                let d = |t: usize| [pin[0] - poses[t][leg.toe][0] as f64, pin[1] - poses[t][leg.toe][2] as f64];
                let wanted: Vec<([f64; 2], f64)> = (lo..=hi)
                    .map(|t| {
                        let (delta, w) = if t < ps {
                            (d(ps), 1.0 - (ps - t) as f64 / (b + 1) as f64)
                        } else if t > pe {
                            (d(pe), 1.0 - (t - pe) as f64 / (b + 1) as f64)
                        } else {
                            (d(t), 1.0)
                        };
                        ([delta[0] * w, delta[1] * w], w)
                    })
                    .collect();
                // One scale for the frames on the floor, so the pinned foot moves smoothly (at
                // (1 − scale) of its sliding speed) where the leg cannot reach the pin on every
                // one of them. A blend frame (the foot in the air, on its way down or up) takes
                // what its leg reaches of that: a straight leg just before touch-down does not make
                // the stance slide.
                let scale = (lo..=hi)
                    .zip(&wanted)
                    .filter(|(t, _)| (ps..=pe).contains(t))
                    .map(|(t, (delta, _))| reach(&poses[t], leg, *delta))
                    .fold(1.0f64, f64::min);
                if scale < 1.0 {
                    report.shortened += 1;
                }
                report.kept_fraction_sum += scale;
                for (t, (delta, w)) in (lo..=hi).zip(wanted) {
                    let mut k = scale;
                    if !(ps..=pe).contains(&t) {
                        k *= reach(&poses[t], leg, [delta[0] * scale, delta[1] * scale]);
                    }
                    // Where two runs' blends meet, the nearer run (higher weight) wins.
                    if shift[t].is_none_or(|(_, w0)| w > w0) {
                        shift[t] = Some(([delta[0] * k, 0.0, delta[1] * k], w));
                    }
                }
                let at = |t: usize| {
                    let p = poses[t][leg.toe];
                    let dt = d(t);
                    [p[0] as f64 + scale * dt[0], p[2] as f64 + scale * dt[1]]
                };
                ends.push((at(ps), at(pe)));
            }
            // The steps between stances: the foot leaves the floor and swings from one pin to
            // the next (linear on the floor, raised on a half sine), so it never slides. Frames
            // `from_t` and `to_t` are where the swing starts and ends (toe at `from` and `to`).
            let mut swing = |from_t: usize, to_t: usize, from: [f64; 2], to: [f64; 2]| {
                for t in from_t + 1..to_t {
                    let a = (t - from_t) as f64 / (to_t - from_t) as f64;
                    let p = poses[t][leg.toe];
                    let lift =
                        (opts.height as f64 + STEP_CLEARANCE * (std::f64::consts::PI * a).sin() - p[1] as f64).max(0.0);
                    let goal = [from[0] + a * (to[0] - from[0]), from[1] + a * (to[1] - from[1])];
                    shift[t] = Some(([goal[0] - p[0] as f64, lift, goal[1] - p[2] as f64], 2.0));
                }
            };
            for i in 1..parts.len() {
                swing(parts[i - 1].1, parts[i].0, ends[i - 1].1, ends[i].0);
            }
            // A run cut at its ends: the foot comes down onto the first stance from where the
            // toe was before the run, and leaves the last for where it is after it.
            let own = |t: usize| [poses[t][leg.toe][0] as f64, poses[t][leg.toe][2] as f64];
            let (first, last) = (parts[0].0, parts[parts.len() - 1].1);
            if first > s {
                let from_t = s.saturating_sub(1);
                swing(from_t, first, own(from_t), ends[0].0);
            }
            if last < e {
                let to_t = (e + 1).min(n - 1);
                swing(last, to_t, ends[ends.len() - 1].1, own(to_t));
            }
        }
        for (t, s) in shift.iter().enumerate() {
            let Some((delta, _)) = *s else { continue };
            if delta.iter().all(|v| v.abs() < 1e-9) {
                continue;
            }
            let p = &poses[t];
            let l1 = norm(sub(p[leg.knee], p[leg.hip]));
            let l2 = norm(sub(p[leg.ankle], p[leg.knee]));
            if l1 < 1e-6 || l2 < 1e-6 {
                continue;
            }
            let a = p[leg.ankle];
            let goal = [a[0] as f64 + delta[0], a[1] as f64 + delta[1], a[2] as f64 + delta[2]];
            let (knee, ankle) = two_bone(p[leg.hip], p[leg.knee], goal, l1, l2);
            report.frames_moved += 1;
            let toe = [0, 1, 2].map(|i| p[leg.toe][i] as f64 + ankle[i] - a[i] as f64);
            moved[t][leg.knee] = knee.map(|v| v as f32);
            moved[t][leg.ankle] = ankle.map(|v| v as f32);
            moved[t][leg.toe] = toe.map(|v| v as f32);
        }
    }
    (moved, report)
}

/// Holds planted feet still in a motion's joint positions (the pose-level [`lock_feet`]): for
/// the shown motion, a rigid skeleton that stays rigid (thigh, shin and foot keep their lengths).
/// A foot counts as planted where its toe is below the height in `contact` (the motion the rows'
/// own lock planted, so that a rigid fit which lowers or raises a toe does not merge or split
/// the contact runs; pass `poses` itself to detect them on the poses).
pub fn lock_feet_on_poses(
    poses: &mut [Pose],
    contact: &[Pose],
    keep: &[JointTarget],
    opts: &FootLock,
) -> Result<FootLockReport> {
    check(opts)?;
    let (moved, report) = lock_poses(poses, contact, keep, opts);
    poses.copy_from_slice(&moved);
    Ok(report)
}

fn check(opts: &FootLock) -> Result<()> {
    if !(opts.height.is_finite() && opts.height > 0.0) || opts.blend > 1000 {
        return Err(MotionError::invalid(
            "foot lock",
            format!("height {} must be positive and blend {} at most 1000 frames", opts.height, opts.blend),
        ));
    }
    Ok(())
}

/// Holds planted feet still in `rows` (denormalised features); see the module doc. `keep` are
/// the hint's targets, whose legs are not moved near their frames. Errors on non-finite settings;
/// rows of fewer than two frames are left as they are.
pub fn lock_feet(rows: &mut [FeatureRow], keep: &[JointTarget], opts: &FootLock) -> Result<FootLockReport> {
    check(opts)?;
    let n = rows.len();
    if n < 2 {
        return Ok(FootLockReport::default());
    }
    let poses: Vec<Pose> = recover_joints(rows);
    let theta = headings(rows);
    let (moved, report) = lock_poses(&poses, &poses, keep, opts);
    for leg in &LEGS {
        for (s, e) in runs_of(&poses.iter().map(|p| p[leg.toe][1] < opts.height).collect::<Vec<_>>(), opts.min_run) {
            let (lo, hi) = (s.saturating_sub(opts.blend), (e + opts.blend).min(n - 1));
            if !keep.iter().any(|k| (lo..=hi).contains(&k.frame) && [leg.knee, leg.ankle, leg.toe].contains(&k.joint)) {
                // On the floor over the stances, off it over the steps between them.
                for (t, row) in rows.iter_mut().enumerate().take(e + 1).skip(s) {
                    let planted = moved[t][leg.toe][1] < opts.height;
                    for &c in &leg.contacts {
                        row[CONTACTS.start + c] = if planted { 1.0 } else { 0.0 };
                    }
                }
            }
        }
    }
    // Write the moved joints back: root-relative in the facing frame, as the features store them.
    for t in 0..n {
        let root = poses[t][0];
        for leg in &LEGS {
            for j in [leg.knee, leg.ankle, leg.toe] {
                if moved[t][j] == poses[t][j] {
                    continue;
                }
                let rel = [(moved[t][j][0] - root[0]) as f64, moved[t][j][1] as f64, (moved[t][j][2] - root[2]) as f64];
                let r = yaw_rotate(theta[t], rel);
                let c = RIC.start + 3 * (j - 1);
                rows[t][c..c + 3].copy_from_slice(&r.map(|v| v as f32));
            }
        }
    }
    // Local velocities of the moved joints (row t: the step to frame t+1, in frame t's facing).
    for t in 0..n - 1 {
        for leg in &LEGS {
            for j in [leg.knee, leg.ankle, leg.toe] {
                if moved[t][j] == poses[t][j] && moved[t + 1][j] == poses[t + 1][j] {
                    continue;
                }
                let v = yaw_rotate(theta[t], sub(moved[t + 1][j], moved[t][j]));
                let c = LOCAL_VEL.start + 3 * j;
                rows[t][c..c + 3].copy_from_slice(&v.map(|x| x as f32));
            }
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::FEATURE_DIM;

    /// A figure standing at the origin, turning by `yaw` per frame, whose left foot slides 2 cm
    /// per frame sideways on the floor for frames 10..30 and is lifted (0.2 m) elsewhere; the
    /// right foot stands on the floor.
    fn sliding_left_foot(n: usize, yaw: f32) -> Vec<FeatureRow> {
        (0..n)
            .map(|t| {
                let mut r = [0f32; FEATURE_DIM];
                r[0] = yaw;
                r[3] = 0.9;
                let slide = if (10..30).contains(&t) { 0.02 * (t as f32 - 10.0) } else { 0.0 };
                let lift = if (10..30).contains(&t) { 0.0 } else { 0.2 };
                let mut set = |j: usize, p: [f32; 3]| {
                    let c = RIC.start + 3 * (j - 1);
                    r[c..c + 3].copy_from_slice(&p);
                };
                set(1, [0.1, 0.9, 0.0]);
                set(2, [-0.1, 0.9, 0.0]);
                set(4, [0.1 + slide * 0.5, 0.5 + lift * 0.5, 0.15]);
                set(5, [-0.1, 0.5, 0.15]);
                set(7, [0.1 + slide, 0.1 + lift, 0.0]);
                set(8, [-0.1, 0.1, 0.0]);
                set(10, [0.1 + slide, 0.02 + lift, 0.12]);
                set(11, [-0.1, 0.02, 0.12]);
                for j in [3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21] {
                    set(j, [0.0, 1.0 + 0.02 * j as f32, 0.0]);
                }
                r
            })
            .collect()
    }

    fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }
    fn planar(a: [f32; 3], b: [f32; 3]) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }

    #[test]
    fn a_sliding_planted_foot_is_held_still_with_its_bone_lengths() {
        let mut rows = sliding_left_foot(40, 0.02);
        let before = recover_joints(&rows);
        assert!(planar(before[29][10], before[10][10]) > 0.3, "the fixture slides");
        let r = lock_feet(&mut rows, &[], &FootLock::default()).unwrap();
        let after = recover_joints(&rows);
        assert_eq!(r.runs, 2, "{r:?}"); // the left foot's slide and the right foot's stand
                                        // The planted toe stays within 1 mm of one point over the run.
        for t in 10..30 {
            assert!(planar(after[t][10], after[10][10]) < 1e-3, "frame {t}: {:?} vs {:?}", after[t][10], after[10][10]);
            // Thigh and shin keep their lengths.
            for (a, b) in [(1, 4), (4, 7)] {
                let (l0, l1) = (dist(before[t][a], before[t][b]), dist(after[t][a], after[t][b]));
                assert!((l0 - l1).abs() < 1e-3, "frame {t} bone {a}-{b}: {l0} -> {l1}");
            }
            // Heights are kept.
            assert!((after[t][10][1] - before[t][10][1]).abs() < 1e-4);
        }
        // The rest of the body does not move; the right foot, which turns with the body while
        // it stands on the floor, is held still too.
        for t in 0..40 {
            for j in [0, 1, 2, 3, 9, 15, 20, 21] {
                assert!(dist(after[t][j], before[t][j]) < 1e-4, "frame {t} joint {j}");
            }
            assert!(planar(after[t][11], after[0][11]) < 1e-3, "frame {t}: right toe {:?}", after[t][11]);
        }
        assert!(planar(before[39][11], before[0][11]) > 0.05, "the fixture's right toe turns with the body");
        // Far from the run (beyond the blend), the lifted foot is untouched.
        for t in (0..6).chain(34..40) {
            assert!(dist(after[t][10], before[t][10]) < 1e-5, "frame {t}");
        }
        // The contact channels say planted over the run, and local velocity follows the pin.
        assert!(rows[15][CONTACTS.start] == 1.0 && rows[15][CONTACTS.start + 1] == 1.0);
        let c = LOCAL_VEL.start + 3 * 10;
        assert!(rows[15][c].abs() < 1e-3 && rows[15][c + 2].abs() < 1e-3, "{:?}", &rows[15][c..c + 3]);
    }

    #[test]
    fn the_pose_level_lock_moves_joints_as_the_rows_lock_does() {
        let mut rows = sliding_left_foot(40, 0.02);
        let mut poses = recover_joints(&rows);
        let on_rows = lock_feet(&mut rows, &[], &FootLock::default()).unwrap();
        let contact = poses.clone();
        let on_poses = lock_feet_on_poses(&mut poses, &contact, &[], &FootLock::default()).unwrap();
        assert_eq!(on_rows, on_poses);
        let locked = recover_joints(&rows);
        for (a, b) in poses.iter().zip(&locked) {
            for j in 0..crate::NUM_JOINTS {
                assert!(planar(a[j], b[j]) < 1e-4 && (a[j][1] - b[j][1]).abs() < 1e-4, "joint {j}");
            }
        }
        assert!(
            lock_feet_on_poses(&mut poses, &contact, &[], &FootLock { height: -1.0, ..FootLock::default() }).is_err()
        );
    }

    #[test]
    fn a_hinted_leg_is_not_moved_and_settings_are_checked() {
        let mut rows = sliding_left_foot(40, 0.01);
        let before = rows.clone();
        let p = recover_joints(&rows)[20][10];
        let r = lock_feet(&mut rows, &[JointTarget::at(20, 10, p)], &FootLock::default()).unwrap();
        assert_eq!(r.kept_for_hints, 1, "{r:?}");
        let c = RIC.start + 3 * 9;
        for t in 0..40 {
            assert_eq!(&rows[t][c..c + 3], &before[t][c..c + 3], "frame {t}");
        }
        assert!(lock_feet(&mut rows, &[], &FootLock { height: f32::NAN, ..Default::default() }).is_err());
        assert_eq!(lock_feet(&mut rows[..1], &[], &FootLock::default()).unwrap(), FootLockReport::default());
    }

    #[test]
    fn feet_in_the_air_and_out_of_reach_shifts() {
        // Every frame lifted: nothing is planted, nothing moves.
        let mut rows: Vec<FeatureRow> = sliding_left_foot(40, 0.01).into_iter().take(10).collect();
        let c = RIC.start + 3 * 10;
        for r in rows.iter_mut() {
            r[c + 1] = 0.3;
            r[RIC.start + 3 * 11 + 1] = 0.3;
        }
        let before = rows.clone();
        let r = lock_feet(&mut rows, &[], &FootLock::default()).unwrap();
        assert_eq!(r.runs, 0);
        assert_eq!(rows, before);
        // A 3 m slide of ankle and toe alone (the shin stretched) cannot be held by the leg on
        // any one point: its stances are cut or scaled down, and the thigh keeps its length.
        let mut rows = sliding_left_foot(40, 0.01);
        for (t, r) in rows.iter_mut().enumerate().take(30).skip(10) {
            for j in [7, 10] {
                r[RIC.start + 3 * (j - 1)] += 0.15 * (t as f32 - 10.0);
            }
        }
        let before = recover_joints(&rows);
        let r = lock_feet(&mut rows, &[], &FootLock::default()).unwrap();
        assert!(r.stances_cut + r.shortened > 0, "{r:?}");
        let after = recover_joints(&rows);
        for t in 10..30 {
            let (l0, l1) = (dist(before[t][4], before[t][1]), dist(after[t][4], after[t][1]));
            assert!((l0 - l1).abs() < 1e-3, "frame {t}");
            assert!(after[t].iter().flatten().all(|v| v.is_finite()));
        }
    }

    /// A figure whose root travels `speed` metres a frame while the left toe stays on the floor
    /// under the hip over frames `on` (in the root's frame the leg does not move, so in the world
    /// the toe slides with the body); the right foot is in the air throughout.
    fn travelling_with_left_toe_down(n: usize, speed: f32, on: std::ops::Range<usize>) -> Vec<FeatureRow> {
        let mut rows = sliding_left_foot(n, 0.0);
        for (t, r) in rows.iter_mut().enumerate() {
            let on_floor = on.contains(&t);
            r[2] = speed;
            for (j, y) in [(4, 0.5), (7, 0.1), (10, 0.02)] {
                let c = RIC.start + 3 * (j - 1);
                r[c + 1] = y + if on_floor { 0.0 } else { 0.2 };
                r[c + 2] = if j == 4 {
                    0.15
                } else if j == 10 {
                    0.12
                } else {
                    0.0
                };
                r[c] = 0.1;
            }
            for j in [5, 8, 11] {
                r[RIC.start + 3 * (j - 1) + 1] += 0.3;
            }
        }
        rows
    }

    #[test]
    fn a_straight_leg_just_before_touch_down_does_not_make_the_stance_slide() {
        // 0.6 m/s with the toe down for frames 10-13 (held on one point), and on frame 9 the leg
        // straight, its ankle ahead of the hip on the way down: that frame's blend towards the pin
        // cannot be reached. It stays as it was, and the stance is still held.
        let mut rows = travelling_with_left_toe_down(30, 0.03, 10..14);
        let (hip, ankle) = ([0.1f32, 0.9, 0.0], [0.1f32, 0.15, 0.35]);
        let knee = [0, 1, 2].map(|i| (hip[i] + ankle[i]) / 2.0);
        for (j, p) in [(4, knee), (7, ankle), (10, [ankle[0], ankle[1] - 0.08, ankle[2] + 0.12])] {
            rows[9][RIC.start + 3 * (j - 1)..RIC.start + 3 * j].copy_from_slice(&p);
        }
        let before = recover_joints(&rows);
        let r = lock_feet(&mut rows, &[], &FootLock::default()).unwrap();
        let after = recover_joints(&rows);
        assert!(r.shortened == 0 && r.stances_cut == 0, "{r:?}");
        for t in 10..13 {
            let moved = planar(after[t][10], after[t + 1][10]);
            assert!(moved < 1e-3, "frame {t}: the planted toe moved {moved} m (0.03 before)");
        }
        for j in [4, 7, 10] {
            assert!(dist(before[9][j], after[9][j]) < 1e-6, "joint {j} of the straight leg moved");
        }
    }

    #[test]
    fn a_jog_whose_toe_drags_gets_a_shorter_contact_instead_of_a_slide() {
        // 2.4 m/s (12 cm a frame) with the toe down for 9 frames: the hips travel 1.08 m, too
        // short a run to split into two stances and a step, more than the leg holds on one point.
        let mut rows = travelling_with_left_toe_down(30, 0.12, 10..19);
        let before = recover_joints(&rows);
        let r = lock_feet(&mut rows, &[], &FootLock::default()).unwrap();
        let after = recover_joints(&rows);
        assert!(r.stances_cut == 1 && r.shortened == 0 && r.steps_added == 0, "{r:?}");
        let (mut planted, mut pinned_at) = (0, None::<[f32; 3]>);
        for t in 10..19 {
            let toe = after[t][10];
            if toe[1] < 0.05 {
                // On the floor it stands on one point, at the height the model gave it.
                planted += 1;
                let p = *pinned_at.get_or_insert(toe);
                assert!(planar(p, toe) < 1e-3, "frame {t}: the planted toe moved {} m", planar(p, toe));
                assert!((toe[1] - before[t][10][1]).abs() < 1e-4, "frame {t}");
            }
            for (i, j) in [(1, 4), (4, 7)] {
                let (l0, l1) = (dist(before[t][i], before[t][j]), dist(after[t][i], after[t][j]));
                assert!((l0 - l1).abs() < 1e-3, "frame {t} bone {i}-{j}: {l0} -> {l1}");
            }
        }
        // A contact of 2 to 8 frames (0.1-0.4 s, a runner's), one stretch, in the middle.
        assert!((2..9).contains(&planted), "{planted} of 9 frames planted");
        for (t, row) in rows.iter().enumerate().take(19).skip(10) {
            assert_eq!(row[CONTACTS.start + 1] == 1.0, after[t][10][1] < 0.05, "frame {t}");
        }
        // Before the change the whole run was scaled down and slid; the report says neither.
        assert!((r.kept_fraction_sum - r.runs as f64).abs() < 1e-9, "{r:?}");
    }

    #[test]
    fn a_toe_on_the_floor_while_the_body_travels_steps_instead_of_sliding() {
        // The body travels 5 cm per frame (1 m/s, 2 m in all) over 40 frames while the left toe
        // stays on the floor under the hip: a leg of 0.85 m reaches 0.3 m either way.
        let mut rows = travelling_with_left_toe_down(60, 0.05, 10..50);
        let before = recover_joints(&rows);
        let r = lock_feet(&mut rows, &[], &FootLock::default()).unwrap();
        let after = recover_joints(&rows);
        assert!(r.steps_added >= 2, "{r:?}");
        // Where the toe is on the floor it stands (1 cm/frame at most, against 5 cm slid).
        let mut stepped = 0;
        for t in 10..49 {
            let (a, b) = (after[t][10], after[t + 1][10]);
            if a[1] < 0.05 && b[1] < 0.05 {
                assert!(planar(a, b) < 0.01, "frame {t}: {a:?} -> {b:?}");
            } else {
                stepped += 1;
            }
            // Thigh and shin keep their lengths on the stances and the steps alike.
            for (i, j) in [(1, 4), (4, 7)] {
                let (l0, l1) = (dist(before[t][i], before[t][j]), dist(after[t][i], after[t][j]));
                assert!((l0 - l1).abs() < 1e-3, "frame {t} bone {i}-{j}: {l0} -> {l1}");
            }
        }
        assert!(stepped >= 2 * STEP_FRAMES, "{stepped} frames off the floor");
        // The contact channels say what the toe does.
        for (t, row) in rows.iter().enumerate().take(50).skip(10) {
            assert_eq!(row[CONTACTS.start + 1] == 1.0, after[t][10][1] < 0.05, "frame {t}");
        }
    }
}
