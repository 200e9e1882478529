//! Motion Curriculum Learning (paper §5.3, DESIGN.md "Curriculum").
//!
//! Pre-training on masked reconstruction, trajectory generation and in-betweening (no text), then
//! the seven fine-tuning stages in the paper's order, each adding a "new" task, then an
//! open-ended phase over all tasks. After pre-training every batch draws u ~ U(0, 1):
//! u < 0.05 unconditional generation, u < 0.10 full reconstruction, u < 0.55 an "old" task,
//! else the "new" task (5 % / 5 % / 45 % / 45 %). Within a pool, tasks are drawn by replay weight.
//!
//! Time is counted in samples; a "virtual epoch" is 23 384 samples (one pass over HumanML3D's
//! train list) so the stage lengths match the official schedule, and `schedule_scale` shrinks
//! every boundary at once for small models and short runs.
//!
//! Replay weights (decision D4): `w_i = max(|F_i(k) − F_i(k−1)| / F_i(k−1), floor)` with floor 0.02,
//! where `F_i` is a validation metric of task i; a task with fewer than two evaluations gets the
//! mean of the weights of the other tasks of its pool that have two (1 if none has). The metric is
//! the caller's choice; the training loop uses the per-task validation flow loss at fixed σ and
//! fixed noise on a fixed validation subset (see the `train` crate), which is cheap to compute.

use std::collections::BTreeMap;

use rand::Rng;

use crate::task::Task;

/// Samples in one virtual epoch (the length of HumanML3D's train list).
pub const VIRTUAL_EPOCH_SAMPLES: u64 = 23_384;

/// Tasks of the self-supervised pre-training.
pub const PRETRAIN_TASKS: [Task; 3] = [Task::MaskedReconstruction, Task::Trajectory, Task::Inbetween];

/// The "new" tasks of the seven fine-tuning stages, in the paper's order: ① text generation,
/// ② style-based generation, ③ trajectory editing without text, ④ text editing, ⑤ style transfer,
/// ⑥ in-between and trajectory generation with text, ⑦ trajectory editing with text.
pub const STAGE_TASKS: [&[Task]; 7] = [
    &[Task::Text],
    &[Task::Style],
    &[Task::TrajectoryEdit],
    &[Task::TextEdit],
    &[Task::StyleTransfer],
    &[Task::TextInbetween, Task::TextTrajectory],
    &[Task::TextTrajectoryEdit],
];

/// Schedule parameters. Epoch values are virtual epochs before `schedule_scale`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurriculumConfig {
    pub virtual_epoch_samples: u64,
    pub pretrain_epochs: f64,
    pub stage_epochs: f64,
    /// End of the all-task phase (the official `END_EPOCH`); training may continue beyond it in
    /// the same phase.
    pub end_epochs: f64,
    pub schedule_scale: f64,
    /// Validation interval, in (unscaled) virtual epochs.
    pub eval_every_epochs: f64,
    pub p_unconditional: f64,
    pub p_reconstruction: f64,
    pub p_old: f64,
    pub weight_floor: f64,
}

impl Default for CurriculumConfig {
    fn default() -> Self {
        CurriculumConfig {
            virtual_epoch_samples: VIRTUAL_EPOCH_SAMPLES,
            pretrain_epochs: 1000.0,
            stage_epochs: 200.0,
            end_epochs: 8000.0,
            schedule_scale: 1.0,
            eval_every_epochs: 25.0,
            p_unconditional: 0.05,
            p_reconstruction: 0.05,
            p_old: 0.45,
            weight_floor: 0.02,
        }
    }
}

/// A phase of the schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Phase {
    Pretrain,
    /// Fine-tuning stage 1..=7.
    Stage(usize),
    /// Every task by replay weight.
    AllTasks,
}

impl Phase {
    /// Human-readable label for progress output.
    pub fn label(self) -> String {
        match self {
            Phase::Pretrain => "pre-training".to_string(),
            Phase::Stage(k) => {
                let names: Vec<&str> = STAGE_TASKS[k - 1].iter().map(|t| t.cli_name()).collect();
                format!("stage {k}/7 ({})", names.join("+"))
            }
            Phase::AllTasks => "all tasks".to_string(),
        }
    }

    /// The tasks drawn as "new" in this phase (all trainable tasks in the all-task phase).
    pub fn new_tasks(self) -> Vec<Task> {
        match self {
            Phase::Pretrain => PRETRAIN_TASKS.to_vec(),
            Phase::Stage(k) => STAGE_TASKS[k - 1].to_vec(),
            Phase::AllTasks => trainable_tasks(),
        }
    }

