//! The CLI's hint JSON (`--hint FILE`, see `generation::request`) on arbitrary bytes: the first
//! byte is the requested length (0 to 239 frames: below, inside and above 40..=196), or, from 240
//! on, the next eight bytes are (little-endian, up to `usize::MAX`); the rest is the file's text
//! (UTF-8, invalid sequences replaced). Parsing returns a typed error or points on the 22 joints
//! inside the clip, finite and within 1 km.
#![no_main]

use generation::parse_hint_json;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&first, rest)) = data.split_first() else { return };
    let (frames, rest) = if first < 240 {
        (first as usize, rest)
    } else {
        let n = rest.len().min(8);
        let mut le = [0u8; 8];
        le[..n].copy_from_slice(&rest[..n]);
        (u64::from_le_bytes(le) as usize, &rest[n..])
    };
    let text = String::from_utf8_lossy(rest);
    let Ok(points) = parse_hint_json(&text, frames) else { return };
    assert!(!points.is_empty());
    for p in &points {
        assert!(p.frame < frames && p.joint < motion::NUM_JOINTS, "{p:?} for {frames} frames");
        assert!(p.position.iter().all(|v| v.is_finite() && v.abs() <= 1000.0), "{p:?}");
    }
});
