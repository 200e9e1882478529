//! Left/right mirroring of motions and of their captions, as HumanML3D doubles its data
//! (`raw_pose_processing`): joint positions get `x ← −x` and every left joint swaps with its right
//! twin; captions swap "left" ↔ "right" and "clockwise" ↔ "counterclockwise".

use crate::skeleton::{mirror_permutation, Pose};

/// Mirrors global joint positions: negate x, then swap the left and right joint lists.
/// Mirroring twice gives the input back exactly.
pub fn mirror_poses(poses: &[Pose]) -> Vec<Pose> {
    let perm = mirror_permutation();
    poses
        .iter()
        .map(|p| {
            std::array::from_fn(|j| {
                let v = p[perm[j]];
                [-v[0], v[1], v[2]]
            })
        })
        .collect()
}

/// Words swapped by [`mirror_text`], lowercase, longest first so that a longer spelling wins.
/// The counter-rotating spellings all map to "clockwise", which maps to "counterclockwise".
const SWAPS: [(&str, &str); 11] = [
    ("counter-clockwise", "clockwise"),
    ("counterclockwise", "clockwise"),
    ("anti-clockwise", "clockwise"),
    ("anticlockwise", "clockwise"),
    ("clockwise", "counterclockwise"),
    ("rightwards", "leftwards"),
    ("leftwards", "rightwards"),
    ("rightward", "leftward"),
    ("leftward", "rightward"),
    ("right", "left"),
    ("left", "right"),
];

/// Mirrors a caption or label: swaps left ↔ right (also leftward(s) ↔ rightward(s)) and
/// clockwise ↔ counterclockwise, on whole words only (so "wave-left-hand" becomes
/// "wave-right-hand" but "leftover" stays), keeping the case pattern of the original word
/// ("Left" → "Right", "LEFT" → "RIGHT"). Like HumanML3D, every "right" is swapped, whatever it means.
pub fn mirror_text(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = String::with_capacity(s.len() + 16);
    let mut i = 0;
    let is_letter = |b: u8| b.is_ascii_alphabetic();
    while i < bytes.len() {
        let at_word_start = is_letter(bytes[i]) && (i == 0 || !is_letter(bytes[i - 1]));
        if at_word_start {
            let hit = SWAPS.iter().find(|(from, _)| {
                let end = i + from.len();
                end <= bytes.len()
                    && bytes[i..end].eq_ignore_ascii_case(from.as_bytes())
                    && (end == bytes.len() || !is_letter(bytes[end]))
            });
            if let Some((from, to)) = hit {
                out.push_str(&match_case(&s[i..i + from.len()], to));
                i += from.len();
                continue;
            }
        }
        // Copy one whole character (captions may hold non-ASCII text).
        let ch = s[i..].chars().next().expect("index is on a char boundary");
        out.push(ch);
        i += ch.len_utf8();
    }
    out
}

/// `to` written with the case pattern of `original`: all caps, capitalised, or lowercase.
fn match_case(original: &str, to: &str) -> String {
    let letters: Vec<char> = original.chars().filter(|c| c.is_ascii_alphabetic()).collect();
    if letters.len() > 1 && letters.iter().all(|c| c.is_ascii_uppercase()) {
        to.to_ascii_uppercase()
    } else if letters.first().is_some_and(|c| c.is_ascii_uppercase()) {
        let mut c = to.chars();
        c.next().map(|f| f.to_ascii_uppercase().to_string() + c.as_str()).unwrap_or_default()
    } else {
        to.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quat::Quat;
    use crate::skeleton::{forward_kinematics, target_offsets, NUM_JOINTS};

    fn pose(angle: f32, x: f32) -> Pose {
        let mut local = [Quat::IDENTITY; NUM_JOINTS];
        local[0] = Quat::yaw(angle);
        local[16] = Quat::from_axis_angle([0.0, 0.0, 1.0], 1.2);
        local[5] = Quat::from_axis_angle([1.0, 0.0, 0.0], -0.4);
        forward_kinematics(&local, [x, 0.9, 0.3], &target_offsets())
    }

    #[test]
    fn mirror_poses_swaps_sides_and_is_an_involution() {
        let clip = vec![pose(0.3, 0.1), pose(0.5, 0.2)];
        let m = mirror_poses(&clip);
        // The left hip of the mirror is the right hip of the original, reflected.
        assert_eq!(m[0][1], [-clip[0][2][0], clip[0][2][1], clip[0][2][2]]);
        assert_eq!(m[1][20], [-clip[1][21][0], clip[1][21][1], clip[1][21][2]]);
        assert_eq!(m[0][0], [-clip[0][0][0], clip[0][0][1], clip[0][0][2]]);
        assert_eq!(mirror_poses(&m), clip);
        // Bone lengths survive, sides swap: the raised left arm becomes a raised right arm.
        assert!((m[0][19][1] - clip[0][18][1]).abs() < 1e-6);
        assert!(mirror_poses(&[]).is_empty());
    }

    #[test]
    fn mirror_text_swaps_whole_words_and_keeps_case() {
        assert_eq!(mirror_text("a person turns left, then right."), "a person turns right, then left.");
        assert_eq!(mirror_text("Left hand up; RIGHT foot down"), "Right hand up; LEFT foot down");
        assert_eq!(mirror_text("spins clockwise"), "spins counterclockwise");
        assert_eq!(mirror_text("spins counterclockwise"), "spins clockwise");
        assert_eq!(mirror_text("spins Counter-clockwise and anticlockwise"), "spins Clockwise and clockwise");
        assert_eq!(mirror_text("wave-left-hand"), "wave-right-hand");
        assert_eq!(mirror_text("walk-turn-right"), "walk-turn-left");
        assert_eq!(mirror_text("moves leftwards then rightward"), "moves rightwards then leftward");
        assert_eq!(mirror_text("leftover bright copyright"), "leftover bright copyright");
        assert_eq!(mirror_text("élan à gauche left"), "élan à gauche right");
        assert_eq!(mirror_text(""), "");
    }

    #[test]
    fn mirror_text_twice_is_identity_for_canonical_spellings() {
        for s in [
            "a man walks to the left and turns clockwise",
            "Someone waves the RIGHT hand, then the Left one, counterclockwise",
            "raise-up-left-hand",
            "no lateral words here",
        ] {
            assert_eq!(mirror_text(&mirror_text(s)), s);
        }
    }
}