    /// The replayed "old" tasks: pre-training tasks plus every earlier stage's new tasks.
    /// Empty in pre-training and in the all-task phase (there every task is "new").
    pub fn old_tasks(self) -> Vec<Task> {
        match self {
            Phase::Pretrain | Phase::AllTasks => Vec::new(),
            Phase::Stage(k) => {
                let mut v = PRETRAIN_TASKS.to_vec();
                for s in &STAGE_TASKS[..k - 1] {
                    v.extend_from_slice(s);
                }
                v
            }
        }
    }

    /// Every task trained in this phase (new ∪ old), which is what validation scores.
    pub fn active_tasks(self) -> Vec<Task> {
        let mut v = self.old_tasks();
        v.extend(self.new_tasks());
        v
    }
}

/// Every task with its own data and loss (all but unconditional and reconstruction, which are
/// mixed in at fixed rates).
pub fn trainable_tasks() -> Vec<Task> {
    let mut v = PRETRAIN_TASKS.to_vec();
    for s in STAGE_TASKS {
        v.extend_from_slice(s);
    }
    v
}

impl CurriculumConfig {
    fn samples(&self, epochs: f64) -> u64 {
        (epochs * self.schedule_scale * self.virtual_epoch_samples as f64).round().max(0.0) as u64
    }

    /// Start (in samples) of every phase, in order; the last entry is the all-task phase.
    pub fn boundaries(&self) -> Vec<(Phase, u64)> {
        let mut out = vec![(Phase::Pretrain, 0)];
        for k in 1..=7 {
            let e = self.pretrain_epochs + self.stage_epochs * (k - 1) as f64;
            out.push((Phase::Stage(k), self.samples(e)));
        }
        out.push((Phase::AllTasks, self.samples(self.pretrain_epochs + 7.0 * self.stage_epochs)));
        out
    }

    /// The phase in force once `samples_seen` samples have been trained on.
    pub fn phase_at(&self, samples_seen: u64) -> Phase {
        let mut phase = Phase::Pretrain;
        for (p, start) in self.boundaries() {
            if samples_seen >= start {
                phase = p;
            }
        }
        phase
    }

    /// Samples of the whole schedule up to `end_epochs`.
    pub fn total_samples(&self) -> u64 {
        self.samples(self.end_epochs)
    }

    /// Validation interval in samples (at least 1).
    pub fn eval_interval_samples(&self) -> u64 {
        self.samples(self.eval_every_epochs).max(1)
    }

    /// True when a validation boundary lies in `(before, after]`.
    pub fn eval_due(&self, before: u64, after: u64) -> bool {
        let i = self.eval_interval_samples();
        after / i > before / i
    }

    /// Check that the parameters describe a schedule.
    pub fn validate(&self) -> Result<(), CurriculumError> {
        let bad = |what: &'static str, v: f64| Err(CurriculumError::Invalid { what, value: v });
        if !(self.schedule_scale.is_finite() && self.schedule_scale > 0.0) {
            return bad("schedule_scale", self.schedule_scale);
        }
        for (what, v) in [
            ("pretrain_epochs", self.pretrain_epochs),
            ("stage_epochs", self.stage_epochs),
            ("end_epochs", self.end_epochs),
            ("eval_every_epochs", self.eval_every_epochs),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(what, v);
            }
        }
        for (what, v) in [
            ("p_unconditional", self.p_unconditional),
            ("p_reconstruction", self.p_reconstruction),
            ("p_old", self.p_old),
            ("weight_floor", self.weight_floor),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(what, v);
            }
        }
        if self.p_unconditional + self.p_reconstruction + self.p_old > 1.0 {
            return bad(
                "p_unconditional + p_reconstruction + p_old",
                self.p_unconditional + self.p_reconstruction + self.p_old,
            );
        }
        if self.virtual_epoch_samples == 0 {
            return bad("virtual_epoch_samples", 0.0);
        }
        Ok(())
    }
}

/// A schedule parameter out of range.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CurriculumError {
    #[error("curriculum: {what} = {value} is out of range")]
    Invalid { what: &'static str, value: f64 },
}

/// The validation history of every task and the replay weights derived from it (D4).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReplayWeights {
    /// Metric values per task, oldest first.
    pub history: BTreeMap<Task, Vec<f64>>,
    pub floor: f64,
}

impl ReplayWeights {
    pub fn new(floor: f64) -> Self {
        ReplayWeights { history: BTreeMap::new(), floor }
    }

    /// Append one validation value of a task (non-finite values are ignored).
    pub fn record(&mut self, task: Task, metric: f64) {
        if metric.is_finite() {
            self.history.entry(task).or_default().push(metric);
        }
    }

