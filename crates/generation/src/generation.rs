//! One generation: a checked [`Request`] turned into the sampler's conditions, stepped with hint
//! projection, then denormalised, foot-locked and recovered.

use candle_core::{DType, Tensor};
use data::masks::{self, HINT_DIM};
use data::task::{CfgRule, Task};
use mft::sampler::{Guidance, SampleRequest, Sampler, StackMode};
use motion::constraints::JointTarget;
use motion::features::{self, FeatureRow, FEATURE_DIM};
use motion::{JointMotion, NUM_JOINTS};

use crate::bundle::{Model, TEXT_DIM};
use crate::request::{HintPoint, PathMode, Placement, Request, MAX_FRAMES, MIN_FRAMES};
use crate::{GenerationError, Result};

fn bad(what: &'static str, message: impl Into<String>) -> GenerationError {
    GenerationError::input(what, message)
}

/// A generation in progress: call [`Generation::step`] until it returns true (or hand the
/// sampler to a whole-loop runtime and [`Generation::complete_with`] its result), then
/// [`Generation::finish_rows`] or [`Generation::finish`].
pub struct Generation {
    task: Task,
    sampler: Sampler,
    /// Hint projection targets (empty: no projection).
    targets: Vec<JointTarget>,
    /// Foot locking of the result: the hinted points whose legs it must not move; `None`: off.
    foot_lock: Option<Vec<JointTarget>>,
    placement: Option<Placement>,
    /// Whether the steps so far were projected (false after a whole-loop sample).
    projected: bool,
    /// The floor path (x, z per frame) the result's root is carried along ([`PathMode::Warp`]);
    /// the sampler then generates from the text alone.
    warp: Option<Vec<[f32; 2]>>,
    /// `auto` only: where the text's motion does not travel (no gait to carry), the path's
    /// points it is projected onto instead.
    warp_fallback: Vec<JointTarget>,
    /// The figure whose skeleton the shown motion takes: the pinned poses of in-betweening, else
    /// the source motion of an edit (its joints); empty for a new motion (its own skeleton).
    skeleton: Vec<motion::Pose>,
}

/// A finished generation: the rows and how the path was followed.
#[derive(Clone, Debug)]
pub struct Finished {
    /// Raw feature rows (frames, 263).
    pub rows: Vec<FeatureRow>,
    /// The root was warped onto the drawn path ([`PathMode::Warp`]).
    pub warped: bool,
    /// Frames at the end where the path outran the generated walk (the pose is held there);
    /// all frames where the text's motion did not travel and its root was moved onto the path.
    pub glide_frames: usize,
    /// Frames that repeat the text's last gait cycle because the path needed more walk than it
    /// has ([`motion::pathwarp::GaitCycle`]): 0 when the walk was long enough.
    pub repeated_frames: usize,
    /// The joint targets the rows were projected onto, in the rows' own frame: the shown motion
    /// meets them again inside its rigid skeleton ([`Shown`]). Empty without projection.
    pub targets: Vec<JointTarget>,
    /// Foot locking (the hinted points whose legs it leaves alone), applied to the rows and
    /// again to the shown rigid motion; `None`: off.
    pub foot_lock: Option<Vec<JointTarget>>,
    /// The figure whose skeleton the shown motion takes (an edit's source, in-betweening's pinned
    /// poses); empty: the motion's own.
    pub skeleton: Vec<motion::Pose>,
    /// Where the shown motion is placed: the frame a path was drawn in (path edits, a path that
    /// starts away from the origin); `None`: the canonical frame.
    pub placement: Option<crate::TrackFrame>,
}

/// What a user is shown of a finished generation: the recovered joints fitted onto one rigid
/// skeleton ([`motion::rigid::fit_rigid_meeting`]), hinted joints brought back onto their
/// targets inside it, and how the path was followed. This one motion is what the viewport
/// plays, the share link and the history keep, the evaluator measures and every exporter
/// (BVH, GLB, the user's rig) writes, so a file reads back as what was seen.
#[derive(Clone, Debug)]
pub struct Shown {
    pub motion: JointMotion,
    pub note: Option<String>,
    /// How far the rigid motion is from the joints the model's features recover (bones of
    /// constant length against the model's drifting ones).
    pub residual: motion::rigid::FitResidual,
    /// The largest distance of a hinted joint from its target in the shown motion, metres (0
    /// without a hint): where a rigid limb is too short to reach a point, it says by how much.
    pub target_miss_m: f32,
}

