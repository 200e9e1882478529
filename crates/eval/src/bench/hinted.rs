//! The hinted sections: trajectory generation with text and in-betweening with text, each
//! sampled plain, with hint projection, and with hint projection and foot locking.

use std::collections::BTreeMap;

use data::task::Task;
use generation::{HintPoint, Request};
use motion::features::FeatureRow;
use motion::skeleton::CONTROL_JOINTS;
use motion::{Pose, FPS, NUM_JOINTS};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::ctx::{
    clamp_frames, control_metrics, hint_targets, insert, joints_locked, joints_meeting, mean, Captioned, Ctx,
    SectionSeed,
};
use super::report::{row, Section};
use crate::metrics;
use crate::set::EvalClip;
use crate::Result;

/// The note of the rows sampled with hint projection.
pub(super) const PROJECTION_NOTE: &str = "same seeds; every Euler step's estimate projected onto the hint (the sampler meets it by construction: the error column checks the projection, FID and foot skating the motion around it)";

/// The note of the rows cleaned up by foot locking.
pub(super) const FOOT_LOCK_NOTE: &str = "the projected samples after foot locking (motion::footlock: a toe below 5 cm is held at its run's mean ground position, the knee re-solved by IK, frames the leg cannot hold swung off the floor; legs with a hinted knee, ankle or toe near the run are left alone)";

/// Which of the test clip's joints a hinted section's hint carries, on which frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Hint {
    /// The pelvis on every frame (100 % density).
    Pelvis,
    /// One joint of [`CONTROL_JOINTS`] per sample, in turn, on every frame.
    EachControlJoint,
    /// All joints on this many random frames (in-betweening).
    Keyframes(usize),
}

impl Hint {
    /// The hint mask of sample `k` of `frames` frames (keyframes are drawn from `rng`).
    fn mask(self, k: usize, frames: usize, rng: &mut ChaCha8Rng) -> Vec<[bool; NUM_JOINTS]> {
        match self {
            Hint::Pelvis => data::masks::pelvis(frames),
            Hint::EachControlJoint => {
                let mut row = [false; NUM_JOINTS];
                row[CONTROL_JOINTS[k % CONTROL_JOINTS.len()]] = true;
                vec![row; frames]
            }
            Hint::Keyframes(n) => {
                let keys = rand::seq::index::sample(rng, frames, n.min(frames)).into_vec();
                data::masks::keyframes_at(frames, &keys)
            }
        }
    }

    /// The prefix of the control error's figure: the error on every hinted joint and frame
    /// (with the failure rates), or on the keyframes.
    fn error_prefix(self) -> &'static str {
        match self {
            Hint::Pelvis | Hint::EachControlJoint => "",
            Hint::Keyframes(_) => "keyframe ",
        }
    }

    /// The control columns of the table ([`control_metrics`] with [`Hint::error_prefix`]).
    fn error_columns(self) -> Vec<String> {
        match self {
            Hint::Pelvis | Hint::EachControlJoint => [
                "error",
                "error 95% lo",
                "error 95% hi",
                "traj fail 0.2",
                "traj fail 0.5",
                "loc fail 0.2",
                "loc fail 0.5",
            ]
            .map(String::from)
            .to_vec(),
            Hint::Keyframes(_) => {
                ["keyframe error", "keyframe error 95% lo", "keyframe error 95% hi"].map(String::from).to_vec()
            }
        }
    }
}

/// One hinted section: trajectory generation with text or in-betweening with text.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct HintedSection {
    /// The table's title.
    pub(super) name: String,
    /// The table's protocol line.
    pub(super) protocol: String,
    pub(super) task: Task,
    pub(super) hint: Hint,
    /// Test clips sampled.
    pub(super) samples: usize,
    pub(super) seed: SectionSeed,
}

/// The keyframe counts of the in-betweening sections and their seed streams.
pub(super) const INBETWEEN: [(usize, SectionSeed); 3] =
    [(1, SectionSeed::Inbetween1), (5, SectionSeed::Inbetween5), (20, SectionSeed::Inbetween20)];

