//! Root warping: a motion's own gait carried along another floor path.
//!
//! The baseline that needs no learning for a sketched path: generate a walk from text, then move
//! its root onto the path. Because the 263-d feature stores everything but the root track
//! relative to the root's facing frame, only the root channels change:
//! 1. **Retime by arc length.** Target frame t shows the source at the time τ(t) where the
//!    source's own root has covered the distance the path covers by t, so a planted foot stays
//!    planted (the body advances exactly as far as its legs carry it). Where the path stops, τ
//!    stops; where the path runs past the end of the source's walk, the walk goes on with its
//!    last gait cycle repeated (found by [`gait_cycle`]: the latest frame that an earlier one
//!    matches, joined with a short blend), so a short walk still steps to the path's end. Only a
//!    source without a repeatable cycle (one that stops, or never repeats a pose) holds its last
//!    pose while the root goes on alone (reported as `glide_frames`).
//! 2. **Turn with the path.** The facing keeps its offset to the source's direction of travel
//!    (a walk backwards stays backwards), measured against the path's tangent instead.
//! 3. The body-relative channels (root height, `ric`, rotations, local velocities, contacts) are
//!    the source's at τ(t), interpolated linearly between frames (contacts: the nearer frame).

use crate::constraints::yaw_rotate;
use crate::features::{headings, recover_joints, yaw_inv_rotate, FeatureRow, CONTACTS};
use crate::{MotionError, Result};

/// What [`warp_onto_path`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct PathWarp {
    /// The warped rows, one per path frame.
    pub rows: Vec<FeatureRow>,
    /// Source time of every target frame (in source frames).
    pub source_time: Vec<f64>,
    /// Frames where the path had run past the end of the source's walk (the root moves on while
    /// the pose is held): 0 when the source walks far enough or its gait cycle could be repeated.
    pub glide_frames: usize,
    /// The repeated gait cycle, where the path needed more walk than the source has: its length
    /// in source frames and how many target frames show a repetition of it.
    pub cycle: Option<GaitCycle>,
}

/// A gait cycle [`warp_onto_path`] repeated past the end of its source.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaitCycle {
    /// Last source frame played before the first repetition (later frames, where a walk slows
    /// down or stops, are left out).
    pub end: usize,
    /// Source frames in one cycle: after frame `end` the source goes on from `end + 1 - period`.
    pub period: usize,
    /// Root distance one cycle covers, metres.
    pub length: f64,
    /// Target frames that show a repetition (source time past `end`).
    pub repeated_frames: usize,
}

/// Shortest gait cycle looked for, frames (0.6 s at 20 fps: longer than one step, so a cycle
/// is two steps and left and right stay in turn).
const MIN_CYCLE: usize = 12;
/// Longest gait cycle looked for, frames (2.5 s: a slow walk's two steps).
const MAX_CYCLE: usize = 50;
/// Within a cycle, no stretch of this many frames may cover less than [`MIN_STRETCH_PACE`]
/// times the cycle's mean pace: a cycle that holds a stop is no gait.
const STRETCH: usize = 2;
const MIN_STRETCH_PACE: f64 = 0.25;
/// Frames compared on each side of a candidate seam.
const SEAM_WINDOW: usize = 3;
/// A seam whose body-relative joint positions differ by more than this (RMS, metres) is no
/// cycle: the pose would jump.
const MAX_SEAM_RMS: f64 = 0.06;
/// A cycle must carry the root at least this far (metres) to be walked again.
const MIN_CYCLE_LENGTH: f64 = 0.2;
/// A cycle is repeated only where the path asks for at most this many times its pace (a wave
/// that drifts a little is no walk to play at ten times its speed).
const MAX_CYCLE_PACE: f64 = 3.0;
/// Frames over which the seam's offset is blended away.
const SEAM_BLEND: usize = 4;
/// At most this many repetitions of the cycle (a bound on the work for an absurd path).
const MAX_REPEATS: usize = 400;

/// Half-window (frames) of the tangent and travel-direction estimates.
const TANGENT_HALF_WINDOW: usize = 4;
/// Frames over which the figure turns from the representation's initial facing (+Z) into a
/// path that sets off in another direction.
const TURN_IN: usize = 10;
/// Below this speed (m per frame over the window) a path or a source is standing: its direction
/// is held from the last moving frame.
const STANDING: f64 = 0.004;

