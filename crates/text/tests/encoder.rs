//! The encoder against the float64 numpy references of TOOLCHAIN.md §9 (shared/design/minilm_reference.json).

mod common;

use common::{cosine, encoder, encoder_dir, max_abs_diff, references};
use text::{weights, TextEncoder, HIDDEN, MAX_TOKENS};

#[test]
fn token_ids_match_reference_without_padding() {
    let enc = encoder();
    for r in references() {
        let (ids, truncated) = enc.tokenize(&r.text).unwrap();
        // The wheel's tokenizer.json pads to 128: with padding left on this would be 128 ids.
        assert_eq!(ids, r.ids, "{:?}", r.text);
        assert!(!truncated);
    }
}

#[test]
fn sentence_embeddings_and_norms_match_reference() {
    let enc = encoder();
    for r in references() {
        let e = enc.encode(&r.text).unwrap();
        assert_eq!(e.ids, r.ids);
        assert_eq!(e.tokens.dims(), &[r.ids.len(), HIDDEN]);
        assert_eq!(e.sentence.len(), HIDDEN);
        let worst = e.sentence.iter().zip(&r.embedding).map(|(a, b)| (*a as f64 - b).abs()).fold(0.0, f64::max);
        eprintln!("{:?}: max |diff| {worst:e}, norm {} (reference {})", r.text, e.pooled_norm, r.norm);
        assert!(worst < 1e-5, "{:?}: max |diff| {worst:e} against the reference", r.text);
        assert!((e.pooled_norm as f64 - r.norm).abs() < 1e-5, "{:?}: norm {} vs {}", r.text, e.pooled_norm, r.norm);
        let unit: f64 = e.sentence.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
        assert!((unit - 1.0).abs() < 1e-6, "sentence vector has norm {unit}");
    }
}

#[test]
fn sentence_is_mean_of_token_states() {
    let enc = encoder();
    let e = enc.encode("a person jumps twice and then sits down").unwrap();
    let rows = e.tokens.to_vec2::<f32>().unwrap();
    let mut mean = vec![0f32; HIDDEN];
    for row in &rows {
        for (m, v) in mean.iter_mut().zip(row) {
            *m += v / rows.len() as f32;
        }
    }
    let n = mean.iter().map(|v| v * v).sum::<f32>().sqrt();
    assert!((n - e.pooled_norm).abs() < 1e-4);
    let normed: Vec<f32> = mean.iter().map(|v| v / n).collect();
    assert!(max_abs_diff(&normed, &e.sentence) < 1e-5);
}

#[test]
fn batch_equals_one_at_a_time() {
    let enc = encoder();
    let texts = [
        "a person walks forward",
        "edit source motion by given style.",
        "",
        "a man runs in a circle, stops, turns around and waves with his left hand",
    ];
    let batch = enc.encode_batch(&texts).unwrap();
    assert_eq!(batch.len(), texts.len());
    for (t, b) in texts.iter().zip(&batch) {
        let one = enc.encode(t).unwrap();
        assert_eq!(one.ids, b.ids);
        assert_eq!(b.tokens.dims(), one.tokens.dims(), "{t:?}: padding leaked into the token states");
        let d = max_abs_diff(&one.sentence, &b.sentence);
        assert!(d < 1e-5, "{t:?}: sentence differs by {d:e} in a batch");
        let a = one.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let c = b.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let d = max_abs_diff(&a, &c);
        assert!(d < 1e-4, "{t:?}: token states differ by {d:e} in a batch");
    }
    assert!(enc.encode_batch(&[]).unwrap().is_empty());
}

#[test]
fn empty_text_is_cls_sep() {
    let e = encoder().encode("").unwrap();
    assert_eq!(e.ids, vec![101, 102]);
    assert_eq!(e.tokens.dims(), &[2, HIDDEN]);
}

#[test]
fn long_text_is_truncated_to_max_tokens_keeping_sep() {
    let enc = encoder();
    let long = "the person walks forward slowly then turns left ".repeat(20);
    let e = enc.encode(&long).unwrap();
    assert_eq!(e.ids.len(), MAX_TOKENS);
    assert_eq!(e.ids[0], 101);
    assert_eq!(*e.ids.last().unwrap(), 102);
    assert!(e.truncated);
    assert_eq!(e.tokens.dims(), &[MAX_TOKENS, HIDDEN]);
    // Exactly MAX_TOKENS - 2 word pieces: not truncated.
    let words = vec!["walk"; MAX_TOKENS - 2].join(" ");
    let (ids, truncated) = enc.tokenize(&words).unwrap();
    assert_eq!(ids.len(), MAX_TOKENS);
    assert!(!truncated);
    let (ids, truncated) = enc.tokenize(&format!("{words} walk")).unwrap();
    assert_eq!(ids.len(), MAX_TOKENS);
    assert!(truncated);
}

