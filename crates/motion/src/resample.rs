//! Time resampling: frame-rate conversion tables for the importers (which slerp local rotations
//! and lerp the root between the two source frames) and speed changes of joint-position motions.

use crate::quat::lerp;
use crate::skeleton::Pose;
use crate::{MotionError, Result};

/// The largest up-sampling ratio (`dst_fps / src_fps`, or `1 / speed`) accepted, so that a
/// declared rate can never make the output grow without bound.
pub const MAX_UPSAMPLE: f64 = 16.0;

/// Number of frames when `n_src` frames at `src_fps` are resampled to `dst_fps`:
/// `⌊(n_src − 1)·dst/src⌋ + 1` (for 30 → 20 fps: `⌊(T30 − 1)·2/3⌋ + 1`), 0 for no input.
/// `None` for rates that are not finite and positive or up-sample by more than [`MAX_UPSAMPLE`].
pub fn resampled_len(n_src: usize, src_fps: f32, dst_fps: f32) -> Option<usize> {
    let (src, dst) = (src_fps as f64, dst_fps as f64);
    if !(src > 0.0 && dst > 0.0 && src.is_finite() && dst.is_finite()) || dst / src > MAX_UPSAMPLE {
        return None;
    }
    if n_src == 0 {
        return Some(0);
    }
    // The tiny tolerance keeps exact ratios exact: (T−1)·20/30 must not land just below an integer.
    Some(((n_src - 1) as f64 * dst / src + 1e-9).floor() as usize + 1)
}

/// Sampling table for resampling `n_src` frames from `src_fps` to `dst_fps`: output frame `k`
/// samples source time `k / dst_fps`, i.e. source frame `x = k·src/dst`, given as
/// `(i0, i1, w)` = blend `(1 − w)·frame[i0] + w·frame[i1]` with `i1 = min(i0 + 1, n_src − 1)`.
/// Length as [`resampled_len`]; empty for unusable rates (see there), which callers must have
/// rejected with a typed error beforehand.
pub fn resample_times(n_src: usize, src_fps: f32, dst_fps: f32) -> Vec<(usize, usize, f32)> {
    let Some(n) = resampled_len(n_src, src_fps, dst_fps) else { return Vec::new() };
    let step = src_fps as f64 / dst_fps as f64;
    (0..n).map(|k| sample(k as f64 * step, n_src)).collect()
}

/// [`resample_times`] for writing a file at another rate: the output covers the whole source
/// duration (`⌈(n_src − 1)·dst/src⌉ + 1` frames), so reading the file back at the source rate
/// gives `n_src` frames again: a written file never loses its last frame to rounding. A last
/// output time past the last source frame is extrapolated from the last two (`w > 1`), so that
/// reading back at the source rate lands on the last source frame. Empty for unusable rates, as
/// [`resample_times`].
pub fn resample_times_covering(n_src: usize, src_fps: f32, dst_fps: f32) -> Vec<(usize, usize, f32)> {
    if resampled_len(n_src, src_fps, dst_fps).is_none() || n_src == 0 {
        return Vec::new();
    }
    let step = src_fps as f64 / dst_fps as f64;
    let span = (n_src - 1) as f64;
    let n = ((span / step) - 1e-9).ceil().max(0.0) as usize + 1;
    (0..n)
        .map(|k| {
            let x = k as f64 * step;
            if x > span + 1e-9 && n_src >= 2 {
                (n_src - 2, n_src - 1, (x - (span - 1.0)) as f32)
            } else {
                sample(x.min(span), n_src)
            }
        })
        .collect()
}

fn sample(x: f64, n_src: usize) -> (usize, usize, f32) {
    let last = n_src - 1;
    // Snap positions within rounding of an integer onto it (k·1.5 and k·6 are exact already).
    let r = x.round();
    let x = if (x - r).abs() < 1e-9 { r } else { x };
    let i0 = (x.floor() as usize).min(last);
    let w = if i0 == last { 0.0 } else { (x - i0 as f64) as f32 };
    (i0, (i0 + 1).min(last), w)
}