fn angle_of(d: [f64; 2]) -> f64 {
    d[0].atan2(d[1])
}

/// Direction of travel (planar angle of the displacement over ±window frames) per frame, held
/// through standing stretches; `None` where the track never moves.
fn travel_angles(track: &[[f64; 2]]) -> Option<Vec<f64>> {
    let n = track.len();
    let mut out: Vec<Option<f64>> = Vec::with_capacity(n);
    for t in 0..n {
        let (a, b) = (t.saturating_sub(TANGENT_HALF_WINDOW), (t + TANGENT_HALF_WINDOW).min(n - 1));
        let d = [track[b][0] - track[a][0], track[b][1] - track[a][1]];
        let moving = (d[0].hypot(d[1]) / (b - a).max(1) as f64) > STANDING;
        out.push(moving.then(|| angle_of(d)));
    }
    let first = out.iter().flatten().next().copied()?;
    let mut last = first;
    let mut held = Vec::with_capacity(n);
    for a in out {
        if let Some(a) = a {
            last = a;
        }
        held.push(last);
    }
    Some(unwrap(held))
}

/// Removes 2π jumps from a sequence of angles.
fn unwrap(mut a: Vec<f64>) -> Vec<f64> {
    use std::f64::consts::{PI, TAU};
    for t in 1..a.len() {
        let mut d = a[t] - a[t - 1];
        while d > PI {
            d -= TAU;
        }
        while d < -PI {
            d += TAU;
        }
        a[t] = a[t - 1] + d;
    }
    a
}

fn cumulative_length(track: &[[f64; 2]]) -> Vec<f64> {
    let mut s = vec![0.0; track.len()];
    for t in 1..track.len() {
        s[t] = s[t - 1] + (track[t][0] - track[t - 1][0]).hypot(track[t][1] - track[t - 1][1]);
    }
    s
}

/// The source frame (fractional) where the cumulative length `s` first reaches `target`.
fn time_at_length(s: &[f64], target: f64) -> f64 {
    let k = s.partition_point(|&v| v < target);
    if k == 0 {
        return 0.0;
    }
    if k >= s.len() {
        return (s.len() - 1) as f64;
    }
    let (a, b) = (s[k - 1], s[k]);
    (k - 1) as f64 + if b > a { (target - a) / (b - a) } else { 0.0 }
}

/// A repeatable gait cycle of `rows`: the frames `end + 1 - period ..= end`, after whose last
/// the motion can go on from the cycle's first because frame `end - period` matches frame `end`
/// in the body-relative joint positions (RMS over [`SEAM_WINDOW`] frames on each side, at most
/// [`MAX_SEAM_RMS`]). The latest `end` with such a cycle wins, so a walk that slows down or stops
/// at its end repeats its last cycle at pace; a cycle lasts [`MIN_CYCLE`] to [`MAX_CYCLE`]
/// frames, carries the root at least [`MIN_CYCLE_LENGTH`] and at `min_speed` metres per frame or
/// more, and holds no stop ([`STRETCH`]). `None` without one.
pub fn gait_cycle(rows: &[FeatureRow], min_speed: f64) -> Option<GaitSeam> {
    let n = rows.len();
    let ric = crate::features::RIC;
    let seam = |end: usize, p: usize| -> f64 {
        let mut sum = 0.0;
        for k in 0..SEAM_WINDOW {
            let (a, b) = (&rows[end - k], &rows[end - p - k]);
            for c in ric.clone() {
                sum += ((a[c] - b[c]) as f64).powi(2);
            }
        }
        (sum / (SEAM_WINDOW * ric.len()) as f64).sqrt()
    };
    let track: Vec<[f64; 2]> = recover_joints(rows).iter().map(|q| [q[0][0] as f64, q[0][2] as f64]).collect();
    let len = cumulative_length(&track);
    for end in (n / 2..n).rev() {
        let mut best: Option<GaitSeam> = None;
        for period in MIN_CYCLE..(end + 1).saturating_sub(SEAM_WINDOW).min(MAX_CYCLE + 1) {
            let length = len[end] - len[end - period];
            if length < MIN_CYCLE_LENGTH || length < min_speed * period as f64 {
                continue;
            }
            let pace = length / period as f64;
            let stops = (end - period..=end - STRETCH)
                .any(|a| len[a + STRETCH] - len[a] < MIN_STRETCH_PACE * pace * STRETCH as f64);
            if stops {
                continue;
            }
            let rms = seam(end, period);
            if rms <= MAX_SEAM_RMS && best.is_none_or(|b| rms < b.seam_rms) {
                best = Some(GaitSeam { end, period, length, seam_rms: rms });
            }
        }
        if best.is_some() {
            return best;
        }
    }
    None
}