impl Shown {
    /// The shown motion of rows whose hinted joints were projected onto `targets` (empty: none),
    /// on the rigid skeleton of `skeleton` (an edited or pinned figure; empty: the motion's own),
    /// with planted feet held again where `foot_lock` (the points whose legs it leaves alone) is
    /// given: the fit moves feet the rows' foot lock held.
    pub fn of_rows(
        rows: &[FeatureRow],
        targets: &[JointTarget],
        foot_lock: Option<&[JointTarget]>,
        skeleton: &[motion::Pose],
        note: Option<String>,
    ) -> Shown {
        let model = JointMotion::new(motion::FPS, features::recover_joints(rows));
        let mut fit = motion::rigid::fit_rigid_meeting(&model, targets, skeleton);
        if let Some(keep) = foot_lock {
            // Thigh, shin and foot keep their lengths: the motion stays one rigid skeleton.
            // Contacts where the shown motion's toes are on the floor: the fit raises or lowers
            // toes a little, and a toe seen on the floor must not slide (measured: planted toes of
            // warped walks 0.175 m/s with contacts taken here, 0.240 with the rows' contacts).
            let opts = motion::footlock::FootLock::default();
            let contact = fit.motion.poses.clone();
            motion::footlock::lock_feet_on_poses(&mut fit.motion.poses, &contact, keep, &opts)
                .expect("the default foot-lock settings are valid");
            fit.residual = motion::rigid::FitResidual::between(&fit.motion.poses, &model.poses);
        }
        let target_miss_m = motion::rigid::target_miss(&fit.motion.poses, targets);
        Shown { motion: fit.motion, note, residual: fit.residual, target_miss_m }
    }

    /// How far the rigid motion is from the model's joints, in a line: mean and worst over all
    /// joints, and per joint group; and how far hinted joints are from their targets.
    pub fn fit_summary(&self) -> String {
        let (mean, worst) = self.residual.overall();
        let groups: Vec<String> =
            self.residual.groups().iter().map(|(g, m, w)| format!("{g} {:.1}/{:.1}", m * 1e3, w * 1e3)).collect();
        let miss = if self.target_miss_m > 0.0 {
            format!("; hinted joints within {:.1} mm of their targets", self.target_miss_m * 1e3)
        } else {
            String::new()
        };
        format!(
            "one rigid skeleton: {:.1} mm from the model's joints on average, {:.1} mm at most (mean/worst mm: {}){miss}",
            mean * 1e3,
            worst * 1e3,
            groups.join(", ")
        )
    }
}

impl Finished {
    /// The motion a user is shown ([`Shown`]).
    pub fn shown(&self) -> Shown {
        let mut shown =
            Shown::of_rows(&self.rows, &self.targets, self.foot_lock.as_deref(), &self.skeleton, self.note());
        if let Some(frame) = &self.placement {
            // A rigid move of the whole motion: the skeleton stays one rigid skeleton.
            shown.motion.poses.iter_mut().for_each(|q| frame.place(q));
        }
        shown
    }

    /// How the path was followed, in a user's words, where that is worth saying.
    pub fn note(&self) -> Option<String> {
        let n = self.rows.len();
        match (self.warped, self.glide_frames) {
            (true, 0) if self.repeated_frames > 0 => Some(format!(
                "the path is walked by the text's own gait; its last step cycle is repeated on the last {} of {n} frames to reach the path's end",
                self.repeated_frames
            )),
            (true, 0) => Some("the path is walked by the text's own gait".into()),
            (true, g) => Some(format!(
                "the path is walked by the text's own gait; it outruns the walk on its last {g} of {n} frames, where the pose is held: ask for a faster motion"
            )),
            (false, g) if g > 0 => Some(
                "the text's motion does not cover the path, so it is moved along it and glides: ask for a walk or a run".into(),
            ),
            _ => None,
        }
    }
}