    /// `max(|F(k) − F(k−1)| / F(k−1), floor)` for a task with two or more evaluations.
    fn own_weight(&self, task: Task) -> Option<f64> {
        let h = self.history.get(&task)?;
        if h.len() < 2 {
            return None;
        }
        let (prev, last) = (h[h.len() - 2], h[h.len() - 1]);
        let rel = if prev.abs() > 0.0 { (last - prev).abs() / prev.abs() } else { 0.0 };
        Some(rel.max(self.floor))
    }

    /// Replay weights (unnormalised) of the tasks of one pool, in pool order.
    pub fn weights(&self, pool: &[Task]) -> Vec<f64> {
        let own: Vec<Option<f64>> = pool.iter().map(|&t| self.own_weight(t)).collect();
        let known: Vec<f64> = own.iter().flatten().copied().collect();
        let fill = if known.is_empty() { 1.0 } else { known.iter().sum::<f64>() / known.len() as f64 };
        own.into_iter().map(|w| w.unwrap_or(fill)).collect()
    }

    /// Draw one task of a pool in proportion to its weight.
    pub fn draw<R: Rng + ?Sized>(&self, pool: &[Task], rng: &mut R) -> Task {
        assert!(!pool.is_empty(), "draw from an empty pool");
        let w = self.weights(pool);
        let total: f64 = w.iter().sum();
        let mut u = rng.random::<f64>() * total;
        for (i, wi) in w.iter().enumerate() {
            if u < *wi {
                return pool[i];
            }
            u -= wi;
        }
        pool[pool.len() - 1]
    }
}

/// The schedule plus its replay state: decides the task of every batch.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Curriculum {
    pub config: CurriculumConfig,
    pub replay: ReplayWeights,
    /// Tasks never drawn (e.g. the data has no style embeddings); their pools shrink, and an
    /// emptied "new" pool falls back to the old one.
    #[serde(default)]
    pub excluded: std::collections::BTreeSet<Task>,
    /// A specialist's tasks: when not empty the schedule has no phases; every batch is one of
    /// these tasks by replay weight, except the unconditional batches (`p_unconditional`) that
    /// classifier-free guidance needs.
    #[serde(default)]
    pub only: std::collections::BTreeSet<Task>,
}

impl Curriculum {
    pub fn new(config: CurriculumConfig) -> Result<Self, CurriculumError> {
        config.validate()?;
        let floor = config.weight_floor;
        Ok(Curriculum {
            config,
            replay: ReplayWeights::new(floor),
            excluded: Default::default(),
            only: Default::default(),
        })
    }

    /// A specialist's schedule: only `tasks` (plus unconditional batches for guidance), no
    /// curriculum. Used for the unified-against-specialist comparison (paper Table 6).
    pub fn specialise(&mut self, tasks: &[Task]) {
        self.only.extend(tasks.iter().copied());
    }

    /// Whether this is a specialist's schedule.
    pub fn is_specialist(&self) -> bool {
        !self.only.is_empty()
    }

    /// Removes tasks from every pool.
    pub fn exclude(&mut self, tasks: &[Task]) {
        self.excluded.extend(tasks.iter().copied());
    }

    fn keep(&self, pool: Vec<Task>) -> Vec<Task> {
        pool.into_iter().filter(|t| !self.excluded.contains(t)).collect()
    }

    pub fn phase_at(&self, samples_seen: u64) -> Phase {
        self.config.phase_at(samples_seen)
    }

    /// The task of the next batch, given how many samples were trained on before it.
    /// Unconditional generation and reconstruction are the fallback when every pool is excluded.
    pub fn draw<R: Rng + ?Sized>(&self, samples_seen: u64, rng: &mut R) -> Task {
        let c = &self.config;
        if self.is_specialist() {
            let pool = self.keep(self.only.iter().copied().collect());
            if pool.is_empty() || rng.random::<f64>() < c.p_unconditional {
                return Task::Unconditional;
            }
            return self.replay.draw(&pool, rng);
        }
        let phase = self.phase_at(samples_seen);
        let new = self.keep(phase.new_tasks());
        let old = self.keep(phase.old_tasks());
        if phase == Phase::Pretrain {
            return if new.is_empty() { Task::Reconstruction } else { self.replay.draw(&new, rng) };
        }
        let u = rng.random::<f64>();
        if u < c.p_unconditional {
            return Task::Unconditional;
        }
        if u < c.p_unconditional + c.p_reconstruction {
            return Task::Reconstruction;
        }
        let take_old = u < c.p_unconditional + c.p_reconstruction + c.p_old;
        match (take_old && !old.is_empty(), new.is_empty(), old.is_empty()) {
            (true, _, _) | (false, true, false) => self.replay.draw(&old, rng),
            (false, false, _) => self.replay.draw(&new, rng),
            (false, true, true) => Task::Reconstruction,
        }
    }

