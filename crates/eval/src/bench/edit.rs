//! The editing sections: text editing and trajectory editing on the test edit pairs (retrieval
//! of the generated motion to the target and to the source, FID to the targets, control error).

use std::collections::BTreeMap;

use data::pairs::PairKind;
use data::task::Task;
use generation::{HintPoint, Request, MAX_FRAMES, MIN_FRAMES};
use motion::features::FeatureRow;
use motion::{Pose, NUM_JOINTS};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::ctx::{clamp_frames, control_metrics, hint_targets, insert, joints_meeting, Ctx, SectionSeed};
use super::hinted::PROJECTION_NOTE;
use super::report::{row, Row, Section};
use crate::metrics;
use crate::{EvalError, Result};

/// The edit pairs of a section: `n` seeded test pairs of kinds ES, EM, ER, EC whose source and
/// target fit the model's lengths.
pub(super) fn pick_edits(c: &Ctx, n: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..c.set.test_pairs.len())
        .filter(|&k| {
            let p = &c.set.test_pairs[k];
            let src_len =
                p.source_range.map(|r| r[1].saturating_sub(r[0])).unwrap_or(c.set.test[p.source].features.len());
            matches!(p.kind, PairKind::ES | PairKind::EM | PairKind::ER | PairKind::EC)
                && !p.texts.is_empty()
                && (4..=MAX_FRAMES).contains(&src_len)
                && c.set.test[p.target].features.len() >= MIN_FRAMES
        })
        .collect();
    idx.shuffle(rng);
    idx.truncate(n);
    idx
}

pub(super) fn source_rows(c: &Ctx, k: usize) -> Vec<FeatureRow> {
    let p = &c.set.test_pairs[k];
    let f = &c.set.test[p.source].features;
    match p.source_range {
        Some([a, b]) => f[a.min(f.len())..b.min(f.len())].to_vec(),
        None => f.clone(),
    }
}

