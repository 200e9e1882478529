//! Frame and joint masks of the training tasks, and hint construction (DESIGN.md "Masks",
//! "Hint (trajectory and keyframes as one condition)").
//!
//! Every draw takes the caller's random generator, so one seed gives one mask. Shapes:
//! a frame mask is `T` booleans, a joint mask is `T × 22` booleans, a hint is `T × 66` floats.

use motion::skeleton::CONTROL_JOINTS;
use motion::{Pose, NUM_JOINTS};
use rand::seq::index::sample;
use rand::Rng;

use crate::task::HintKind;

/// Size of one hint row: 22 joints × 3 coordinates.
pub const HINT_DIM: usize = NUM_JOINTS * 3;

/// Per-frame joint visibility, `T × 22`.
pub type JointMask = Vec<[bool; NUM_JOINTS]>;

/// Errors of mask and hint construction.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MaskError {
    #[error("a mask needs at least {min} frames, got {frames}")]
    TooShort { frames: usize, min: usize },
    #[error("joint positions have {joints} frames but the mask has {mask}")]
    LengthMismatch { joints: usize, mask: usize },
    #[error("joint statistics: std of joint {joint} axis {axis} is {value}, must be positive and finite")]
    BadStd { joint: usize, axis: usize, value: f32 },
}

/// Visible source frames for masked reconstruction: k ~ U{0, …, T−1} frames, chosen uniformly
/// without replacement (the official range: "all frames" is the separate reconstruction task).
pub fn masked_frames<R: Rng + ?Sized>(frames: usize, rng: &mut R) -> Result<Vec<bool>, MaskError> {
    if frames < 1 {
        return Err(MaskError::TooShort { frames, min: 1 });
    }
    let k = rng.random_range(0..frames);
    let mut mask = vec![false; frames];
    for i in sample(rng, frames, k) {
        mask[i] = true;
    }
    Ok(mask)
}

/// "random_joints": every (frame, joint) visible with probability 0.5.
pub fn random_joints<R: Rng + ?Sized>(frames: usize, rng: &mut R) -> JointMask {
    (0..frames)
        .map(|_| {
            let mut row = [false; NUM_JOINTS];
            for v in row.iter_mut() {
                *v = rng.random_bool(0.5);
            }
            row
        })
        .collect()
}

/// Keyframes: all 22 joints on k ~ U{1, …, ⌈T/2⌉ − 1} random frames (needs T ≥ 3).
pub fn keyframes<R: Rng + ?Sized>(frames: usize, rng: &mut R) -> Result<JointMask, MaskError> {
    let hi = frames.div_ceil(2).saturating_sub(1);
    if hi < 1 {
        return Err(MaskError::TooShort { frames, min: 3 });
    }
    let k = rng.random_range(1..=hi);
    Ok(keyframes_at(frames, &sample(rng, frames, k).into_vec()))
}

/// All joints visible on the given frames (indices ≥ `frames` are ignored).
pub fn keyframes_at(frames: usize, keys: &[usize]) -> JointMask {
    let mut mask = vec![[false; NUM_JOINTS]; frames];
    for &t in keys {
        if t < frames {
            mask[t] = [true; NUM_JOINTS];
        }
    }
    mask
}

/// Trajectory mask: the joints named in `prompt` (see [`keyword_joints`]) on every frame; if the
/// prompt names none, one joint of {0, 10, 11, 15, 20, 21} on k ~ U{1, …, T−1} random frames.
pub fn trajectory<R: Rng + ?Sized>(prompt: &str, frames: usize, rng: &mut R) -> Result<JointMask, MaskError> {
    if frames < 2 {
        return Err(MaskError::TooShort { frames, min: 2 });
    }
    let joints = keyword_joints(prompt);
    let mut mask = vec![[false; NUM_JOINTS]; frames];
    if joints.is_empty() {
        let j = CONTROL_JOINTS[rng.random_range(0..CONTROL_JOINTS.len())];
        let k = rng.random_range(1..frames);
        for t in sample(rng, frames, k) {
            mask[t][j] = true;
        }
    } else {
        for row in mask.iter_mut() {
            for &j in &joints {
                row[j] = true;
            }
        }
    }
    Ok(mask)
}