    /// The tasks validation scores in a phase (active and not excluded).
    pub fn tasks_to_validate(&self, samples_seen: u64) -> Vec<Task> {
        if self.is_specialist() {
            return self.keep(self.only.iter().copied().collect());
        }
        self.keep(self.phase_at(samples_seen).active_tasks())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn cfg(scale: f64) -> CurriculumConfig {
        CurriculumConfig { schedule_scale: scale, ..Default::default() }
    }

    #[test]
    fn stage_boundaries_follow_the_paper() {
        let c = cfg(1.0);
        let e = VIRTUAL_EPOCH_SAMPLES;
        assert_eq!(c.phase_at(0), Phase::Pretrain);
        assert_eq!(c.phase_at(1000 * e - 1), Phase::Pretrain);
        assert_eq!(c.phase_at(1000 * e), Phase::Stage(1));
        assert_eq!(c.phase_at(1200 * e - 1), Phase::Stage(1));
        assert_eq!(c.phase_at(1200 * e), Phase::Stage(2));
        assert_eq!(c.phase_at(2200 * e), Phase::Stage(7));
        assert_eq!(c.phase_at(2400 * e - 1), Phase::Stage(7));
        assert_eq!(c.phase_at(2400 * e), Phase::AllTasks);
        assert_eq!(c.phase_at(100_000 * e), Phase::AllTasks);
        assert_eq!(c.total_samples(), 8000 * e);
        // The scale shrinks every boundary together.
        let s = cfg(0.1);
        assert_eq!(s.phase_at(100 * e - 1), Phase::Pretrain);
        assert_eq!(s.phase_at(100 * e), Phase::Stage(1));
        assert_eq!(s.phase_at(120 * e), Phase::Stage(2));
        assert_eq!(s.eval_interval_samples(), (2.5 * e as f64).round() as u64);
    }

    #[test]
    fn pools_grow_stage_by_stage() {
        assert_eq!(Phase::Stage(1).new_tasks(), vec![Task::Text]);
        assert_eq!(Phase::Stage(1).old_tasks(), PRETRAIN_TASKS.to_vec());
        assert_eq!(Phase::Stage(6).new_tasks(), vec![Task::TextInbetween, Task::TextTrajectory]);
        let old7 = Phase::Stage(7).old_tasks();
        assert_eq!(old7.len(), 3 + 7);
        assert!(old7.contains(&Task::StyleTransfer) && old7.contains(&Task::TextTrajectory));
        assert!(!old7.contains(&Task::TextTrajectoryEdit));
        assert_eq!(Phase::AllTasks.new_tasks().len(), 11);
    }

    #[test]
    fn replay_weight_rule_with_floor_and_fill() {
        let mut r = ReplayWeights::new(0.02);
        let pool = [Task::Text, Task::Trajectory, Task::Inbetween];
        assert_eq!(r.weights(&pool), vec![1.0, 1.0, 1.0], "no history: uniform");
        r.record(Task::Text, 2.0);
        r.record(Task::Text, 1.5); // |1.5 − 2| / 2 = 0.25
        r.record(Task::Trajectory, 1.0);
        r.record(Task::Trajectory, 0.999); // 0.001 → floor 0.02
        r.record(Task::Inbetween, 4.0); // one evaluation: mean of the others
        let w = r.weights(&pool);
        assert!((w[0] - 0.25).abs() < 1e-12);
        assert!((w[1] - 0.02).abs() < 1e-12);
        assert!((w[2] - 0.135).abs() < 1e-12);
        // Relative to the previous evaluation, not the best: a rise counts as much as a fall.
        r.record(Task::Text, 3.0); // |3 − 1.5| / 1.5 = 1
        assert!((r.weights(&pool)[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mix_is_5_5_45_45_after_pretraining() {
        let c = Curriculum::new(cfg(1.0)).unwrap();
        let at = 1100 * VIRTUAL_EPOCH_SAMPLES; // stage 1: new = text, old = pre-training tasks
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 40_000;
        let mut counts: BTreeMap<Task, usize> = BTreeMap::new();
        for _ in 0..n {
            *counts.entry(c.draw(at, &mut rng)).or_default() += 1;
        }
        let f = |t: Task| *counts.get(&t).unwrap_or(&0) as f64 / n as f64;
        assert!((f(Task::Unconditional) - 0.05).abs() < 0.01);
        assert!((f(Task::Reconstruction) - 0.05).abs() < 0.01);
        assert!((f(Task::Text) - 0.45).abs() < 0.015);
        let old = f(Task::MaskedReconstruction) + f(Task::Trajectory) + f(Task::Inbetween);
        assert!((old - 0.45).abs() < 0.015);
        assert_eq!(f(Task::Style), 0.0, "later stages' tasks are not drawn yet");
        // Pre-training draws only its three tasks.
        for _ in 0..1000 {
            assert!(PRETRAIN_TASKS.contains(&c.draw(0, &mut rng)));
        }
    }

    #[test]
    fn weights_steer_the_draw() {
        let mut c = Curriculum::new(cfg(1.0)).unwrap();
        c.replay.record(Task::MaskedReconstruction, 1.0);
        c.replay.record(Task::MaskedReconstruction, 0.5); // 0.5
        c.replay.record(Task::Trajectory, 1.0);
        c.replay.record(Task::Trajectory, 1.0); // floor 0.02
        c.replay.record(Task::Inbetween, 1.0);
        c.replay.record(Task::Inbetween, 1.0); // floor 0.02
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n = 10_000;
        let masked = (0..n).filter(|_| c.draw(0, &mut rng) == Task::MaskedReconstruction).count() as f64 / n as f64;
        assert!((masked - 0.5 / 0.54).abs() < 0.02, "{masked}");
    }

    #[test]
    fn excluded_tasks_are_never_drawn() {
        let mut c = Curriculum::new(cfg(1.0)).unwrap();
        c.exclude(&[Task::Style, Task::StyleTransfer]);
        let stage2 = 1250 * VIRTUAL_EPOCH_SAMPLES; // new = style (excluded): falls back to old
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut text = 0;
        for _ in 0..5000 {
            let t = c.draw(stage2, &mut rng);
            assert_ne!(t, Task::Style);
            text += (t == Task::Text) as usize;
        }
        assert!(text > 500, "old pool (incl. text) takes the new task's share: {text}");
        assert!(!c.tasks_to_validate(stage2).contains(&Task::Style));
    }

    #[test]
    fn a_specialist_draws_its_task_and_guidance_batches_only() {
        let mut c = Curriculum::new(cfg(1.0)).unwrap();
        c.specialise(&[Task::Text]);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 20_000;
        let mut uncond = 0;
        // The same mix in what would be pre-training and in a late stage: no phases.
        for at in [0, 1500 * VIRTUAL_EPOCH_SAMPLES] {
            for _ in 0..n / 2 {
                match c.draw(at, &mut rng) {
                    Task::Text => {}
                    Task::Unconditional => uncond += 1,
                    other => panic!("a text specialist drew {other}"),
                }
            }
        }
        assert!((uncond as f64 / n as f64 - 0.05).abs() < 0.01, "{uncond}");
        assert_eq!(c.tasks_to_validate(0), vec![Task::Text]);
        // Survives a checkpoint round trip; an old state without the field reads as unified.
        let json = serde_json::to_string(&c).unwrap();
        assert!(serde_json::from_str::<Curriculum>(&json).unwrap().is_specialist());
        let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
        v.as_object_mut().unwrap().remove("only");
        assert!(!serde_json::from_value::<Curriculum>(v).unwrap().is_specialist());
    }

    #[test]
    fn zero_length_phases_start_in_the_all_task_phase() {
        // The no-curriculum ablation: every trainable task from the first batch.
        let c = Curriculum::new(CurriculumConfig { pretrain_epochs: 0.0, stage_epochs: 0.0, ..cfg(0.0008) }).unwrap();
        assert_eq!(c.phase_at(0), Phase::AllTasks);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let drawn: std::collections::BTreeSet<Task> = (0..4000).map(|_| c.draw(0, &mut rng)).collect();
        for t in trainable_tasks() {
            assert!(drawn.contains(&t), "{t} is drawn from the start");
        }
    }

    #[test]
    fn eval_due_and_validation() {
        let c = cfg(0.001); // interval = round(0.025 · 23384) = 585 samples
        assert_eq!(c.eval_interval_samples(), 585);
        assert!(!c.eval_due(0, 584));
        assert!(c.eval_due(584, 585));
        assert!(!c.eval_due(585, 1000));
        assert!(Curriculum::new(cfg(0.0)).is_err());
        assert!(Curriculum::new(CurriculumConfig { p_old: 0.95, ..Default::default() }).is_err());
    }
}
