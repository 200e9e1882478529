//! The hinted sections: trajectory generation with text and in-betweening with text, each
//! sampled plain, with hint projection, and with hint projection and foot locking.

use std::collections::BTreeMap;

use data::task::Task;
use generation::{HintPoint, Request};
use motion::features::FeatureRow;
use motion::{Pose, FPS, NUM_JOINTS};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use text::HIDDEN;

use super::ctx::{clamp_frames, control_metrics, insert, joints_of, mean, Ctx};
use super::report::{row, Section};
use crate::metrics;
use crate::set::EvalClip;
use crate::Result;

/// The note of the rows sampled with hint projection.
pub(super) const PROJECTION_NOTE: &str = "same seeds; every Euler step's estimate projected onto the hint (the sampler meets it by construction: the error column checks the projection, FID and foot skating the motion around it)";

/// The note of the rows cleaned up by foot locking.
pub(super) const FOOT_LOCK_NOTE: &str = "the projected samples after foot locking (motion::footlock: a toe below 5 cm is held at its run's mean ground position, the knee re-solved by IK; legs with a hinted knee, ankle or toe near the run are left alone)";

/// The hint mask of sample `k` of `frames` frames.
type MaskFn<'a> = dyn Fn(usize, usize, &mut ChaCha8Rng) -> Vec<[bool; NUM_JOINTS]> + 'a;

/// Trajectory generation (with text) or in-betweening (with text): hint from the test clip's
/// joints on `mask_of(i, frames)`.
#[allow(clippy::too_many_arguments)]
pub(super) fn hinted_section(
    c: &mut Ctx,
    section: u64,
    n: usize,
    task: Task,
    name: String,
    protocol: String,
    error_name: &str,
    mask_of: &MaskFn<'_>,
) -> Result<Section> {
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed(section, 0));
    let picked = c.pick_captioned(n, &mut rng);
    let captions: Vec<String> = picked
        .iter()
        .map(|&i| {
            let cs = &c.set.test[i].captions;
            cs[rng.random_range(0..cs.len())].clone()
        })
        .collect();
    let keys: Vec<String> = picked.iter().map(|&i| c.set.test[i].key.clone()).collect();
    let sents: Vec<[f32; HIDDEN]> = captions.iter().map(|s| c.sentence(s)).collect::<Result<_>>()?;
    let text_emb = c.ev.embed_sentences(&sents)?;
    let frames: Vec<usize> =
        picked.iter().map(|&i| clamp_frames(c.set.test[i].features.len()).min(c.set.test[i].features.len())).collect();
    let masks: Vec<Vec<[bool; NUM_JOINTS]>> =
        picked.iter().zip(&frames).enumerate().map(|(k, (_, &f))| mask_of(k, f, &mut rng)).collect();
    let hints: Vec<&[Pose]> = picked.iter().map(|&i| c.set.test[i].joints.as_slice()).collect();
    let score = |c: &Ctx, rows: &[&[FeatureRow]], rng: &mut ChaCha8Rng| -> Result<BTreeMap<String, f64>> {
        let emb = c.embed(rows)?;
        let mut m = BTreeMap::new();
        insert(&mut m, "FID", c.fid_real(&emb));
        if let Ok((r, _)) = metrics::r_precision(&text_emb, &emb, &keys, 32, rng) {
            insert(&mut m, "R@3", r[2]);
        }
        if let Ok(d) = metrics::diversity(&emb, 300, rng) {
            insert(&mut m, "Diversity", d);
        }
        let joints: Vec<Vec<Pose>> = rows.iter().map(|r| joints_of(r)).collect();
        insert(&mut m, "foot skating", mean(joints.iter().map(|j| metrics::foot_skating_ratio(j, FPS))));
        control_metrics(&mut m, &joints, &hints, &masks, if error_name == "error" { "" } else { "keyframe " })?;
        Ok(m)
    };
    let mut rows = Vec::new();
    let gt: Vec<&[FeatureRow]> = picked.iter().map(|&i| c.set.test[i].features.as_slice()).collect();
    rows.push(row("ground truth", gt.len(), score(c, &gt, &mut rng)?, None));
    let nn: Vec<&EvalClip> = captions.iter().map(|s| c.retrieve(s)).collect::<Result<_>>()?;
    let nn_rows: Vec<&[FeatureRow]> = nn.iter().map(|cl| cl.features.as_slice()).collect();
    rows.push(row(
        "nearest-neighbour retrieval",
        nn_rows.len(),
        score(c, &nn_rows, &mut rng)?,
        Some("control error over the frames the retrieved clip covers".into()),
    ));
    let mut gen = Vec::new();
    let mut projected = Vec::new();
    let mut locked = Vec::new();
    for k in 0..picked.len() {
        let i = picked[k];
        let joints = &c.set.test[i].joints;
        let keyframe_task = matches!(task, Task::Inbetween | Task::TextInbetween);
        let mut req = Request {
            text_tokens: Some(c.tokens(&captions[k])?),
            frames: frames[k],
            steps: c.opts.steps,
            seed: c.seed(section, k),
            ..Default::default()
        };
        if keyframe_task {
            req.keyframes = Some((0..frames[k]).filter(|&t| masks[k][t].iter().any(|&b| b)).collect());
            req.keyframe_poses = Some(joints[..frames[k]].to_vec());
            req.source = Some(c.set.test[i].features[..frames[k]].to_vec());
        } else {
            let mut pts = Vec::new();
            for t in 0..frames[k] {
                for j in 0..NUM_JOINTS {
                    if masks[k][t][j] {
                        pts.push(HintPoint { frame: t, joint: j, position: joints[t][j] });
                    }
                }
            }
            req.hint_points = Some(pts);
        }
        gen.push(c.generate(task, &req)?);
        req.hint_projection = true;
        let p = c.generate(task, &req)?;
        // Foot locking is a clean-up of the finished motion: the same projected sample, locked.
        let mut l = p.clone();
        c.gen.lock_feet(&mut l, &req)?;
        projected.push(p);
        locked.push(l);
    }
    let g_rows: Vec<&[FeatureRow]> = gen.iter().map(|r| r.as_slice()).collect();
    rows.push(row("model", g_rows.len(), score(c, &g_rows, &mut rng)?, None));
    let p_rows: Vec<&[FeatureRow]> = projected.iter().map(|r| r.as_slice()).collect();
    rows.push(row("model + hint projection", p_rows.len(), score(c, &p_rows, &mut rng)?, Some(PROJECTION_NOTE.into())));
    let l_rows: Vec<&[FeatureRow]> = locked.iter().map(|r| r.as_slice()).collect();
    rows.push(row(
        "model + hint projection + foot lock",
        l_rows.len(),
        score(c, &l_rows, &mut rng)?,
        Some(FOOT_LOCK_NOTE.into()),
    ));
    let err_cols: Vec<String> = if error_name == "error" {
        ["error", "traj fail 0.2", "traj fail 0.5", "loc fail 0.2", "loc fail 0.5"].map(String::from).to_vec()
    } else {
        vec!["keyframe error".to_string()]
    };
    let mut columns: Vec<String> = ["FID", "R@3", "Diversity", "foot skating"].map(String::from).to_vec();
    columns.extend(err_cols);
    Ok(Section { name, task: task.cli_name().into(), protocol, columns, rows })
}