/// The pelvis on every frame (available, unused in training).
pub fn pelvis(frames: usize) -> JointMask {
    let mut row = [false; NUM_JOINTS];
    row[0] = true;
    vec![row; frames]
}

/// Draw the hint mask of a task's hint kind; `prompt` is the caption or edit text (trajectory masks).
pub fn hint_mask<R: Rng + ?Sized>(
    kind: HintKind,
    prompt: &str,
    frames: usize,
    rng: &mut R,
) -> Result<JointMask, MaskError> {
    match kind {
        HintKind::RandomJoints => Ok(random_joints(frames, rng)),
        HintKind::Keyframes => keyframes(frames, rng),
        HintKind::Trajectory => trajectory(prompt, frames, rng),
    }
}

/// A bilateral body part: the keyword forms, the joints of both sides (left, right), and
/// whether the form without a side names both (plural forms do; most singular forms do not).
struct Part {
    singular: &'static str,
    plural: &'static str,
    left: usize,
    right: usize,
    /// The unsided singular also names both sides ("shoulder(s)" in the design's table).
    singular_is_both: bool,
}

const PARTS: [Part; 7] = [
    Part { singular: "shoulder", plural: "shoulders", left: 16, right: 17, singular_is_both: true },
    Part { singular: "hand", plural: "hands", left: 20, right: 21, singular_is_both: false },
    Part { singular: "arm", plural: "arms", left: 20, right: 21, singular_is_both: false },
    Part { singular: "wrist", plural: "wrists", left: 20, right: 21, singular_is_both: false },
    Part { singular: "elbow", plural: "elbows", left: 18, right: 19, singular_is_both: false },
    Part { singular: "leg", plural: "legs", left: 4, right: 5, singular_is_both: false },
    Part { singular: "foot", plural: "feet", left: 10, right: 11, singular_is_both: false },
];

/// Verbs and nouns that put the pelvis under control (the design's list plus dash, turn, step).
const PELVIS_WORDS: [&str; 10] = ["sit", "stand", "hips", "pelvis", "walk", "run", "jog", "dash", "turn", "step"];

/// True when `word` is `stem` or an inflection of it (s, es, ing, ed, doubled final consonant
/// + ing/ed, silent-e drop + ing) and a few irregular forms: run → ran, sit → sat, stand → stood.
fn inflects(word: &str, stem: &str) -> bool {
    if word == stem {
        return true;
    }
    let irregular: &[(&str, &str)] = &[("run", "ran"), ("sit", "sat"), ("stand", "stood"), ("hip", "hips")];
    if irregular.iter().any(|&(s, w)| s == stem && w == word) {
        return true;
    }
    let Some(rest) = word.strip_prefix(stem) else {
        return false;
    };
    if matches!(rest, "s" | "es" | "ing" | "ed") {
        return true;
    }
    // Doubled final consonant: running, sitting, jogging, stepped.
    if let Some(last) = stem.chars().last() {
        let mut doubled = String::new();
        doubled.push(last);
        if let Some(tail) = rest.strip_prefix(doubled.as_str()) {
            return matches!(tail, "ing" | "ed");
        }
    }
    false
}