/// Text editing (`Task::TextEdit`) or trajectory editing (`Task::TrajectoryEdit`).
pub(super) fn edit_section(c: &mut Ctx, task: Task) -> Result<Section> {
    let trajectory = task == Task::TrajectoryEdit;
    let section = if trajectory { SectionSeed::TrajectoryEdit } else { SectionSeed::TextEdit };
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed(section, 0));
    let picked = pick_edits(c, c.opts.edit, &mut rng);
    if picked.len() < 2 {
        return Err(EvalError::Data(format!("{} usable test edit pairs", picked.len())));
    }
    let targets: Vec<&[FeatureRow]> = picked
        .iter()
        .map(|&k| {
            let f = &c.set.test[c.set.test_pairs[k].target].features;
            &f[..f.len().min(MAX_FRAMES)]
        })
        .collect();
    let sources: Vec<Vec<FeatureRow>> = picked.iter().map(|&k| source_rows(c, k)).collect();
    let source_joints: Vec<Vec<Pose>> = sources.iter().map(|s| motion::features::recover_joints(s)).collect();
    let t_emb = c.embed(&targets)?;
    let t_ref = metrics::FidReference::new(&t_emb).ok();
    let s_refs: Vec<&[FeatureRow]> = sources.iter().map(|s| s.as_slice()).collect();
    let s_emb = c.embed(&s_refs)?;
    // Trajectory edits: the target's pelvis on every frame.
    let masks: Vec<Vec<[bool; NUM_JOINTS]>> = targets.iter().map(|t| data::masks::pelvis(t.len())).collect();
    let hints: Vec<&[Pose]> =
        picked.iter().map(|&k| c.set.test[c.set.test_pairs[k].target].joints.as_slice()).collect();
    // `generated`: the model's edits (shown on their source's figure); `meet`: the rows were
    // projected onto the hint, so the shown motions meet it again.
    let score = |rows: &[&[FeatureRow]],
                 emb: &[Vec<f32>],
                 generated: bool,
                 meet: bool,
                 rng: &mut ChaCha8Rng|
     -> Result<BTreeMap<String, f64>> {
        let mut m = BTreeMap::new();
        let to_t = metrics::edit_retrieval(emb, &t_emb, 32, rng)?;
        let to_s = metrics::edit_retrieval(emb, &s_emb, 32, rng)?;
        for k in 0..3 {
            insert(&mut m, &format!("->target R@{}", k + 1), to_t.r_at[k]);
        }
        insert(&mut m, "->target AvgR", to_t.avg_rank);
        insert(&mut m, "->source R@1", to_s.r_at[0]);
        insert(&mut m, "->source AvgR", to_s.avg_rank);
        insert(&mut m, "FID", t_ref.as_ref().and_then(|r| r.fid(emb).ok()).unwrap_or(f64::NAN));
        if trajectory {
            let joints: Vec<Vec<Pose>> = rows
                .iter()
                .enumerate()
                .map(|(k, r)| {
                    let targets = if meet { hint_targets(hints[k], &masks[k]) } else { Vec::new() };
                    // A generated edit keeps the figure of its source.
                    let skeleton: &[Pose] = if generated { &source_joints[k] } else { &[] };
                    joints_meeting(r, &targets, skeleton)
                })
                .collect();
            control_metrics(&mut m, &joints, &hints, &masks, "")?;
        }
        Ok(m)
    };
    let mut rows = Vec::new();
    rows.push(row("ground truth (target)", targets.len(), score(&targets, &t_emb, false, false, &mut rng)?, None));
    rows.push(row("source itself", s_refs.len(), score(&s_refs, &s_emb, false, false, &mut rng)?, None));
    let mut gen = Vec::new();
    let mut projected = Vec::new();
    for (n, &k) in picked.iter().enumerate() {
        let p = &c.set.test_pairs[k];
        let frames = clamp_frames(targets[n].len());
        let mut req = Request {
            source: Some(sources[n].clone()),
            frames,
            steps: c.opts.steps,
            seed: c.seed(section, n),
            ..Default::default()
        };
        if trajectory {
            let tj = &c.set.test[p.target].joints;
            req.hint_points = Some((0..frames.min(tj.len())).map(|t| HintPoint::at(t, 0, tj[t][0])).collect());
        } else {
            let text = p.texts[rng.random_range(0..p.texts.len())].clone();
            req.text_tokens = Some(c.tokens(&text)?);
        }
        gen.push(c.generate(task, &req)?);
        if trajectory {
            req.hint_projection = true;
            projected.push(c.generate(task, &req)?);
        }
    }
    let g_rows: Vec<&[FeatureRow]> = gen.iter().map(|r| r.as_slice()).collect();
    let g_emb = c.embed(&g_rows)?;
    rows.push(row("model", g_rows.len(), score(&g_rows, &g_emb, true, false, &mut rng)?, None));
    if trajectory {
        let p_rows: Vec<&[FeatureRow]> = projected.iter().map(|r| r.as_slice()).collect();
        let p_emb = c.embed(&p_rows)?;
        rows.push(row(
            "model + hint projection",
            p_rows.len(),
            score(&p_rows, &p_emb, true, true, &mut rng)?,
            Some(PROJECTION_NOTE.into()),
        ));
    }
    Ok(edit_table(c, task, &picked, rows))
}

/// The section of the edit rows: the columns and the protocol (the pairs' kinds).
fn edit_table(c: &Ctx, task: Task, picked: &[usize], rows: Vec<Row>) -> Section {
    let trajectory = task == Task::TrajectoryEdit;
    let mut kinds: BTreeMap<String, usize> = BTreeMap::new();
    for &k in picked {
        *kinds.entry(c.set.test_pairs[k].kind.to_string()).or_default() += 1;
    }
    let mut columns: Vec<String> =
        ["->target R@1", "->target R@2", "->target R@3", "->target AvgR", "->source R@1", "->source AvgR", "FID"]
            .map(String::from)
            .to_vec();
    if trajectory {
        columns.extend(["error", "error 95% lo", "error 95% hi"].map(String::from));
    }
    Section {
        name: if trajectory { "Trajectory editing" } else { "Text editing" }.into(),
        task: task.cli_name().into(),
        protocol: format!(
            "test edit pairs {kinds:?}; retrieval in batches of {} (cosine); FID against the targets{}",
            32.min(picked.len()),
            if trajectory { "; hint: the target's pelvis on every frame" } else { "; one edit text per pair" }
        ),
        columns,
        rows,
    }
}