impl HintedSection {
    /// Trajectory generation with the pelvis on every frame.
    pub(super) fn trajectory_pelvis(samples: usize) -> Self {
        HintedSection {
            name: "Trajectory generation (pelvis)".into(),
            protocol: "text + the test clip's pelvis on 100 % of frames".into(),
            task: Task::TextTrajectory,
            hint: Hint::Pelvis,
            samples,
            seed: SectionSeed::TrajectoryPelvis,
        }
    }

    /// Trajectory generation with each control joint in turn on every frame.
    pub(super) fn trajectory_all_joints(samples: usize) -> Self {
        HintedSection {
            name: "Trajectory generation (all joints)".into(),
            protocol: format!("text + one control joint of {CONTROL_JOINTS:?} per sample in turn (100 % of frames); figures averaged over the joints"),
            task: Task::TextTrajectory,
            hint: Hint::EachControlJoint,
            samples,
            seed: SectionSeed::TrajectoryAllJoints,
        }
    }

    /// In-betweening with all joints on `keyframes` random frames.
    pub(super) fn inbetween(samples: usize, keyframes: usize, seed: SectionSeed) -> Self {
        HintedSection {
            name: format!("In-betweening ({keyframes} keyframe{})", if keyframes == 1 { "" } else { "s" }),
            protocol: format!("text + all 22 joints of the test clip on {keyframes} random frames"),
            task: Task::TextInbetween,
            hint: Hint::Keyframes(keyframes),
            samples,
            seed,
        }
    }
}