/// Joints named by the words of a caption or edit text (whole words, case-insensitive):
/// head → 15; sit, stand, hips, pelvis, walk, run, jog, dash, turn, step (and inflections) → 0;
/// shoulder(s) → 16, 17; hands, arms, wrists → 20, 21; elbows → 18, 19; legs → 4, 5 (knees);
/// feet → 10, 11; "left"/"right" directly before a body part (or "left and right") selects the
/// side: left shoulder 16, left hand/arm/wrist 20, left elbow 18, left leg 4, left foot 10, and
/// the right-hand counterparts 17, 21, 19, 5, 11. Returns sorted, distinct joint indices.
pub fn keyword_joints(prompt: &str) -> Vec<usize> {
    let lower = prompt.to_lowercase();
    let words: Vec<&str> = lower.split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).collect();
    let mut out = [false; NUM_JOINTS];
    for (i, &w) in words.iter().enumerate() {
        if w == "head" || w == "heads" {
            out[15] = true;
        }
        if PELVIS_WORDS.iter().any(|&p| inflects(w, p)) {
            out[0] = true;
        }
        for part in &PARTS {
            let is_singular = w == part.singular;
            let is_plural = w == part.plural;
            if !is_singular && !is_plural {
                continue;
            }
            // Sides named right before the part: "left hand", "right foot", "left and right hands".
            let (mut left, mut right) = (false, false);
            for &prev in words[..i].iter().rev().take(3) {
                match prev {
                    "left" => left = true,
                    "right" => right = true,
                    "and" | "or" | "both" => {}
                    _ => break,
                }
            }
            if left || right {
                if left {
                    out[part.left] = true;
                }
                if right {
                    out[part.right] = true;
                }
            } else if is_plural || part.singular_is_both {
                out[part.left] = true;
                out[part.right] = true;
            }
        }
    }
    (0..NUM_JOINTS).filter(|&j| out[j]).collect()
}

