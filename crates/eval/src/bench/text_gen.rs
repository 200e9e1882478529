//! Text generation: ground truth, the nearest-neighbour retrieval baseline and the model on
//! test captions (FID, R-precision, MM-Dist, Diversity, MultiModality).

use std::collections::BTreeMap;

use data::task::Task;
use generation::Request;
use motion::features::FeatureRow;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::ctx::{clamp_frames, insert, Captioned, Ctx, SectionSeed};
use super::report::{row, Section};
use crate::metrics;
use crate::set::EvalClip;
use crate::Result;

/// Text generation.
pub(super) fn text_generation(c: &mut Ctx) -> Result<Section> {
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed(SectionSeed::Text, 0));
    let Captioned { picked, captions, keys, text_emb } = c.captioned(c.opts.text, &mut rng)?;
    let mut rows = Vec::new();
    // Ground truth.
    let gt: Vec<&[FeatureRow]> = picked.iter().map(|&i| c.set.test[i].features.as_slice()).collect();
    let gt_emb = c.embed(&gt)?;
    let mut m = BTreeMap::new();
    c.text_metrics(&mut m, &text_emb, &gt_emb, &keys, &mut rng);
    rows.push(row("ground truth", picked.len(), m, None));
    // Retrieval.
    let nn: Vec<&EvalClip> = captions.iter().map(|s| c.retrieve(s)).collect::<Result<_>>()?;
    let nn_rows: Vec<&[FeatureRow]> = nn.iter().map(|cl| cl.features.as_slice()).collect();
    let nn_emb = c.embed(&nn_rows)?;
    let mut m = BTreeMap::new();
    c.text_metrics(&mut m, &text_emb, &nn_emb, &keys, &mut rng);
    insert(&mut m, "MultiModality", 0.0);
    rows.push(row(
        "nearest-neighbour retrieval",
        picked.len(),
        m,
        Some("deterministic: one motion per text, MultiModality 0".into()),
    ));
    // Model.
    let mut gen = Vec::new();
    for (k, (&i, cap)) in picked.iter().zip(&captions).enumerate() {
        let req = Request {
            text_tokens: Some(c.tokens(cap)?),
            frames: clamp_frames(c.set.test[i].features.len()),
            steps: c.opts.steps,
            seed: c.seed(SectionSeed::Text, k),
            ..Default::default()
        };
        gen.push(c.generate(Task::Text, &req)?);
    }
    let g_rows: Vec<&[FeatureRow]> = gen.iter().map(|r| r.as_slice()).collect();
    let g_emb = c.embed(&g_rows)?;
    let mut m = BTreeMap::new();
    c.text_metrics(&mut m, &text_emb, &g_emb, &keys, &mut rng);
    // MultiModality: mm_gens generations of the first mm_texts captions.
    let mut per_text = Vec::new();
    for (t, cap) in captions.iter().take(c.opts.mm_texts).enumerate() {
        let frames = clamp_frames(c.set.test[picked[t]].features.len());
        let mut g = Vec::new();
        for s in 0..c.opts.mm_gens {
            let req = Request {
                text_tokens: Some(c.tokens(cap)?),
                frames,
                steps: c.opts.steps,
                seed: c.seed(SectionSeed::MultiModality, t * 1000 + s),
                ..Default::default()
            };
            g.push(c.generate(Task::Text, &req)?);
        }
        let r: Vec<&[FeatureRow]> = g.iter().map(|r| r.as_slice()).collect();
        per_text.push(c.embed(&r)?);
    }
    if let Ok(mm) = metrics::multimodality(&per_text, c.opts.mm_draws, &mut rng) {
        insert(&mut m, "MultiModality", mm);
    }
    let note = format!("MultiModality over {} texts x {} generations", per_text.len(), c.opts.mm_gens);
    rows.push(row("model", gen.len(), m, Some(note)));
    Ok(Section {
        name: "Text generation".into(),
        task: "text".into(),
        protocol: "test captions (one per clip, 32 distinct keys per group), ground-truth lengths; FID against all single test clips".into(),
        columns: ["FID", "R@1", "R@2", "R@3", "MM-Dist", "Diversity", "MultiModality"].map(String::from).to_vec(),
        rows,
    })
}
