//! Style transfer on the test TS triplets (SRA, CRA, TSI, FID).

use std::collections::{BTreeMap, HashSet};

use data::pairs::PairKind;
use data::task::Task;
use generation::{Request, MAX_FRAMES};
use motion::features::FeatureRow;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::ctx::{clamp_frames, insert, joints_of, mean, Ctx, SectionSeed};
use super::report::{row, Row, Section};
use crate::metrics;
use crate::{EvalError, Result};

/// Style transfer: SRA/CRA/TSI/FID of the targets and of the content clips themselves; the
/// model's row only when the checkpoint has a style encoder.
pub(super) fn style_section(c: &mut Ctx, has_style: bool) -> Result<Section> {
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed(SectionSeed::Style, 0));
    let mut idx: Vec<usize> = (0..c.set.test_pairs.len())
        .filter(|&k| c.set.test_pairs[k].kind == PairKind::TS && c.set.test_pairs[k].style.is_some())
        .collect();
    idx.shuffle(&mut rng);
    idx.truncate(c.opts.style);
    let columns: Vec<String> = ["SRA", "CRA", "TSI", "FID"].map(String::from).to_vec();
    let mut rows = Vec::new();
    let mut style_real: Option<metrics::FidReference> = None;
    if !idx.is_empty() {
        let want_style: Vec<usize> =
            idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].style.unwrap_or(0)].style.unwrap_or(0)).collect();
        let want_content: Vec<usize> =
            idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].source].content.unwrap_or(0)).collect();
        let styles: HashSet<usize> = want_style.iter().copied().collect();
        let real: Vec<&[FeatureRow]> = c
            .set
            .test
            .iter()
            .filter(|cl| cl.single && cl.style.is_some_and(|s| styles.contains(&s)))
            .map(|cl| cl.features.as_slice())
            .collect();
        let real_ref = metrics::FidReference::new(&c.embed(&real)?).ok();
        style_real = real_ref.clone();
        let score = |rows: &[&[FeatureRow]]| -> Result<BTreeMap<String, f64>> {
            let mut m = BTreeMap::new();
            insert(&mut m, "SRA", metrics::accuracy(&c.ev.classify_style(rows)?, &want_style)?);
            insert(&mut m, "CRA", metrics::accuracy(&c.ev.classify_content(rows)?, &want_content)?);
            let tsi: Vec<f64> = rows
                .iter()
                .zip(&idx)
                .map(|(r, &k)| metrics::tsi(&joints_of(r), &c.set.test[c.set.test_pairs[k].source].joints))
                .collect::<Result<_>>()?;
            insert(&mut m, "TSI", mean(tsi.into_iter()));
            insert(&mut m, "FID", real_ref.as_ref().and_then(|r| r.fid(&c.embed(rows).ok()?).ok()).unwrap_or(f64::NAN));
            Ok(m)
        };
        let targets: Vec<&[FeatureRow]> =
            idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].target].features.as_slice()).collect();
        rows.push(row("ground truth (target)", targets.len(), score(&targets)?, None));
        let sources: Vec<&[FeatureRow]> =
            idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].source].features.as_slice()).collect();
        rows.push(row("source itself", sources.len(), score(&sources)?, None));
    }
    if !has_style {
        rows.push(row("model", 0, BTreeMap::new(), Some("not available: checkpoint has no style encoder".into())));
    } else if !idx.is_empty() {
        rows.push(style_model_row(c, &idx, style_real.as_ref())?);
    }
    Ok(Section {
        name: "Style transfer".into(),
        task: Task::StyleTransfer.cli_name().into(),
        protocol: format!("{} test TS triplets; SRA: style classifier vs the style clip's label; CRA: content classifier vs the content clip's label; TSI vs the content clip; FID against the test clips of those styles", idx.len()),
        columns,
        rows,
    })
}

/// The model's row: each content clip through the source stream with the style clip's
/// embedding as the style (`style_real`: the FID reference of the test clips of those styles);
/// a row without figures when the generator refuses the task.
fn style_model_row(c: &mut Ctx, idx: &[usize], style_real: Option<&metrics::FidReference>) -> Result<Row> {
    let mut gen = Vec::new();
    let mut refused = None;
    for (n, &k) in idx.iter().enumerate() {
        let p = &c.set.test_pairs[k];
        let content = &c.set.test[p.source].features;
        let content = &content[..content.len().min(MAX_FRAMES)];
        let style_rows = &c.set.test[p.style.unwrap_or(0)].features;
        let emb = c.gen.style_embedding(style_rows)?;
        let req = Request {
            source: Some(content.to_vec()),
            style: Some(emb),
            frames: clamp_frames(content.len()),
            steps: c.opts.steps,
            seed: c.seed(SectionSeed::Style, n),
            ..Default::default()
        };
        match c.generate(Task::StyleTransfer, &req) {
            Ok(r) => gen.push(r),
            Err(EvalError::Generation(e)) => {
                refused = Some(e.to_string());
                break;
            }
            Err(e) => return Err(e),
        }
    }
    match refused {
        Some(why) => Ok(row("model", 0, BTreeMap::new(), Some(format!("not available: {why}")))),
        None => {
            let g: Vec<&[FeatureRow]> = gen.iter().map(|r| r.as_slice()).collect();
            let want_style: Vec<usize> =
                idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].style.unwrap_or(0)].style.unwrap_or(0)).collect();
            let want_content: Vec<usize> =
                idx.iter().map(|&k| c.set.test[c.set.test_pairs[k].source].content.unwrap_or(0)).collect();
            let mut m = BTreeMap::new();
            insert(&mut m, "SRA", metrics::accuracy(&c.ev.classify_style(&g)?, &want_style)?);
            insert(&mut m, "CRA", metrics::accuracy(&c.ev.classify_content(&g)?, &want_content)?);
            let tsi: Vec<f64> = g
                .iter()
                .zip(idx)
                .map(|(r, &k)| metrics::tsi(&joints_of(r), &c.set.test[c.set.test_pairs[k].source].joints))
                .collect::<Result<_>>()?;
            insert(&mut m, "TSI", mean(tsi.into_iter()));
            if let Some(r) = style_real {
                insert(&mut m, "FID", r.fid(&c.embed(&g)?).unwrap_or(f64::NAN));
            }
            Ok(row("model", g.len(), m, None))
        }
    }
}