/// Hint rows from global joint positions and a joint mask:
/// `h[t] = flatten_{22×3}(μ[t,j] · (J[t,j] − mean_j) / std_j)` (`T × 66`), and the frame validity
/// (a hint token is valid iff any joint of its frame is controlled).
pub fn build_hint(
    joints: &[Pose],
    mask: &[[bool; NUM_JOINTS]],
    mean: &[[f32; 3]; NUM_JOINTS],
    std: &[[f32; 3]; NUM_JOINTS],
) -> Result<(Vec<[f32; HINT_DIM]>, Vec<bool>), MaskError> {
    if joints.len() != mask.len() {
        return Err(MaskError::LengthMismatch { joints: joints.len(), mask: mask.len() });
    }
    for (j, s) in std.iter().enumerate() {
        for (axis, &v) in s.iter().enumerate() {
            if !(v.is_finite() && v > 0.0) {
                return Err(MaskError::BadStd { joint: j, axis, value: v });
            }
        }
    }
    let mut rows = Vec::with_capacity(joints.len());
    let mut valid = Vec::with_capacity(joints.len());
    for (pose, m) in joints.iter().zip(mask) {
        let mut row = [0f32; HINT_DIM];
        for j in 0..NUM_JOINTS {
            if m[j] {
                for a in 0..3 {
                    row[3 * j + a] = (pose[j][a] - mean[j][a]) / std[j][a];
                }
            }
        }
        rows.push(row);
        valid.push(m.iter().any(|&b| b));
    }
    Ok((rows, valid))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    #[test]
    fn masked_frames_counts_cover_zero_to_t_minus_one() {
        let mut r = rng(1);
        let t = 8;
        let mut seen = [false; 8];
        for _ in 0..2000 {
            let m = masked_frames(t, &mut r).unwrap();
            assert_eq!(m.len(), t);
            let k = m.iter().filter(|&&b| b).count();
            assert!(k < t, "never all frames visible");
            seen[k] = true;
        }
        assert!(seen.iter().all(|&s| s), "every k in 0..T occurs: {seen:?}");
        assert!(masked_frames(0, &mut r).is_err());
    }

    #[test]
    fn random_joints_is_about_half() {
        let m = random_joints(200, &mut rng(2));
        let on = m.iter().flatten().filter(|&&b| b).count() as f64 / (200.0 * 22.0);
        assert!((on - 0.5).abs() < 0.03, "{on}");
    }

    #[test]
    fn keyframes_use_all_joints_on_1_to_half_frames() {
        let mut r = rng(3);
        let t = 41; // ⌈41/2⌉ − 1 = 20
        let mut max_k = 0;
        for _ in 0..500 {
            let m = keyframes(t, &mut r).unwrap();
            let key: Vec<_> = m.iter().filter(|row| row.iter().any(|&b| b)).collect();
            assert!(key.iter().all(|row| row.iter().all(|&b| b)), "all 22 joints on a keyframe");
            assert!((1..=20).contains(&key.len()), "{}", key.len());
            max_k = max_k.max(key.len());
        }
        assert_eq!(max_k, 20);
        assert!(keyframes(2, &mut r).is_err());
    }

    #[test]
    fn keywords_whole_words_and_sides() {
        assert_eq!(keyword_joints("a person waves with the left hand"), vec![20]);
        assert_eq!(keyword_joints("A person waves with the RIGHT hand."), vec![21]);
        assert_eq!(keyword_joints("raises both hands"), vec![20, 21]);
        assert_eq!(keyword_joints("a person walks forward"), vec![0]);
        assert_eq!(keyword_joints("someone is running, then jogging"), vec![0]);
        assert_eq!(keyword_joints("turn left while walking"), vec![0]);
        assert_eq!(keyword_joints("nods the head"), vec![15]);
        assert_eq!(keyword_joints("shrugs the shoulders"), vec![16, 17]);
        assert_eq!(keyword_joints("moves the left shoulder"), vec![16]);
        assert_eq!(keyword_joints("kicks with the right foot"), vec![11]);
        assert_eq!(keyword_joints("stomps both feet"), vec![10, 11]);
        assert_eq!(keyword_joints("bends the elbows"), vec![18, 19]);
        assert_eq!(keyword_joints("lifts the left leg"), vec![4]);
        assert_eq!(keyword_joints("uses left and right hands"), vec![20, 21]);
        // Whole words only: no match inside other words.
        assert!(keyword_joints("goes ahead, understanding the harmful prune").is_empty());
        assert!(keyword_joints("do it in an elderly way").is_empty());
        assert!(keyword_joints("use the other hand").is_empty());
    }

    #[test]
    fn trajectory_mask_from_keywords_or_random_control_joint() {
        let m = trajectory("a person walks", 30, &mut rng(4)).unwrap();
        assert!(m.iter().all(|row| row[0] && row.iter().filter(|&&b| b).count() == 1));
        let mut r = rng(5);
        for _ in 0..200 {
            let m = trajectory("do it faster", 30, &mut r).unwrap();
            let joints: Vec<usize> = (0..22).filter(|&j| m.iter().any(|row| row[j])).collect();
            assert_eq!(joints.len(), 1);
            assert!(CONTROL_JOINTS.contains(&joints[0]));
            let k = m.iter().filter(|row| row[joints[0]]).count();
            assert!((1..30).contains(&k), "{k}");
        }
    }

    #[test]
    fn same_seed_same_mask() {
        assert_eq!(masked_frames(50, &mut rng(9)).unwrap(), masked_frames(50, &mut rng(9)).unwrap());
        assert_eq!(keyframes(50, &mut rng(9)).unwrap(), keyframes(50, &mut rng(9)).unwrap());
        assert_ne!(random_joints(50, &mut rng(9)), random_joints(50, &mut rng(10)));
    }

    #[test]
    fn hint_normalises_controlled_entries_and_zeroes_the_rest() {
        let mut mean = [[0f32; 3]; NUM_JOINTS];
        let mut std = [[1f32; 3]; NUM_JOINTS];
        mean[0] = [1.0, 0.9, 2.0];
        std[0] = [0.5, 0.25, 2.0];
        let mut pose = [[3f32; 3]; NUM_JOINTS];
        pose[0] = [2.0, 1.4, 0.0];
        let joints = vec![pose; 3];
        let mut mask = vec![[false; NUM_JOINTS]; 3];
        mask[1][0] = true;
        let (h, valid) = build_hint(&joints, &mask, &mean, &std).unwrap();
        assert_eq!(valid, vec![false, true, false]);
        assert_eq!(h[0], [0f32; HINT_DIM]);
        assert_eq!(&h[1][0..3], &[2.0, 2.0, -1.0]);
        assert!(h[1][3..].iter().all(|&v| v == 0.0));
        assert_eq!(
            build_hint(&joints, &mask[..2], &mean, &std).unwrap_err(),
            MaskError::LengthMismatch { joints: 3, mask: 2 }
        );
        std[3][1] = 0.0;
        assert!(matches!(build_hint(&joints, &mask, &mean, &std), Err(MaskError::BadStd { joint: 3, axis: 1, .. })));
    }
}
