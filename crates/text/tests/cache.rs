//! The embedding cache: round trip, lookups, and errors on damaged files.

mod common;

use common::{encoder, max_abs_diff, scratch};
use text::{EmbeddingCache, TextEncoder, TextError, HIDDEN};

const STRINGS: [&str; 7] = [
    "a person walks forward",
    "A person walks forward", // another key, though it tokenizes the same (uncased)
    "generate motion by given text.",
    "a person walks forward", // duplicate: stored once
    "",
    "edit source motion by given style.",
    "someone performs a cartwheel, lands, and then bows deeply to the audience while smiling",
];

fn build(name: &str) -> (std::path::PathBuf, EmbeddingCache, Vec<(usize, usize)>) {
    let d = scratch(name);
    let path = d.join("captions.text.safetensors");
    let mut calls = Vec::new();
    let cache = EmbeddingCache::build(encoder(), &STRINGS, &path, |done, total| calls.push((done, total))).unwrap();
    (path, cache, calls)
}

#[test]
fn round_trip_matches_the_encoder() {
    let (path, built, calls) = build("roundtrip");
    assert_eq!(built.len(), 6);
    assert_eq!(calls.first(), Some(&(0, 6)));
    assert_eq!(calls.last(), Some(&(6, 6)));
    assert!(calls.windows(2).all(|w| w[0].0 <= w[1].0));

    let loaded = EmbeddingCache::load(&path).unwrap();
    assert_eq!(loaded.strings(), built.strings());
    assert_eq!(loaded.encoder_fingerprint(), encoder().fingerprint());
    assert!(loaded.encoder_fingerprint().is_some());
    for s in STRINGS {
        let e = encoder().encode(s).unwrap();
        let (states, sentence) = loaded.get(s).unwrap_or_else(|| panic!("{s:?} not cached"));
        assert_eq!(loaded.token_len(s), Some(e.ids.len()));
        assert_eq!(states.len(), e.ids.len() * HIDDEN);
        // Sentence vectors are stored as f32: equal to one-at-a-time encoding up to batching round-off.
        assert!(max_abs_diff(&sentence, &e.sentence) < 1e-5, "{s:?}");
        // Token states are stored as f16: relative error within f16 rounding.
        let exact = e.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        for (a, b) in states.iter().zip(&exact) {
            assert!((a - b).abs() <= 1e-3 * b.abs() + 1e-4, "{s:?}: {a} vs {b}");
        }
        let (t, _) = loaded.get_tensor(s, &candle_core::Device::Cpu).unwrap();
        assert_eq!(t.dims(), &[e.ids.len(), HIDDEN]);
    }
    // Keys are exact strings.
    assert!(loaded.get("a person walks forward ").is_none());
    assert!(loaded.get("a person walks").is_none());
    assert!(loaded.sentence("unknown").is_none());
    let _ = std::fs::remove_file(&path);
}

#[test]
fn damaged_files_are_refused() {
    let (path, _, _) = build("damaged");
    let bytes = std::fs::read(&path).unwrap();

    let cut = path.with_extension("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
    let err = EmbeddingCache::load(&cut).unwrap_err();
    assert!(matches!(err, TextError::Cache { .. }), "{err}");
    assert!(
        err.to_string().contains("cut.safetensors") && err.to_string().contains("not a valid safetensors"),
        "{err}"
    );

    // A safetensors file of another kind.
    let other = path.with_extension("other.safetensors");
    let data = [0u8; 8];
    let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2], &data).unwrap();
    std::fs::write(&other, safetensors::serialize([("x", view)], None).unwrap()).unwrap();
    let msg = EmbeddingCache::load(&other).unwrap_err().to_string();
    assert!(msg.contains("format"), "{msg}");

    assert!(matches!(EmbeddingCache::load(&path.with_extension("absent")), Err(TextError::Io { .. })));
    let _ = std::fs::remove_file(&path);
}

#[test]
fn cache_of_another_encoder_is_detected() {
    let (path, cache, _) = build("fingerprint");
    cache.check_encoder(encoder(), &path).unwrap();
    let dir = common::encoder_dir();
    let other = TextEncoder::load(&dir).unwrap().with_fingerprint("0000");
    let msg = cache.check_encoder(&other, &path).unwrap_err().to_string();
    assert!(msg.contains("rebuild"), "{msg}");
    let _ = std::fs::remove_file(&path);
}