/// The guidance of a task given the request's scales (`None`: the task's default,
/// `data::Task::default_cfg`).
pub fn guidance(task: Task, scales: Option<&[f64]>) -> Result<Guidance> {
    if let Some(g) = scales {
        if g.iter().any(|v| !v.is_finite() || v.abs() > 100.0) {
            return Err(bad("guidance", "scales must be finite, at most 100"));
        }
    }
    Ok(match (task.default_cfg(), scales) {
        (CfgRule::None, None) => Guidance::None,
        (CfgRule::None, Some(_)) => return Err(bad("guidance", format!("task {task} runs without guidance"))),
        (CfgRule::Generation { condition }, None) => Guidance::Generation { lambda_c: condition as f64 },
        (CfgRule::Generation { .. }, Some(g)) => match g {
            [c] => Guidance::Generation { lambda_c: *c },
            _ => return Err(bad("guidance", format!("task {task} takes one scale (λ_C), got {}", g.len()))),
        },
        (CfgRule::Editing { source, condition }, None) => {
            Guidance::Editing { lambda_s: source as f64, lambda_c: condition as f64 }
        }
        (CfgRule::Editing { .. }, Some(g)) => match g {
            [s] => Guidance::Editing { lambda_s: *s, lambda_c: *s },
            [s, c] => Guidance::Editing { lambda_s: *s, lambda_c: *c },
            _ => {
                return Err(bad("guidance", format!("task {task} takes λ_S,λ_C (one or two scales), got {}", g.len())))
            }
        },
    })
}

/// A new motion whose hint puts the pelvis somewhere on frame 0 starts there: the model
/// generates from the canonical origin (where the representation starts every motion), the hint
/// is moved by the start's offset, and the shown motion is placed back (a rigid translation).
/// `None` where the request has a placement already, a source (edits keep their frame), or no
/// pelvis point on frame 0 off the origin.
fn start_at_hint(req: &Request) -> Option<Request> {
    if req.placement.is_some() || req.source.is_some() {
        return None;
    }
    let points = req.hint_points.as_ref()?;
    let p0 = points.iter().find(|p| p.frame == 0 && p.joint == 0)?.position;
    let (x0, z0) = (p0[0], p0[2]);
    if !(x0.is_finite() && z0.is_finite()) || x0.hypot(z0) < 1e-3 {
        return None;
    }
    let moved = points
        .iter()
        .map(|p| HintPoint { position: [p.position[0] - x0, p.position[1], p.position[2] - z0], ..*p })
        .collect();
    Some(Request {
        hint_points: Some(moved),
        placement: Some(Placement { frame: crate::TrackFrame::translation(x0, z0), drawn: Vec::new() }),
        ..req.clone()
    })
}