/// Where [`gait_cycle`] found a cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaitSeam {
    /// Last source frame before the cycle repeats (frames after it are not used).
    pub end: usize,
    /// Frames in the cycle.
    pub period: usize,
    /// Root distance one cycle covers, metres.
    pub length: f64,
    /// Body-relative joint-position RMS across the seam, metres.
    pub seam_rms: f64,
}

/// `rows` up to the seam's end with its gait cycle appended until the root has covered `needed`
/// metres (or [`MAX_REPEATS`] times); each repetition starts with the seam's offset (frame
/// `end` against frame `end - period`) blended away over [`SEAM_BLEND`] frames.
fn repeat_cycle(rows: &[FeatureRow], c: &GaitSeam, have: f64, needed: f64) -> Vec<FeatureRow> {
    let (end, period) = (c.end, c.period);
    let repeats = (((needed - have) / c.length).ceil().max(1.0) as usize).min(MAX_REPEATS);
    let (last, before) = (&rows[end], &rows[end - period]);
    let mut out = rows[..=end].to_vec();
    out.reserve(repeats * period);
    for _ in 0..repeats {
        for k in 0..period {
            let mut r = rows[end + 1 - period + k];
            let w = 1.0 - (k + 1) as f32 / (SEAM_BLEND + 1) as f32;
            if w > 0.0 {
                for c in crate::features::ROOT_Y.start..CONTACTS.start {
                    r[c] += w * (last[c] - before[c]);
                }
            }
            out.push(r);
        }
    }
    out
}

