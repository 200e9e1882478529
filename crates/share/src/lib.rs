//! Share links: a motion and its recipe in a URL fragment.
//!
//! Owns: the link format and its checks. Must not know about: the model, the page or how a
//! recipe is read (it carries the recipe's JSON text as it is).
//!
//! Fragment: `m1.` + base64url (no padding) of the raw-deflate-compressed payload:
//!
//! | bytes | content |
//! | --- | --- |
//! | u16 LE | frames T (1..=MAX_FRAMES) |
//! | u16 LE | recipe length R (≤ MAX_RECIPE_BYTES) |
//! | R | recipe, UTF-8 JSON |
//! | rest | T × 66 signed LEB128 (zigzag) varints, column-major |
//!
//! Quantisation: every coordinate is rounded to whole millimetres, `q = round(1000·p)`. The pelvis
//! (joint 0) is stored as its millimetres; every other joint as its millimetres minus the
//! pelvis's quantised millimetres (relative to the root path). Each of the 66 columns is delta
//! coded over time. Decoding is exact on the millimetre grid, so every coordinate comes back
//! within 0.5 mm (a joint within 0.87 mm).
//!
//! Decoding never trusts the link: the version, the fragment length, the decompressed size,
//! every varint and the exact payload size are checked, and every failure is a [`ShareError`].

use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use base64::{DecodeError, Engine as _};
use miniz_oxide::deflate::compress_to_vec;
use miniz_oxide::inflate::decompress_to_vec_with_limit;
use motion::{JointMotion, Pose, NUM_JOINTS};

/// Prefix of a version-1 fragment (without the `#`).
pub const PREFIX_V1: &str = "m1.";
/// Longest fragment accepted (characters).
pub const MAX_FRAGMENT_CHARS: usize = 64 * 1024;
/// Longest decompressed payload accepted (bytes).
pub const MAX_PAYLOAD_BYTES: usize = 512 * 1024;
/// Most frames a link may carry (20 s at 20 fps).
pub const MAX_FRAMES: usize = 400;
/// Longest recipe (bytes of JSON).
pub const MAX_RECIPE_BYTES: usize = 4096;
/// Largest coordinate a link can carry (metres).
pub const MAX_ABS_METRES: f32 = 1000.0;

/// Why a share link could not be made or read.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ShareError {
    #[error("this link was made by a newer version of the studio (format {found:?}); this page reads format m1")]
    FutureVersion { found: String },
    #[error("this is not a studio motion link (it does not start with m1.)")]
    NotALink,
    #[error("the link is too long: {len} characters, at most {max} are read")]
    TooLong { len: usize, max: usize },
    #[error("the link is damaged: character {pos} ({ch:?}) is not base64url")]
    BadCharacter { pos: usize, ch: char },
    #[error("the link is damaged: its length is not a valid base64url length")]
    BadLength,
    #[error("the link is damaged: the compressed data does not inflate ({0})")]
    Inflate(String),
    #[error("the link is damaged: {0}")]
    Corrupt(String),
    #[error("the motion cannot be shared: {0}")]
    Unshareable(String),
}

/// base64url without padding (RFC 4648 §5).
pub fn b64_encode(bytes: &[u8]) -> String {
    URL_SAFE_NO_PAD.encode(bytes)
}

/// Inverse of [`b64_encode`]; names the first bad character (its position in characters).
pub fn b64_decode(s: &str) -> Result<Vec<u8>, ShareError> {
    URL_SAFE_NO_PAD.decode(s).map_err(|e| match e {
        DecodeError::InvalidByte(at, _) | DecodeError::InvalidLastSymbol(at, _) => ShareError::BadCharacter {
            pos: s.get(..at).map_or(at, |p| p.chars().count()),
            ch: s.get(at..).and_then(|r| r.chars().next()).unwrap_or('?'),
        },
        DecodeError::InvalidLength(_) | DecodeError::InvalidPadding => ShareError::BadLength,
    })
}