/// Changes the speed of a joint-position motion by `speed = r > 0` (r > 1 faster): output frame
/// `k` samples source time `k·r` (in frames) by linear interpolation of the positions; the output
/// has `⌊(T − 1)/r⌋ + 1` frames. Errors for a speed that is not finite and positive or slows down
/// by more than [`MAX_UPSAMPLE`].
pub fn retime_poses(poses: &[Pose], speed: f32) -> Result<Vec<Pose>> {
    let n = resampled_len(poses.len(), speed, 1.0).ok_or_else(|| {
        MotionError::invalid(
            "resample",
            format!(
                "speed {speed} must be finite and at least {} (at most {MAX_UPSAMPLE}× slower)",
                1.0 / MAX_UPSAMPLE
            ),
        )
    })?;
    Ok((0..n)
        .map(|k| {
            let (i0, i1, w) = sample(k as f64 * speed as f64, poses.len());
            std::array::from_fn(|j| lerp(poses[i0][j], poses[i1][j], w))
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::NUM_JOINTS;

    #[test]
    fn thirty_to_twenty_follows_the_length_rule() {
        for t30 in [1usize, 2, 3, 4, 5, 10, 31, 100, 1901, 36673] {
            let table = resample_times(t30, 30.0, 20.0);
            assert_eq!(table.len(), (t30 - 1) * 2 / 3 + 1, "T30 = {t30}");
            // Output frame k samples source frame 1.5k.
            for (k, &(i0, i1, w)) in table.iter().enumerate() {
                let x = 1.5 * k as f32;
                assert!((i0 as f32 + w * (i1 - i0) as f32 - x).abs() < 1e-6 || i0 == t30 - 1);
                assert!(i1 < t30 && (w == 0.0 || w == 0.5));
            }
        }
        assert_eq!(resample_times(4, 30.0, 20.0), vec![(0, 1, 0.0), (1, 2, 0.5), (3, 3, 0.0)]);
        assert!(resample_times(0, 30.0, 20.0).is_empty());
    }

    #[test]
    fn integer_ratios_pick_frames_and_bad_rates_are_refused() {
        let t = resample_times(13, 120.0, 20.0);
        assert_eq!(t.iter().map(|s| s.0).collect::<Vec<_>>(), vec![0, 6, 12]);
        assert!(t.iter().all(|s| s.2 == 0.0));
        assert_eq!(resample_times(3, 20.0, 20.0), vec![(0, 1, 0.0), (1, 2, 0.0), (2, 2, 0.0)]);
        assert_eq!(resample_times(3, 10.0, 20.0).len(), 5);
        for (s, d) in [(0.0, 20.0), (-30.0, 20.0), (f32::NAN, 20.0), (30.0, f32::INFINITY), (1e-30, 20.0)] {
            assert!(resample_times(10, s, d).is_empty(), "{s} -> {d}");
            assert_eq!(resampled_len(10, s, d), None);
        }
    }

    fn line(n: usize) -> Vec<Pose> {
        (0..n).map(|t| [[t as f32, 1.0, -2.0 * t as f32]; NUM_JOINTS]).collect()
    }

    #[test]
    fn retime_interpolates_positions() {
        let src = line(11);
        let fast = retime_poses(&src, 2.0).unwrap();
        assert_eq!(fast.len(), 6);
        assert_eq!(fast[3][5], [6.0, 1.0, -12.0]);
        let slow = retime_poses(&src, 0.5).unwrap();
        assert_eq!(slow.len(), 21);
        assert_eq!(slow[3][0], [1.5, 1.0, -3.0]);
        let odd = retime_poses(&src, 1.5).unwrap();
        assert_eq!(odd.len(), 7);
        assert_eq!(odd[6][0], [9.0, 1.0, -18.0]);
        assert_eq!(retime_poses(&src, 1.0).unwrap(), src);
        assert!(retime_poses(&[], 2.0).unwrap().is_empty());
        assert_eq!(retime_poses(&src[..1], 0.5).unwrap().len(), 1);
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY, 1e-6] {
            assert!(retime_poses(&src, bad).is_err(), "{bad}");
        }
    }
}
