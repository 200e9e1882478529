//! Motions as flat arrays for the page: `frames × 22 × 3` f32, row-major (frame, joint, axis).

use motion::{JointMotion, Pose, NUM_JOINTS};

use crate::engine::{Result, StudioError};

/// Most frames a flat motion may have (a minute at 20 fps).
pub const MAX_FLAT_FRAMES: usize = 1200;

pub fn to_flat(m: &JointMotion) -> Vec<f32> {
    m.poses.iter().flat_map(|p| p.iter().flatten().copied()).collect()
}

/// Poses from a flat array; its length must be a positive multiple of 66.
pub fn from_flat(v: &[f32]) -> Result<Vec<Pose>> {
    let per = NUM_JOINTS * 3;
    if v.is_empty() || !v.len().is_multiple_of(per) || v.len() / per > MAX_FLAT_FRAMES {
        return Err(StudioError::Input {
            what: "motion",
            message: format!("{} values is not 1 to {MAX_FLAT_FRAMES} frames of 22 × 3", v.len()),
        });
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(StudioError::Input { what: "motion", message: format!("value {i} is not finite") });
    }
    Ok(v.chunks_exact(per).map(|f| std::array::from_fn(|j| [f[3 * j], f[3 * j + 1], f[3 * j + 2]])).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_round_trip_and_bad_lengths() {
        let poses: Vec<Pose> = (0..3).map(|f| std::array::from_fn(|j| [f as f32, j as f32, 0.5])).collect();
        let m = JointMotion::new(20.0, poses.clone());
        assert_eq!(from_flat(&to_flat(&m)).unwrap(), poses);
        assert!(from_flat(&[0.0; 65]).is_err());
        assert!(from_flat(&[]).is_err());
        let mut v = to_flat(&m);
        v[7] = f32::NAN;
        assert!(from_flat(&v).is_err());
    }
}