impl Generation {
    /// Checks `req` against the task and the model and prepares the sampler (seeded noise).
    pub fn new(m: &Model, task: Task, req: &Request) -> Result<Generation> {
        if let Some(started) = start_at_hint(req) {
            return Generation::new(m, task, &started);
        }
        if let Some(path) = req.warp_path(task)? {
            // A motion from the text alone, whose root finish_rows carries along the path.
            let text_tokens =
                if task == Task::TextTrajectory { req.text_tokens.clone() } else { req.path_text_tokens.clone() };
            let from_text = Request {
                text_tokens,
                hint_points: None,
                path_mode: PathMode::Model,
                path_text_tokens: None,
                ..req.clone()
            };
            let mut g = Generation::new(m, Task::Text, &from_text)?;
            g.task = task;
            g.warp = Some(path);
            if req.path_mode == PathMode::Auto {
                g.warp_fallback = req.joint_targets();
            }
            return Ok(g);
        }
        let st = task.streams();
        let frames = req.frames;
        if !(MIN_FRAMES..=MAX_FRAMES).contains(&frames) {
            return Err(bad(
                "frames",
                format!("{frames} frames is out of range: {MIN_FRAMES} to {MAX_FRAMES} (2 to 9.8 s at 20 fps)"),
            ));
        }
        if req.steps == 0 || req.steps > 1000 {
            return Err(bad("steps", format!("{} Euler steps; 1 to 1000 allowed", req.steps)));
        }
        // Which inputs the task takes, and which it does not.
        let needs = |present: bool, needed: bool, what: &'static str, name: &str| -> Result<()> {
            match (present, needed) {
                (false, true) => Err(bad(what, format!("task {task} needs {name}"))),
                (true, false) => Err(bad(what, format!("task {task} does not use {name}"))),
                _ => Ok(()),
            }
        };
        let keyframe_task = matches!(task, Task::Inbetween | Task::TextInbetween);
        let trajectory_task = st.hint && !keyframe_task;
        needs(req.text_tokens.is_some(), st.text, "text", "a text")?;
        needs(req.style.is_some(), st.style, "style", "a style")?;
        if st.style && m.excluded_tasks.contains(&task) {
            return Err(bad("style", format!("task {task} was not trained in this checkpoint (its run had no style embeddings; train with --style-encoder DIR)")));
        }
        // In-betweening takes points (joint targets) next to its keyframes; the path tasks need them.
        needs(
            req.hint_points.is_some(),
            trajectory_task || (keyframe_task && req.hint_points.is_some()),
            "hint",
            "a hint (controlled joint points)",
        )?;
        needs(req.keyframes.is_some(), keyframe_task, "keyframes", "keyframes")?;
        if keyframe_task && req.keyframe_poses.is_none() {
            return Err(bad("keyframes", format!("task {task} needs the poses its keyframes pin (a source motion)")));
        }
        // In-betweening may carry the motion its keyframe poses came from; it is not a stream.
        if req.source.is_none() && st.source {
            return Err(bad("source", format!("task {task} needs a source motion")));
        }
        if req.source.is_some() && !st.source && !keyframe_task {
            return Err(bad("source", format!("task {task} does not use a source motion")));
        }
        if req.source_range.is_some() && !st.source {
            return Err(bad("range", format!("task {task} has no source to regenerate a range of")));
        }

