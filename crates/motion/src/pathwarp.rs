//! Root warping: a motion's own gait carried along another floor path.
//!
//! The baseline that needs no learning for a sketched path: generate a walk from text, then move
//! its root onto the path. Because the 263-d feature stores everything but the root track
//! relative to the root's facing frame, only the root channels change:
//! 1. **Retime by arc length.** Target frame t shows the source at the time τ(t) where the
//!    source's own root has covered the distance the path covers by t, so a planted foot stays
//!    planted (the body advances exactly as far as its legs carry it). Where the path stops, τ
//!    stops; where the path runs past the end of the source's walk, the last pose is held and
//!    the root goes on alone (reported as `glide_frames`).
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
    /// the pose is held): 0 when the source walks far enough.
    pub glide_frames: usize,
}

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
    let src_track: Vec<[f64; 2]> = recover_joints(rows).iter().map(|p| [p[0][0] as f64, p[0][2] as f64]).collect();
    let src_len = cumulative_length(&src_track);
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

    let p0 = path[0];
    let track: Vec<[f64; 2]> = path.iter().map(|p| [(p[0] - p0[0]) as f64, (p[1] - p0[1]) as f64]).collect();
    let m = track.len();
    let len = cumulative_length(&track);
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
    Ok(PathWarp { rows: out, source_time, glide_frames })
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
        // Three times the source's whole length: the path outruns the walk.
        let far: Vec<[f32; 2]> = (0..120).map(|t| [0.0, 0.09 * t as f32]).collect();
        assert!(warp_onto_path(&rows, &far).unwrap().glide_frames > 70);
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