/// Carries the gait of `rows` (denormalised features of a motion that travels, e.g. a walk from
/// text) along `path`: one floor position (x, z), metres, per target frame, in the frame the
/// rows are recovered in (the path's first point is where the root starts; the representation
/// puts it at the origin, so a path is taken relative to its first point). See the module doc.
pub fn warp_onto_path(rows: &[FeatureRow], path: &[[f32; 2]]) -> Result<PathWarp> {
    let n = rows.len();
    if n < 2 || path.len() < 2 {
        return Err(MotionError::invalid(
            "path warp",
            format!("needs at least 2 source rows and 2 path frames (got {n} and {})", path.len()),
        ));
    }
    if path.len() > 100_000 {
        return Err(MotionError::invalid(
            "path warp",
            format!("a path of {} frames is too long (at most 100,000)", path.len()),
        ));
    }
    if let Some(t) = path.iter().position(|p| !(p[0].is_finite() && p[1].is_finite())) {
        return Err(MotionError::invalid("path warp", format!("path point {t} is not finite")));
    }
    let root_track = |rows: &[FeatureRow]| -> Vec<[f64; 2]> {
        recover_joints(rows).iter().map(|p| [p[0][0] as f64, p[0][2] as f64]).collect()
    };
    let p0 = path[0];
    let track: Vec<[f64; 2]> = path.iter().map(|p| [(p[0] - p0[0]) as f64, (p[1] - p0[1]) as f64]).collect();
    let m = track.len();
    let len = cumulative_length(&track);
    let needed = *len.last().expect("m >= 2");

    let mut src_track = root_track(rows);
    let mut src_len = cumulative_length(&src_track);
    // A path longer than the source's walk: the walk goes on with its last gait cycle.
    let mut cycle = None;
    let extended;
    let rows = if needed > src_len[n - 1] + 1e-9 {
        match gait_cycle(rows, needed / (m - 1) as f64 / MAX_CYCLE_PACE) {
            Some(seam) => {
                extended = repeat_cycle(rows, &seam, src_len[seam.end], needed);
                src_track = root_track(&extended);
                src_len = cumulative_length(&src_track);
                cycle = Some(GaitCycle { end: seam.end, period: seam.period, length: seam.length, repeated_frames: 0 });
                &extended[..]
            }
            None => rows,
        }
    } else {
        rows
    };
    let n = rows.len();
    let src_travel = travel_angles(&src_track).ok_or_else(|| {
        MotionError::invalid("path warp", "the source motion does not travel: there is no gait to carry along a path")
    })?;
    let theta = headings(rows);
    // Facing angle of the source (planar angle of local +Z in the global frame is −2θ).
    let src_face: Vec<f64> = unwrap(
        theta
            .iter()
            .map(|&h| {
                let f = yaw_inv_rotate(h, [0.0, 0.0, 1.0]);
                angle_of([f[0], f[2]])
            })
            .collect(),
    );

    // A path that never moves keeps the source's first direction of travel.
    let tgt_travel = travel_angles(&track).unwrap_or_else(|| vec![src_travel[0]; m]);
    let total = *src_len.last().expect("n >= 2");
    let mut source_time = Vec::with_capacity(m);
    let mut glide_frames = 0;
    for &l in &len {
        if l > total + 1e-9 {
            glide_frames += 1;
        }
        source_time.push(time_at_length(&src_len, l));
    }
    if let Some(c) = cycle.as_mut() {
        c.repeated_frames = source_time.iter().filter(|&&tau| tau > c.end as f64).count();
    }

    // Resample the body-relative channels at τ(t).
    let at = |tau: f64| -> FeatureRow {
        let k = (tau.floor() as usize).min(n - 1);
        let k1 = (k + 1).min(n - 1);
        let w = (tau - k as f64) as f32;
        let mut r = [0f32; crate::features::FEATURE_DIM];
        for (c, v) in r.iter_mut().enumerate() {
            *v = if CONTACTS.contains(&c) {
                if w < 0.5 {
                    rows[k][c]
                } else {
                    rows[k1][c]
                }
            } else {
                rows[k][c] * (1.0 - w) + rows[k1][c] * w
            };
        }
        r
    };
    let lerp = |v: &[f64], tau: f64| {
        let k = (tau.floor() as usize).min(v.len() - 1);
        let k1 = (k + 1).min(v.len() - 1);
        v[k] + (v[k1] - v[k]) * (tau - k as f64)
    };
    let mut out: Vec<FeatureRow> = source_time.iter().map(|&tau| at(tau)).collect();
    // Facing: the source's offset between facing and travel, against the path's tangent.
    let face: Vec<f64> =
        (0..m).map(|t| tgt_travel[t] + (lerp(&src_face, source_time[t]) - lerp(&src_travel, source_time[t]))).collect();
    let face = unwrap(face);
    // Back to the representation's half-angle headings θ = −angle / 2. The representation
    // starts every motion facing +Z (θ_0 = 0): where the path sets off in another direction the
    // figure turns into it over the first TURN_IN frames.
    let th: Vec<f64> = face.iter().map(|a| -a / 2.0).collect();
    let base = th[0];
    let th: Vec<f64> =
        th.iter().enumerate().map(|(t, h)| h - base * (1.0 - t as f64 / TURN_IN as f64).max(0.0)).collect();
    for t in 0..m {
        if t + 1 < m {
            out[t][0] = (th[t + 1] - th[t]) as f32;
            let d = [track[t + 1][0] - track[t][0], 0.0, track[t + 1][1] - track[t][1]];
            let v = yaw_rotate(th[t + 1], d);
            out[t][1] = v[0] as f32;
            out[t][2] = v[2] as f32;
        } else {
            out[t][0] = 0.0;
            out[t][1] = out[t.saturating_sub(1)][1];
            out[t][2] = out[t.saturating_sub(1)][2];
        }
    }
    Ok(PathWarp { rows: out, source_time, glide_frames, cycle })
}