        let dev = m.device();
        let source = match (&req.source, st.source) {
            (Some(rows), true) => {
                let ts = rows.len();
                if !(4..=MAX_FRAMES).contains(&ts) {
                    return Err(bad(
                        "source",
                        format!("the source has {ts} frames; 4 to {MAX_FRAMES} allowed (trim it first)"),
                    ));
                }
                let mut data = m.normalise(rows);
                let mut mask = vec![1f32; ts];
                if let Some((a, b)) = req.source_range {
                    if a >= b || b > ts {
                        return Err(bad("range", format!("frames {a}..{b} are not inside the motion's {ts} frames")));
                    }
                    for f in a..b {
                        mask[f] = 0.0;
                        data[f * FEATURE_DIM..(f + 1) * FEATURE_DIM].fill(0.0);
                    }
                }
                Some((Tensor::from_vec(data, (1, ts, FEATURE_DIM), dev)?, Tensor::from_vec(mask, (1, ts), dev)?))
            }
            _ => None,
        };
        let text = match &req.text_tokens {
            Some((tok, l)) => {
                if *l == 0 || *l > m.config.max_text_tokens || tok.len() != l * TEXT_DIM {
                    return Err(bad(
                        "text",
                        format!(
                            "{} token values for {l} tokens (1 to {} tokens of {TEXT_DIM})",
                            tok.len(),
                            m.config.max_text_tokens
                        ),
                    ));
                }
                Some((Tensor::from_vec(tok.clone(), (1, *l, TEXT_DIM), dev)?, Tensor::ones((1, *l), DType::F32, dev)?))
            }
            None => None,
        };
        if let Some(points) = &req.hint_points {
            if points.is_empty() {
                return Err(bad("hint", "no points"));
            }
            for p in points {
                if p.frame >= frames || p.joint >= NUM_JOINTS {
                    return Err(bad(
                        "hint",
                        format!(
                            "joint {} on frame {} is outside the clip (frames 0..{}, joints 0..{})",
                            p.joint,
                            p.frame,
                            frames - 1,
                            NUM_JOINTS - 1
                        ),
                    ));
                }
                if p.position.iter().any(|v| !v.is_finite()) {
                    return Err(bad("hint", format!("position {:?} is not finite", p.position)));
                }
            }
        }
        if let Some(keys) = &req.keyframes {
            let src = req.keyframe_poses.as_deref().unwrap_or(&[]);
            if keys.is_empty() {
                return Err(bad("keyframes", "pin at least one frame"));
            }
            for &k in keys {
                if k >= frames || k >= src.len() {
                    return Err(bad(
                        "keyframes",
                        format!(
                            "keyframe {k} is outside the target ({frames} frames) or the source motion ({} frames)",
                            src.len()
                        ),
                    ));
                }
            }
        }
        if let Some(p) = &req.placement {
            let n = req.hint_points.as_ref().map_or(0, Vec::len);
            if p.drawn.iter().any(|&(i, ..)| i >= n) {
                return Err(bad("hint", "a drawn point refers to no hint point"));
            }
        }
        let targets = req.joint_targets();
        let hint = if st.hint {
            let mut mask = vec![[false; NUM_JOINTS]; frames];
            let mut poses = vec![[[0f32; 3]; NUM_JOINTS]; frames];
            for t in &targets {
                mask[t.frame][t.joint] = true;
                poses[t.frame][t.joint] = t.position;
            }
            let (rows, valid) = masks::build_hint(&poses, &mask, &m.joint_stats.mean, &m.joint_stats.std)?;
            let data: Vec<f32> = rows.iter().flatten().copied().collect();
            let v: Vec<f32> = valid.iter().map(|&b| if b { 1.0 } else { 0.0 }).collect();
            Some((Tensor::from_vec(data, (1, frames, HINT_DIM), dev)?, Tensor::from_vec(v, (1, frames), dev)?))
        } else {
            None
        };
        let style = match &req.style {
            Some(e) => {
                if e.len() != m.config.style_dim || e.iter().any(|v| !v.is_finite()) {
                    return Err(bad(
                        "style",
                        format!(
                            "the style embedding has {} values, the model takes {} finite ones",
                            e.len(),
                            m.config.style_dim
                        ),
                    ));
                }
                Some((Tensor::from_vec(e.clone(), (1, e.len()), dev)?, Tensor::ones(1, DType::F32, dev)?))
            }
            None => None,
        };
        let sreq = SampleRequest {
            frames,
            steps: req.steps,
            guidance: guidance(task, req.guidance.as_deref())?,
            seed: req.seed,
            target_mask: None,
            instruction: m.instruction(task)?,
            uncond_instruction: Some(m.instruction(Task::Unconditional)?),
            source_instruction: Some(m.instruction(Task::Reconstruction)?),
            source,
            text,
            hint,
            style,
            stack: StackMode::Masked,
        };
        Ok(Generation {
            task,
            sampler: Sampler::new(sreq, FEATURE_DIM)?,
            foot_lock: req.foot_lock.then(|| targets.clone()),
            targets: if req.hint_projection { targets } else { Vec::new() },
            placement: req.placement.clone(),
            projected: true,
            warp: None,
            warp_fallback: Vec::new(),
            skeleton: req
                .keyframe_poses
                .clone()
                .or_else(|| req.source.as_ref().map(|s| features::recover_joints(s)))
                .unwrap_or_default(),
        })
    }

    pub fn task(&self) -> Task {
        self.task
    }

    /// Euler steps done and in all.
    pub fn progress(&self) -> (usize, usize) {
        (self.sampler.done(), self.sampler.steps())
    }

    /// The sampler (its request, passes and state), e.g. for a runtime that runs the same steps.
    pub fn sampler(&self) -> &Sampler {
        &self.sampler
    }

    /// Whether every step projects its estimate onto the hint (a runtime that evaluates the
    /// model elsewhere must then hand back each step's velocities, [`Generation::advance_with`]).
    pub fn projects(&self) -> bool {
        !self.targets.is_empty()
    }

    /// One Euler step on the candle model, the estimate projected onto the hint when asked;
    /// returns true when the last step is done.
    pub fn step(&mut self, m: &Model) -> Result<bool> {
        if self.sampler.is_done() {
            return Ok(true);
        }
        let v = self.sampler.pass_velocities(&m.model)?;
        self.advance_with(m, &v)
    }

    /// One Euler step from the pass velocities of the current state computed elsewhere (a GPU
    /// runtime running [`Sampler::stacked_input`], split by pass), with the same guidance and
    /// hint projection as [`Generation::step`]; returns true when the last step is done.
    pub fn advance_with(&mut self, m: &Model, pass_velocities: &[Tensor]) -> Result<bool> {
        if self.targets.is_empty() {
            self.sampler.advance_with(pass_velocities, None)?;
            return Ok(self.sampler.is_done());
        }
        let (targets, placement) = (&self.targets, &self.placement);
        // x̂₀ (1, T, 263) normalised → raw rows → projected → normalised again.
        let mut project = |x0: &Tensor, _sigma: f64| -> mft::Result<Tensor> {
            let mut rows = m.denormalise(&x0.flatten_all()?.to_vec1::<f32>()?);
            project_rows(&mut rows, targets, placement.as_ref())
                .map_err(|e| mft::MftError::Input { what: "hint projection", message: e.to_string() })?;
            Ok(Tensor::from_vec(m.normalise(&rows), x0.dims(), x0.device())?)
        };
        self.sampler.advance_with(pass_velocities, Some(&mut project))?;
        Ok(self.sampler.is_done())
    }

    /// Stores a finished sample (1, frames, 263) computed by a whole-loop sampler from this
    /// generation's sampler (it must not have stepped yet); its hint is projected at the end.
    pub fn complete_with(&mut self, x: Tensor) -> Result<()> {
        if self.sampler.done() != 0 {
            return Err(bad("sample", format!("the generation already ran {} steps", self.sampler.done())));
        }
        self.sampler.complete_with(x)?;
        self.projected = false;
        Ok(())
    }

    /// The raw sample at σ = 0 (1, frames, 263), normalised.
    pub fn sample(&self) -> &Tensor {
        self.sampler.x()
    }

    /// The result as raw feature rows (frames, 263): denormalised, on the hint (projected once
    /// here when the steps were not), feet locked when asked.
    pub fn finish_rows(&self, m: &Model) -> Result<Vec<FeatureRow>> {
        Ok(self.finish_detail(m)?.rows)
    }

    /// [`Generation::finish_rows`] with how the path was followed: on the hint as above, or
    /// for [`PathMode::Warp`] the text's motion carried along the path, then feet locked.
    pub fn finish_detail(&self, m: &Model) -> Result<Finished> {
        let (done, steps) = self.progress();
        if done < steps {
            return Err(GenerationError::Cancelled { step: done, steps });
        }
        let v = self.sampler.x().flatten_all()?.to_vec1::<f32>()?;
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(bad("sample", format!("non-finite value at entry {i}")));
        }
        let mut rows = m.denormalise(&v);
        let mut targets = canonical_targets(&rows, &self.targets, self.placement.as_ref()).into_owned();
        if !self.projected && !targets.is_empty() {
            project_rows(&mut rows, &targets, None)?;
        }
        let mut glide_frames = 0;
        let mut repeated_frames = 0;
        let mut warped = false;
        if let Some(path) = &self.warp {
            // `auto` keeps a warp only where the text's motion covers at least half the path.
            let auto = !self.warp_fallback.is_empty();
            match motion::pathwarp::warp_onto_path(&rows, path) {
                Ok(w) if !auto || 2 * w.glide_frames <= w.rows.len() => {
                    glide_frames = w.glide_frames;
                    repeated_frames = w.cycle.map_or(0, |c| c.repeated_frames);
                    rows = w.rows;
                    warped = true;
                }
                Err(e) if !auto => return Err(bad("path", e.to_string())),
                // The text asked for a motion that stays in place (a wave, a bow) or covers less
                // than half the path: `auto` moves its root onto the path instead, as hint
                // projection does, and plays it in its own time.
                _ => {
                    project_rows(&mut rows, &self.warp_fallback, None)?;
                    targets = self.warp_fallback.clone();
                    glide_frames = rows.len();
                }
            }
        }
        if let Some(keep) = &self.foot_lock {
            motion::footlock::lock_feet(&mut rows, keep, &motion::footlock::FootLock::default())
                .map_err(|e| bad("foot lock", e.to_string()))?;
        }
        Ok(Finished {
            rows,
            warped,
            glide_frames,
            repeated_frames,
            targets,
            foot_lock: self.foot_lock.clone(),
            skeleton: self.skeleton.clone(),
            placement: self.placement.as_ref().map(|p| p.frame),
        })
    }

    /// The result as joint positions (frames poses at 20 fps), placed into the drawn frame for
    /// path edits.
    pub fn finish(&self, m: &Model) -> Result<JointMotion> {
        Ok(self.finish_shown(m)?.motion)
    }

    /// [`Generation::finish`] with the rigid fit's residual and what a user should be told about
    /// how the path was followed ([`Shown`]).
    pub fn finish_shown(&self, m: &Model) -> Result<Shown> {
        Ok(self.finish_detail(m)?.shown())
    }
}