#[test]
fn f16_weights_agree_with_f32() {
    let dir = encoder_dir();
    let f32_enc = encoder();
    // The browser's path: bytes in, f16 weights, computing in f32.
    let f16_enc = TextEncoder::from_bytes(
        std::fs::read(dir.join(weights::MODEL_F16)).unwrap(),
        &std::fs::read(dir.join(weights::TOKENIZER)).unwrap(),
        &std::fs::read(dir.join(weights::CONFIG)).unwrap(),
    )
    .unwrap();
    let mut worst_sentence = 0f32;
    let mut worst_cos = 1f64;
    let mut worst_tok = 0f32;
    for r in references() {
        let a = f32_enc.encode(&r.text).unwrap();
        let b = f16_enc.encode(&r.text).unwrap();
        worst_sentence = worst_sentence.max(max_abs_diff(&a.sentence, &b.sentence));
        worst_cos = worst_cos.min(cosine(&a.sentence, &b.sentence));
        let ta = a.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let tb = b.tokens.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        worst_tok = worst_tok.max(max_abs_diff(&ta, &tb));
    }
    eprintln!("f16 vs f32: sentence max |diff| {worst_sentence:e}, min cosine {worst_cos:.8}, token state max |diff| {worst_tok:e}");
    // Stated tolerance of the f16 copy (measured on these three: 1.8e-4, cosine 0.9999997, 2.5e-3):
    // sentence vectors within 1e-3 per value and cosine > 0.99999; token states within 1e-2 per value.
    assert!(worst_sentence < 1e-3, "sentence max |diff| {worst_sentence:e}");
    assert!(worst_cos > 0.99999, "cosine {worst_cos}");
    assert!(worst_tok < 1e-2, "token state max |diff| {worst_tok:e}");
    assert!(worst_tok > 0.0, "the f16 file is not f16");
}

#[test]
fn compact_weights_agree_with_f32() {
    let dir = encoder_dir();
    let f32_enc = encoder();
    let f32_bytes = std::fs::read(dir.join(weights::MODEL_F32)).unwrap();
    let compact = weights::quantized_model(&f32_bytes).unwrap();
    let installed = dir.join(weights::MODEL_QUANT);
    if installed.is_file() {
        assert_eq!(
            std::fs::read(&installed).unwrap(),
            compact,
            "the installed compact copy is not the one this code makes"
        );
    }
    // The browser's path: bytes in, widened on load, computing in f32.
    let enc = TextEncoder::from_bytes(
        compact.clone(),
        &std::fs::read(dir.join(weights::TOKENIZER)).unwrap(),
        &std::fs::read(dir.join(weights::CONFIG)).unwrap(),
    )
    .unwrap();
    let mut worst_cos = 1f64;
    let mut sum_cos = 0f64;
    let refs = references();
    // The reference sentences, then captions and paraphrases of the kind users type.
    let mut texts: Vec<String> = refs.iter().map(|r| r.text.clone()).collect();
    texts.extend(
        [
            "a person kicks with the right leg",
            "someone walks forward slowly",
            "a happy person waves both hands",
            "the man bows politely",
            "a tired old man shuffles to the left",
            "run in a circle",
            "jump",
            "a person punches twice and then steps back",
            "a person walks backwards",
            "a man dashes forward",
            "someone delivers a kick with one leg",
            "a person slashes with a sword",
            "a woman dances happily",
            "a sad person walks slowly with the head down",
            "an angry man stomps forward",
            "a proud person struts",
            "a childish person skips around",
            "an elderly person walks with small steps",
            "an exhausted runner jogs",
            "a giant walks heavily",
            "the person raises the left hand",
            "wave goodbye with the right hand",
            "a person turns right while walking",
            "a person calls someone over",
            "a person guides someone to the side",
            "someone responds with a nod",
            "a person says bye bye",
            "a musical person walks to a rhythm",
            "a feminine walk",
            "a masculine person walks confidently",
            "a youthful person walks energetically",
            "a not confident person walks hesitantly",
            "a chimpira walks with attitude",
            "walk in an S shape",
            "stop halfway and look around",
            "a person sits down on a chair",
            "crouch and then stand up",
            "the figure spins around twice",
        ]
        .map(String::from),
    );
    for t in &texts {
        let a = f32_enc.encode(t).unwrap();
        let b = enc.encode(t).unwrap();
        let c = cosine(&a.sentence, &b.sentence);
        worst_cos = worst_cos.min(c);
        sum_cos += c;
    }
    eprintln!(
        "compact ({:.1} MB) vs f32 ({:.1} MB): sentence cosine min {worst_cos:.5}, mean {:.5} over {} sentences",
        compact.len() as f64 / 1e6,
        f32_bytes.len() as f64 / 1e6,
        sum_cos / texts.len() as f64,
        texts.len()
    );
    assert!(worst_cos >= 0.995, "cosine {worst_cos}");
    assert!(compact.len() * 4 < f32_bytes.len(), "not compact: {} bytes", compact.len());
}