/// A floor path with one (x, z) per frame from sparse points `(frame, x, z)` (as the page's
/// sketch and a hint file give them): linear between points, held before the first and after
/// the last. Points at or past `frames` are ignored; `None` without a point inside.
pub fn dense_path(points: &[(usize, f32, f32)], frames: usize) -> Option<Vec<[f32; 2]>> {
    let mut pts: Vec<(usize, f32, f32)> = points.iter().copied().filter(|p| p.0 < frames).collect();
    pts.sort_by_key(|p| p.0);
    pts.dedup_by_key(|p| p.0);
    let (first, last) = (*pts.first()?, *pts.last()?);
    Some(
        (0..frames)
            .map(|t| {
                if t <= first.0 {
                    return [first.1, first.2];
                }
                if t >= last.0 {
                    return [last.1, last.2];
                }
                let k = pts.partition_point(|p| p.0 <= t);
                let (a, b) = (pts[k - 1], pts[k]);
                let w = (t - a.0) as f32 / (b.0 - a.0) as f32;
                [a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2)]
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{FEATURE_DIM, RIC};
    use crate::NUM_JOINTS;

    /// A straight walk along local +Z at `speed` m/frame with a swinging joint 1 (a "foot").
    fn walk(n: usize, speed: f32) -> Vec<FeatureRow> {
        (0..n)
            .map(|t| {
                let mut r = [0f32; FEATURE_DIM];
                r[2] = speed;
                r[3] = 0.95;
                for j in 1..NUM_JOINTS {
                    let c = RIC.start + 3 * (j - 1);
                    r[c] = 0.1;
                    r[c + 1] = 0.5;
                    r[c + 2] = 0.2 * (t as f32 * 0.3).sin();
                }
                r
            })
            .collect()
    }

    fn root(rows: &[FeatureRow]) -> Vec<[f32; 2]> {
        recover_joints(rows).iter().map(|p| [p[0][0], p[0][2]]).collect()
    }

    #[test]
    fn a_walk_follows_an_arc_at_its_own_pace() {
        let rows = walk(120, 0.06);
        // A quarter circle of radius 3 m, 1.2 m/s (0.06 m per frame), starting along +Z.
        let r = 3.0f32;
        let path: Vec<[f32; 2]> = (0..120)
            .map(|t| {
                let s = 0.06 * t as f32;
                [r - r * (s / r).cos(), r * (s / r).sin()]
            })
            .collect();
        let w = warp_onto_path(&rows, &path).unwrap();
        assert_eq!(w.rows.len(), 120);
        assert_eq!(w.glide_frames, 0);
        for (t, (a, b)) in root(&w.rows).iter().zip(&path).enumerate() {
            assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 1e-3, "frame {t}: {a:?} vs {b:?}");
        }
        // Same pace: source time ≈ target time; the swing is the source's.
        assert!(w.source_time.iter().enumerate().all(|(t, &tau)| (tau - t as f64).abs() < 0.05));
        // The facing turns with the tangent: 7.1 m along a radius-3 arc turn it by 2.38 rad.
        let th = headings(&w.rows);
        let turned = -2.0 * th[119];
        assert!((turned - 0.06 * 119.0 / 3.0).abs() < 0.15, "turned {turned}");
    }

    #[test]
    fn a_faster_path_retimes_and_a_stop_freezes_the_gait() {
        let rows = walk(120, 0.03);
        // Twice the source's pace for 60 frames, then standing.
        let path: Vec<[f32; 2]> = (0..120).map(|t| [0.0, 0.06 * t.min(59) as f32]).collect();
        let w = warp_onto_path(&rows, &path).unwrap();
        assert!((w.source_time[30] - 60.0).abs() < 0.1, "{}", w.source_time[30]);
        assert!((w.source_time[100] - w.source_time[60]).abs() < 1e-9);
        assert_eq!(w.glide_frames, 0);
        assert_eq!(w.cycle, None, "the source walks far enough: nothing repeated");
    }

    #[test]
    fn a_walk_too_short_for_its_path_repeats_its_gait_cycle() {
        // Three times the source's whole length.
        let rows = walk(120, 0.03);
        let far: Vec<[f32; 2]> = (0..120).map(|t| [0.0, 0.09 * t as f32]).collect();
        let w = warp_onto_path(&rows, &far).unwrap();
        assert_eq!(w.glide_frames, 0);
        let c = w.cycle.expect("the swing repeats every 2π/0.3 ≈ 21 frames");
        assert!([0, 1, 20].contains(&(c.period % 21)), "period {}", c.period);
        assert!(c.repeated_frames > 70, "{c:?}");
        // The path is met and the swing goes on past the source's end (it is not held).
        let root = root(&w.rows);
        assert!((root[119][1] - far[119][1]).abs() < 1e-3, "{:?}", root[119]);
        let swing: Vec<f32> = w.rows[80..].iter().map(|r| r[RIC.start + 2]).collect();
        let (lo, hi) = swing.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        assert!(hi - lo > 0.3, "the repeated frames swing: {lo}..{hi}");
        // The seam is blended: no frame-to-frame jump of the swing beyond the source's own.
        let own = rows.windows(2).map(|p| (p[1][RIC.start + 2] - p[0][RIC.start + 2]).abs()).fold(0f32, f32::max);
        let warped = w.rows.windows(2).map(|p| (p[1][RIC.start + 2] - p[0][RIC.start + 2]).abs()).fold(0f32, f32::max);
        assert!(warped < 3.5 * own + 1e-3, "largest step {warped} against the source's {own} at 3x the pace");
    }

    #[test]
    fn a_walk_that_stops_repeats_the_cycle_before_the_stop() {
        // Walks 80 frames, then stands still with the swing frozen for 40.
        let mut rows = walk(120, 0.03);
        let frozen = rows[79];
        for r in &mut rows[80..] {
            *r = frozen;
            r[2] = 0.0;
        }
        let far: Vec<[f32; 2]> = (0..120).map(|t| [0.0, 0.06 * t as f32]).collect();
        let w = warp_onto_path(&rows, &far).unwrap();
        assert_eq!(w.glide_frames, 0);
        let c = w.cycle.expect("a cycle before the stop");
        assert!(c.end <= 81, "the cycle ends where the walk still walks: {c:?}");
        assert!(c.repeated_frames > 0 && c.period <= 50, "{c:?}");
        // The path is walked at twice the source's pace, so the source's 80 walking frames last
        // 40 target frames: every later frame repeats the cycle instead of showing the stop.
        assert!(c.repeated_frames >= 120 - 45, "{c:?}");
    }

    #[test]
    fn a_source_that_never_repeats_a_pose_holds_it_and_says_so() {
        // The swing drifts instead of cycling: no earlier frame matches the last one.
        let mut rows = walk(120, 0.03);
        for (t, r) in rows.iter_mut().enumerate() {
            for j in 1..NUM_JOINTS {
                r[RIC.start + 3 * (j - 1) + 2] = 0.01 * t as f32;
            }
        }
        let far: Vec<[f32; 2]> = (0..120).map(|t| [0.0, 0.09 * t as f32]).collect();
        let w = warp_onto_path(&rows, &far).unwrap();
        assert_eq!(w.cycle, None);
        assert!(w.glide_frames > 70, "{}", w.glide_frames);
    }

    #[test]
    fn sparse_points_become_a_dense_path() {
        let d = dense_path(&[(8, 0.0, 0.8), (0, 0.0, 0.0), (4, 0.0, 0.4), (50, 9.0, 9.0)], 12).unwrap();
        assert_eq!(d.len(), 12);
        assert!((d[2][1] - 0.2).abs() < 1e-6 && (d[6][1] - 0.6).abs() < 1e-6);
        assert_eq!(d[11], [0.0, 0.8]);
        assert!(dense_path(&[(20, 1.0, 1.0)], 10).is_none());
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let still: Vec<FeatureRow> = walk(40, 0.0);
        let path: Vec<[f32; 2]> = (0..40).map(|t| [0.0, 0.05 * t as f32]).collect();
        assert!(warp_onto_path(&still, &path).unwrap_err().to_string().contains("does not travel"));
        assert!(warp_onto_path(&walk(40, 0.05), &[[0.0, 0.0]]).is_err());
        assert!(warp_onto_path(&walk(40, 0.05), &[[0.0, 0.0], [f32::NAN, 1.0]]).is_err());
    }
}