/// `targets` in the rows' canonical frame: drawn targets of a path edit are put where
/// [`crate::TrackFrame::place`] takes them to the drawn point, given the rows' pelvis track
/// (which projecting a joint other than the pelvis leaves as it is).
fn canonical_targets<'a>(
    rows: &[FeatureRow],
    targets: &'a [JointTarget],
    placement: Option<&Placement>,
) -> std::borrow::Cow<'a, [JointTarget]> {
    let mut targets = std::borrow::Cow::Borrowed(targets);
    if let Some(p) = placement.filter(|p| !p.drawn.is_empty()) {
        let roots: Vec<(f32, f32)> = features::recover_joints(rows).iter().map(|q| (q[0][0], q[0][2])).collect();
        let ts = targets.to_mut();
        for &(i, x, z) in &p.drawn {
            let root = roots.get(ts[i].frame).copied().unwrap_or((0.0, 0.0));
            let (cx, cz) = p.frame.joint_to_canonical(x, z, root);
            ts[i].position[0] = cx;
            ts[i].position[2] = cz;
        }
    }
    targets
}

/// Moves denormalised rows onto the targets (drawn targets of a path edit as
/// [`canonical_targets`] puts them).
fn project_rows(rows: &mut [FeatureRow], targets: &[JointTarget], placement: Option<&Placement>) -> Result<()> {
    let targets = canonical_targets(rows, targets, placement);
    motion::constraints::project_onto_targets(rows, &targets).map_err(|e| bad("hint", e.to_string()))
}