/// Trajectory generation (with text) or in-betweening (with text): hint from the test clip's
/// joints as `s.hint` says.
pub(super) fn hinted_section(c: &mut Ctx, s: &HintedSection) -> Result<Section> {
    let set = c.set;
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed(s.seed, 0));
    let Captioned { picked, captions, keys, text_emb } = c.captioned(s.samples, &mut rng)?;
    let frames: Vec<usize> =
        picked.iter().map(|&i| clamp_frames(set.test[i].features.len()).min(set.test[i].features.len())).collect();
    let masks: Vec<Vec<[bool; NUM_JOINTS]>> =
        picked.iter().zip(&frames).enumerate().map(|(k, (_, &f))| s.hint.mask(k, f, &mut rng)).collect();
    let hints: Vec<&[Pose]> = picked.iter().map(|&i| set.test[i].joints.as_slice()).collect();
    // `meet`: the rows were projected onto the hint, so the shown motions meet it again.
    let keyframed = matches!(s.task, Task::Inbetween | Task::TextInbetween);
    // `locked`: foot locking cleaned them up, so the shown motions keep the planted feet too.
    let score = |c: &Ctx,
                 rows: &[&[FeatureRow]],
                 meet: bool,
                 locked: bool,
                 rng: &mut ChaCha8Rng|
     -> Result<BTreeMap<String, f64>> {
        let emb = c.embed(rows)?;
        let mut m = BTreeMap::new();
        insert(&mut m, "FID", c.fid_real(&emb));
        if let Ok((r, _)) = metrics::r_precision(&text_emb, &emb, &keys, 32, rng) {
            insert(&mut m, "R@3", r[2]);
        }
        if let Ok(d) = metrics::diversity(&emb, 300, rng) {
            insert(&mut m, "Diversity", d);
        }
        let joints: Vec<Vec<Pose>> = rows
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let targets = if meet { hint_targets(hints[k], &masks[k]) } else { Vec::new() };
                // In-betweening pins the clip's poses: the shown motion takes that figure.
                let skeleton: &[Pose] = if meet && keyframed { hints[k] } else { &[] };
                if locked {
                    joints_locked(r, &targets, skeleton)
                } else {
                    joints_meeting(r, &targets, skeleton)
                }
            })
            .collect();
        insert(&mut m, "foot skating", mean(joints.iter().map(|j| metrics::foot_skating_ratio(j, FPS))));
        control_metrics(&mut m, &joints, &hints, &masks, s.hint.error_prefix())?;
        Ok(m)
    };
    let mut rows = Vec::new();
    let gt: Vec<&[FeatureRow]> = picked.iter().map(|&i| set.test[i].features.as_slice()).collect();
    rows.push(row("ground truth", gt.len(), score(c, &gt, false, false, &mut rng)?, None));
    let nn: Vec<&EvalClip> = captions.iter().map(|s| c.retrieve(s)).collect::<Result<_>>()?;
    let nn_rows: Vec<&[FeatureRow]> = nn.iter().map(|cl| cl.features.as_slice()).collect();
    rows.push(row(
        "nearest-neighbour retrieval",
        nn_rows.len(),
        score(c, &nn_rows, false, false, &mut rng)?,
        Some("control error over the frames the retrieved clip covers".into()),
    ));
    let mut gen = Vec::new();
    let mut projected = Vec::new();
    let mut locked = Vec::new();
    for k in 0..picked.len() {
        let mut req = Request {
            text_tokens: Some(c.tokens(&captions[k])?),
            frames: frames[k],
            steps: c.opts.steps,
            seed: c.seed(s.seed, k),
            guidance: c.opts.hint_guidance.map(|g| vec![g]),
            ..Default::default()
        };
        add_hint(&mut req, s.task, &set.test[picked[k]], &masks[k]);
        gen.push(c.generate(s.task, &req)?);
        req.hint_projection = true;
        let p = c.generate(s.task, &req)?;
        // Foot locking is a clean-up of the finished motion: the same projected sample, locked.
        let mut l = p.clone();
        c.gen.lock_feet(&mut l, &req)?;
        projected.push(p);
        locked.push(l);
    }
    let g_rows: Vec<&[FeatureRow]> = gen.iter().map(|r| r.as_slice()).collect();
    rows.push(row("model", g_rows.len(), score(c, &g_rows, false, false, &mut rng)?, None));
    let p_rows: Vec<&[FeatureRow]> = projected.iter().map(|r| r.as_slice()).collect();
    rows.push(row(
        "model + hint projection",
        p_rows.len(),
        score(c, &p_rows, true, false, &mut rng)?,
        Some(PROJECTION_NOTE.into()),
    ));
    let l_rows: Vec<&[FeatureRow]> = locked.iter().map(|r| r.as_slice()).collect();
    rows.push(row(
        "model + hint projection + foot lock",
        l_rows.len(),
        score(c, &l_rows, true, true, &mut rng)?,
        Some(FOOT_LOCK_NOTE.into()),
    ));
    let mut columns: Vec<String> = ["FID", "R@3", "Diversity", "foot skating"].map(String::from).to_vec();
    columns.extend(s.hint.error_columns());
    let protocol = match c.opts.hint_guidance {
        Some(g) => format!("{}; guidance λ_C {g}", s.protocol),
        None => s.protocol.clone(),
    };
    Ok(Section { name: s.name.clone(), task: s.task.cli_name().into(), protocol, columns, rows })
}

/// Puts the hint of `clip` on `mask` over the request's first `req.frames` frames into `req`:
/// keyframes, their poses and the clip's rows as the source for the in-betweening tasks, hint
/// points otherwise.
fn add_hint(req: &mut Request, task: Task, clip: &EvalClip, mask: &[[bool; NUM_JOINTS]]) {
    let (frames, joints) = (req.frames, &clip.joints);
    if matches!(task, Task::Inbetween | Task::TextInbetween) {
        req.keyframes = Some((0..frames).filter(|&t| mask[t].iter().any(|&b| b)).collect());
        req.keyframe_poses = Some(joints[..frames].to_vec());
        req.source = Some(clip.features[..frames].to_vec());
    } else {
        let mut pts = Vec::new();
        for t in 0..frames {
            for j in 0..NUM_JOINTS {
                if mask[t][j] {
                    pts.push(HintPoint::at(t, j, joints[t][j]));
                }
            }
        }
        req.hint_points = Some(pts);
    }
}