fn push_varint(out: &mut Vec<u8>, v: i64) {
    let mut z = ((v << 1) ^ (v >> 63)) as u64;
    loop {
        let byte = (z & 0x7f) as u8;
        z >>= 7;
        if z == 0 {
            out.push(byte);
            return;
        }
        out.push(byte | 0x80);
    }
}

fn read_varint(data: &[u8], pos: &mut usize) -> Result<i64, ShareError> {
    let mut z = 0u64;
    for shift in (0..).step_by(7).take(10) {
        let byte = *data.get(*pos).ok_or_else(|| ShareError::Corrupt("the motion data ends early".into()))?;
        *pos += 1;
        z |= ((byte & 0x7f) as u64) << shift;
        if byte & 0x80 == 0 {
            return Ok((z >> 1) as i64 ^ -((z & 1) as i64));
        }
    }
    Err(ShareError::Corrupt("a number in the motion data is too long".into()))
}

/// Encodes `motion` (20 fps) and `recipe` (JSON text) into a fragment (without the `#`).
pub fn encode(motion: &JointMotion, recipe: &str) -> Result<String, ShareError> {
    let t = motion.poses.len();
    if t == 0 || t > MAX_FRAMES {
        return Err(ShareError::Unshareable(format!("{t} frames; 1 to {MAX_FRAMES} can be shared")));
    }
    if recipe.len() > MAX_RECIPE_BYTES {
        return Err(ShareError::Unshareable(format!(
            "the recipe has {} bytes, at most {MAX_RECIPE_BYTES}",
            recipe.len()
        )));
    }
    // Quantised columns: (T, 66), pelvis absolute, others relative to the quantised pelvis.
    let mut q = vec![[0i64; NUM_JOINTS * 3]; t];
    for (f, pose) in motion.poses.iter().enumerate() {
        for (j, p) in pose.iter().enumerate() {
            for a in 0..3 {
                let v = p[a];
                if !v.is_finite() || v.abs() > MAX_ABS_METRES {
                    return Err(ShareError::Unshareable(format!(
                        "frame {f} joint {j}: coordinate {v} is not finite within {MAX_ABS_METRES} m"
                    )));
                }
                q[f][3 * j + a] = (v as f64 * 1000.0).round() as i64;
            }
        }
        for c in (3..NUM_JOINTS * 3).rev() {
            q[f][c] -= q[f][c % 3];
        }
    }
    let mut raw = Vec::with_capacity(4 + recipe.len() + t * 66 * 2);
    raw.extend_from_slice(&(t as u16).to_le_bytes());
    raw.extend_from_slice(&(recipe.len() as u16).to_le_bytes());
    raw.extend_from_slice(recipe.as_bytes());
    for c in 0..NUM_JOINTS * 3 {
        let mut prev = 0i64;
        for row in &q {
            push_varint(&mut raw, row[c] - prev);
            prev = row[c];
        }
    }
    let frag = format!("{PREFIX_V1}{}", b64_encode(&compress_to_vec(&raw, 10)));
    if frag.len() > MAX_FRAGMENT_CHARS {
        return Err(ShareError::Unshareable(format!(
            "the link would have {} characters, at most {MAX_FRAGMENT_CHARS}",
            frag.len()
        )));
    }
    Ok(frag)
}

/// A decoded link.
#[derive(Debug, Clone, PartialEq)]
pub struct Shared {
    pub motion: JointMotion,
    /// Recipe JSON text as stored (display it as text, never as HTML).
    pub recipe: String,
}