impl Model {
    /// Generates one motion: denormalised feature rows `(frames, 263)`. `on_step(done, total)`
    /// is called after every step; returning false cancels.
    pub fn generate(
        &self,
        task: Task,
        req: &Request,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> Result<Vec<FeatureRow>> {
        Ok(self.generate_detail(task, req, on_step)?.rows)
    }

    /// [`Model::generate`] with how the path was followed.
    pub fn generate_detail(
        &self,
        task: Task,
        req: &Request,
        on_step: &mut dyn FnMut(usize, usize) -> bool,
    ) -> Result<Finished> {
        let mut g = Generation::new(self, task, req)?;
        while !g.step(self)? {
            let (done, steps) = g.progress();
            if !on_step(done, steps) {
                return Err(GenerationError::Cancelled { step: done, steps });
            }
        }
        let (done, steps) = g.progress();
        on_step(done, steps);
        g.finish_detail(self)
    }

    /// Foot locking of generated rows with the default settings, leaving the legs `req`'s hint
    /// constrains alone (what [`Request::foot_lock`] applies after sampling).
    pub fn lock_feet(&self, rows: &mut [FeatureRow], req: &Request) -> Result<motion::footlock::FootLockReport> {
        motion::footlock::lock_feet(rows, &req.joint_targets(), &motion::footlock::FootLock::default())
            .map_err(|e| bad("foot lock", e.to_string()))
    }
}
