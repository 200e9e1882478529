//! Share-link decoder on arbitrary text (a URL fragment is untrusted): a typed error, or a
//! motion within the link's limits whose re-encoded link decodes to the same motion and recipe.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(fragment) = std::str::from_utf8(data) else { return };
    let Ok(shared) = share::decode(fragment) else { return };
    let m = &shared.motion;
    assert!(!m.poses.is_empty() && m.poses.len() <= share::MAX_FRAMES);
    assert!(shared.recipe.len() <= share::MAX_RECIPE_BYTES);
    assert!(m.poses.iter().flatten().flatten().all(|v| v.is_finite() && v.abs() <= 2.0 * share::MAX_ABS_METRES));
    // What decodes re-encodes (it is on the millimetre grid already) and decodes the same.
    if let Ok(again) = share::encode(m, &shared.recipe) {
        let back = share::decode(&again).expect("a link this codec wrote decodes");
        assert_eq!(back.recipe, shared.recipe);
        assert_eq!(back.motion.poses.len(), m.poses.len());
        for (a, b) in back.motion.poses.iter().flatten().flatten().zip(m.poses.iter().flatten().flatten()) {
            assert!((a - b).abs() <= 1e-3, "{a} vs {b}");
        }
    }
});