/// Decodes a fragment (with or without the leading `#`).
pub fn decode(fragment: &str) -> Result<Shared, ShareError> {
    let s = fragment.strip_prefix('#').unwrap_or(fragment);
    if s.len() > MAX_FRAGMENT_CHARS {
        return Err(ShareError::TooLong { len: s.len(), max: MAX_FRAGMENT_CHARS });
    }
    let body = match s.strip_prefix(PREFIX_V1) {
        Some(b) => b,
        None => {
            // m2., m3., … : a version this page does not know.
            let tag: String = s.chars().take_while(|c| *c != '.').take(8).collect();
            if s.contains('.') && tag.len() >= 2 && tag.starts_with('m') && tag[1..].chars().all(|c| c.is_ascii_digit())
            {
                return Err(ShareError::FutureVersion { found: tag });
            }
            return Err(ShareError::NotALink);
        }
    };
    let packed = b64_decode(body)?;
    let raw = decompress_to_vec_with_limit(&packed, MAX_PAYLOAD_BYTES).map_err(|e| match e.status {
        miniz_oxide::inflate::TINFLStatus::HasMoreOutput => {
            ShareError::Corrupt(format!("the motion data inflates past {MAX_PAYLOAD_BYTES} bytes"))
        }
        st => ShareError::Inflate(format!("{st:?}")),
    })?;
    if raw.len() < 4 {
        return Err(ShareError::Corrupt("the header is missing".into()));
    }
    let t = u16::from_le_bytes([raw[0], raw[1]]) as usize;
    let r = u16::from_le_bytes([raw[2], raw[3]]) as usize;
    if t == 0 || t > MAX_FRAMES {
        return Err(ShareError::Corrupt(format!("{t} frames (1 to {MAX_FRAMES} allowed)")));
    }
    if r > MAX_RECIPE_BYTES || 4 + r > raw.len() {
        return Err(ShareError::Corrupt(format!("recipe length {r} does not fit")));
    }
    let recipe = std::str::from_utf8(&raw[4..4 + r])
        .map_err(|_| ShareError::Corrupt("the recipe is not UTF-8".into()))?
        .to_string();
    let data = &raw[4 + r..];
    let mut pos = 0;
    let mut poses: Vec<Pose> = vec![[[0.0; 3]; NUM_JOINTS]; t];
    let mut cols = vec![[0i64; NUM_JOINTS * 3]; t];
    for c in 0..NUM_JOINTS * 3 {
        let mut prev = 0i64;
        for row in cols.iter_mut() {
            let d = read_varint(data, &mut pos)?;
            prev = prev
                .checked_add(d)
                .filter(|v| v.abs() <= 2 * (MAX_ABS_METRES as i64) * 1000)
                .ok_or_else(|| ShareError::Corrupt(format!("column {c}: coordinate out of range")))?;
            row[c] = prev;
        }
    }
    if pos != data.len() {
        return Err(ShareError::Corrupt(format!("{} unexpected bytes after the motion data", data.len() - pos)));
    }
    for (f, row) in cols.iter().enumerate() {
        for j in 0..NUM_JOINTS {
            for a in 0..3 {
                let mm = if j == 0 { row[a] } else { row[3 * j + a] + row[a] };
                poses[f][j][a] = (mm as f64 / 1000.0) as f32;
            }
        }
    }
    Ok(Shared { motion: JointMotion::new(motion::FPS, poses), recipe })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walk(frames: usize) -> JointMotion {
        let poses = (0..frames)
            .map(|f| {
                let t = f as f32 / 20.0;
                std::array::from_fn(|j| {
                    let j = j as f32;
                    [
                        0.1 * (j * 0.7 + 3.0 * t).sin() + 0.01 * j,
                        0.95 - 0.04 * j + 0.02 * (5.0 * t).cos(),
                        1.2 * t + 0.05 * (j + t).cos(),
                    ]
                })
            })
            .collect();
        JointMotion::new(20.0, poses)
    }

    #[test]
    fn round_trip_within_half_a_millimetre_per_coordinate() {
        let m = walk(196);
        let recipe = r#"{"task":"text","text":"a person walks forward <b>"}"#;
        let frag = encode(&m, recipe).unwrap();
        let back = decode(&format!("#{frag}")).unwrap();
        assert_eq!(back.recipe, recipe);
        assert_eq!(back.motion.poses.len(), 196);
        let mut worst = 0f32;
        for (a, b) in m.poses.iter().zip(&back.motion.poses) {
            for (p, q) in a.iter().zip(b) {
                for k in 0..3 {
                    worst = worst.max((p[k] - q[k]).abs());
                }
            }
        }
        assert!(worst <= 0.0005 + 1e-6, "worst coordinate error {worst} m");
    }

    #[test]
    fn base64url_round_trip_all_lengths() {
        for n in 0..40 {
            let v: Vec<u8> = (0..n).map(|i| (i * 37 + 11) as u8).collect();
            assert_eq!(b64_decode(&b64_encode(&v)).unwrap(), v);
        }
        assert_eq!(b64_decode("ab=c"), Err(ShareError::BadCharacter { pos: 2, ch: '=' }));
        assert_eq!(b64_decode("abcde"), Err(ShareError::BadLength));
    }

    #[test]
    fn damaged_links_are_typed_errors() {
        let frag = encode(&walk(60), "{}").unwrap();
        // Flipped characters in the middle of the compressed stream.
        let mut bytes: Vec<char> = frag.chars().collect();
        let mut failures = 0;
        for i in (PREFIX_V1.len()..bytes.len()).step_by(7) {
            let old = bytes[i];
            bytes[i] = if old == 'A' { 'B' } else { 'A' };
            let s: String = bytes.iter().collect();
            // Either a typed error, or (rarely) a still-valid stream: never a panic.
            if decode(&s).is_err() {
                failures += 1;
            }
            bytes[i] = old;
        }
        assert!(failures > 0);
        // Truncation.
        for cut in [4, 10, frag.len() / 2, frag.len() - 3] {
            assert!(decode(&frag[..cut]).is_err(), "cut at {cut} decoded");
        }
        assert!(matches!(decode("m1.@@@"), Err(ShareError::BadCharacter { pos: 0, ch: '@' })));
        assert_eq!(decode("hello"), Err(ShareError::NotALink));
        assert_eq!(decode("m7.AAAA"), Err(ShareError::FutureVersion { found: "m7".into() }));
    }

    #[test]
    fn oversized_links_and_payloads_are_refused() {
        let long = format!("m1.{}", "A".repeat(MAX_FRAGMENT_CHARS));
        assert!(matches!(decode(&long), Err(ShareError::TooLong { .. })));
        // A small link that inflates to a huge payload (a zip bomb) is refused by size.
        let bomb = compress_to_vec(&vec![0u8; MAX_PAYLOAD_BYTES * 4], 10);
        let frag = format!("m1.{}", b64_encode(&bomb));
        assert!(frag.len() < MAX_FRAGMENT_CHARS);
        assert!(matches!(decode(&frag), Err(ShareError::Corrupt(m)) if m.contains("inflates past")));
        // A header that declares more frames than the data holds.
        let mut raw = Vec::new();
        raw.extend_from_slice(&300u16.to_le_bytes());
        raw.extend_from_slice(&0u16.to_le_bytes());
        raw.extend_from_slice(&[0u8; 10]);
        let frag = format!("m1.{}", b64_encode(&compress_to_vec(&raw, 6)));
        assert!(matches!(decode(&frag), Err(ShareError::Corrupt(m)) if m.contains("ends early")));
        // Too many frames to encode.
        assert!(matches!(encode(&walk(MAX_FRAMES + 1), "{}"), Err(ShareError::Unshareable(_))));
        let mut nan = walk(10);
        nan.poses[3][5][1] = f32::NAN;
        assert!(matches!(encode(&nan, "{}"), Err(ShareError::Unshareable(m)) if m.contains("frame 3 joint 5")));
    }

    #[test]
    fn ten_second_link_is_compact() {
        let frag = encode(
            &walk(200),
            r#"{"task":"text","text":"a person walks forward","steps":10,"guidance":5.75,"seed":1}"#,
        )
        .unwrap();
        assert!(frag.len() < 20_000, "10 s link has {} characters", frag.len());
    }
}
