//! The tasks of the Motion-Condition-Motion paradigm (DESIGN.md "Tasks").
//!
//! Every task is one row of the design's task table: which streams the MotionFlow Transformer
//! receives besides the target (source, text, hint, style), the Task Instruction string that is
//! encoded into the instruction vector (paper Table 13, with the official code's string for the
//! text + trajectory edit row), the default classifier-free guidance scales (paper Table 12, but
//! for in-betweening: [`Task::default_cfg`]), and where its training samples come from (single
//! clips or pair kinds).

use std::fmt;
use std::str::FromStr;

/// One task of the unified model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Task {
    /// 1. Generation with no condition at all (the ∅ branch of CFG).
    Unconditional,
    /// 2. Reconstruction of the clip from a source with a random subset of frames visible.
    MaskedReconstruction,
    /// 3. Reconstruction of the clip from the full source.
    Reconstruction,
    /// 4. Text-based generation.
    Text,
    /// 5. Trajectory-based generation without text (hint: random joints).
    Trajectory,
    /// 6. In-between without text (hint: all joints on keyframes).
    Inbetween,
    /// 7. Style-based generation (style embedding of another clip with the same style label).
    Style,
    /// 8. Trajectory-based editing without text (source + hint from the target).
    TrajectoryEdit,
    /// 9. Text-based editing (source + edit text).
    TextEdit,
    /// 10. Style transfer (content clip through the source stream + style embedding).
    StyleTransfer,
    /// 11. In-between with text.
    TextInbetween,
    /// 12. Trajectory-based generation with text.
    TextTrajectory,
    /// 13. Trajectory-based editing with text.
    TextTrajectoryEdit,
}

/// Which condition streams a task feeds besides the target.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Streams {
    pub source: bool,
    pub text: bool,
    pub hint: bool,
    pub style: bool,
}

/// How the hint of a task is masked (DESIGN.md "Masks").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HintKind {
    /// Every (frame, joint) visible with probability 0.5 ("random_joints").
    RandomJoints,
    /// All 22 joints on k ~ U{1, …, ⌈T/2⌉ − 1} random frames.
    Keyframes,
    /// Joints named by keywords of the prompt on all frames, else one control joint on random frames.
    Trajectory,
}

/// How classifier-free guidance combines the passes of one Euler step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CfgRule {
    /// One pass, no guidance (reconstruction tasks and the unconditional task itself).
    None,
    /// Paper eq. 7: `v = v(∅) + λ_C (v(C) − v(∅))`.
    Generation { condition: f32 },
    /// Paper eq. 8: `v = v(∅,∅) + λ_S (v(S,∅) − v(∅,∅)) + λ_C (v(S,C) − v(S,∅))`.
    Editing { source: f32, condition: f32 },
}

/// Where the training samples of a task come from (DESIGN.md "Pair kinds").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrainingData {
    /// Any single clip (S).
    Single,
    /// A single clip with its caption (S with caption).
    SingleWithCaption,
    /// Edit pairs: ES, EM, ER, EC (source → target with an edit text).
    EditPairs,
    /// Style-transfer triplets (TS): content clip, style clip, target.
    StyleTriplets,
    /// Style generation (GS): target plus another clip of the same style.
    StyleGeneration,
}

impl TrainingData {
    /// The pair kinds (as written in `pairs.jsonl`) that feed this data source; empty for single clips.
    pub fn pair_kinds(self) -> &'static [&'static str] {
        match self {
            TrainingData::Single | TrainingData::SingleWithCaption => &[],
            TrainingData::EditPairs => &["ES", "EM", "ER", "EC"],
            TrainingData::StyleTriplets => &["TS"],
            TrainingData::StyleGeneration => &["GS"],
        }
    }
}

/// The instruction shared by the unconditional, masked-reconstruction and reconstruction tasks.
pub const RECONSTRUCT_INSTRUCTION: &str = "reconstruct given masked source motion.";

impl Task {
    /// Every task, in the order of the design's table.
    pub const ALL: [Task; 13] = [
        Task::Unconditional,
        Task::MaskedReconstruction,
        Task::Reconstruction,
        Task::Text,
        Task::Trajectory,
        Task::Inbetween,
        Task::Style,
        Task::TrajectoryEdit,
        Task::TextEdit,
        Task::StyleTransfer,
        Task::TextInbetween,
        Task::TextTrajectory,
        Task::TextTrajectoryEdit,
    ];

    /// The Task Instruction string (paper Table 13; row 13 from the official code).
    pub fn instruction(self) -> &'static str {
        match self {
            Task::Unconditional | Task::MaskedReconstruction | Task::Reconstruction => RECONSTRUCT_INSTRUCTION,
            Task::Text => "generate motion by given text.",
            Task::Trajectory => "generate motion by given trajectory.",
            Task::Inbetween => "generate motion by given key frames.",
            Task::Style => "generate motion by given style.",
            Task::TrajectoryEdit => "edit source motion by given trajectory.",
            Task::TextEdit => "edit source motion by given text.",
            Task::StyleTransfer => "generate motion by the given style and content.",
            Task::TextInbetween => "generate motion by given text and key frames.",
            Task::TextTrajectory => "generate motion by given text and trajectory.",
            Task::TextTrajectoryEdit => "edit source motion by given text and trajectory.",
        }
    }

    /// The distinct instruction strings of all tasks (11), in first-use order of [`Task::ALL`].
    pub fn distinct_instructions() -> Vec<&'static str> {
        let mut out: Vec<&'static str> = Vec::new();
        for t in Task::ALL {
            if !out.contains(&t.instruction()) {
                out.push(t.instruction());
            }
        }
        out
    }

    /// The condition streams this task feeds.
    pub fn streams(self) -> Streams {
        let s = |source, text, hint, style| Streams { source, text, hint, style };
        match self {
            Task::Unconditional => s(false, false, false, false),
            Task::MaskedReconstruction | Task::Reconstruction => s(true, false, false, false),
            Task::Text => s(false, true, false, false),
            Task::Trajectory | Task::Inbetween => s(false, false, true, false),
            Task::Style => s(false, false, false, true),
            Task::TrajectoryEdit => s(true, false, true, false),
            Task::TextEdit => s(true, true, false, false),
            Task::StyleTransfer => s(true, false, false, true),
            Task::TextInbetween | Task::TextTrajectory => s(false, true, true, false),
            Task::TextTrajectoryEdit => s(true, true, true, false),
        }
    }

    /// The hint mask rule of this task, if it has a hint.
    pub fn hint_kind(self) -> Option<HintKind> {
        match self {
            Task::Trajectory => Some(HintKind::RandomJoints),
            Task::Inbetween | Task::TextInbetween => Some(HintKind::Keyframes),
            Task::TrajectoryEdit | Task::TextTrajectory | Task::TextTrajectoryEdit => Some(HintKind::Trajectory),
            _ => None,
        }
    }

    /// True for tasks whose source is another motion that the target edits (eq. 8 guidance).
    pub fn is_edit(self) -> bool {
        matches!(self, Task::TrajectoryEdit | Task::TextEdit | Task::StyleTransfer | Task::TextTrajectoryEdit)
    }

    /// The guidance of the paper's Table 12.
    pub fn table_12_cfg(self) -> CfgRule {
        match self {
            Task::Unconditional | Task::MaskedReconstruction | Task::Reconstruction => CfgRule::None,
            Task::Text => CfgRule::Generation { condition: 5.75 },
            Task::Trajectory | Task::Inbetween | Task::Style => CfgRule::Generation { condition: 1.5 },
            Task::TextInbetween | Task::TextTrajectory => CfgRule::Generation { condition: 1.75 },
            Task::TrajectoryEdit | Task::TextEdit => CfgRule::Editing { source: 2.25, condition: 2.25 },
            Task::StyleTransfer => CfgRule::Editing { source: 1.5, condition: 1.5 },
            Task::TextTrajectoryEdit => CfgRule::Editing { source: 2.0, condition: 2.0 },
        }
    }

    /// Default guidance: Table 12's, but for in-betweening at λ_C = 1 (the conditional pass
    /// alone, one model pass per Euler step): our models meet keyframes closer without the
    /// unconditional pass than at Table 12's 1.5–1.75 (docs/ABLATIONS.md §8).
    pub fn default_cfg(self) -> CfgRule {
        match self {
            Task::Inbetween | Task::TextInbetween => CfgRule::Generation { condition: 1.0 },
            t => t.table_12_cfg(),
        }
    }

    /// Where the training samples come from.
    pub fn training_data(self) -> TrainingData {
        match self {
            Task::Unconditional
            | Task::MaskedReconstruction
            | Task::Reconstruction
            | Task::Trajectory
            | Task::Inbetween => TrainingData::Single,
            Task::Text | Task::TextInbetween | Task::TextTrajectory => TrainingData::SingleWithCaption,
            Task::Style => TrainingData::StyleGeneration,
            Task::TrajectoryEdit | Task::TextEdit | Task::TextTrajectoryEdit => TrainingData::EditPairs,
            Task::StyleTransfer => TrainingData::StyleTriplets,
        }
    }

    /// The pair kinds that feed this task (empty: single clips).
    pub fn pair_kinds(self) -> &'static [&'static str] {
        self.training_data().pair_kinds()
    }

    /// The name used on the command line and in `losses.csv`.
    pub fn cli_name(self) -> &'static str {
        match self {
            Task::Unconditional => "unconditional",
            Task::MaskedReconstruction => "masked",
            Task::Reconstruction => "reconstruction",
            Task::Text => "text",
            Task::Trajectory => "trajectory",
            Task::Inbetween => "inbetween",
            Task::Style => "style",
            Task::TrajectoryEdit => "trajectory-edit",
            Task::TextEdit => "text-edit",
            Task::StyleTransfer => "style-transfer",
            Task::TextInbetween => "text-inbetween",
            Task::TextTrajectory => "text-trajectory",
            Task::TextTrajectoryEdit => "text-trajectory-edit",
        }
    }

    /// Stable index of the task in [`Task::ALL`].
    pub fn index(self) -> usize {
        Task::ALL.iter().position(|&t| t == self).expect("every task is in ALL")
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.cli_name())
    }
}

/// An unknown task name.
#[derive(Debug, thiserror::Error)]
#[error("unknown task '{name}'; expected one of: {}", Task::ALL.iter().map(|t| t.cli_name()).collect::<Vec<_>>().join(", "))]
pub struct UnknownTask {
    pub name: String,
}

impl FromStr for Task {
    type Err = UnknownTask;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key = s.trim().to_ascii_lowercase().replace('_', "-");
        Task::ALL.iter().copied().find(|t| t.cli_name() == key).ok_or_else(|| UnknownTask { name: s.to_string() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instructions_match_table_13() {
        assert_eq!(Task::Unconditional.instruction(), "reconstruct given masked source motion.");
        assert_eq!(Task::MaskedReconstruction.instruction(), Task::Reconstruction.instruction());
        assert_eq!(Task::Text.instruction(), "generate motion by given text.");
        assert_eq!(Task::Trajectory.instruction(), "generate motion by given trajectory.");
        assert_eq!(Task::Inbetween.instruction(), "generate motion by given key frames.");
        assert_eq!(Task::Style.instruction(), "generate motion by given style.");
        assert_eq!(Task::TrajectoryEdit.instruction(), "edit source motion by given trajectory.");
        assert_eq!(Task::TextEdit.instruction(), "edit source motion by given text.");
        assert_eq!(Task::StyleTransfer.instruction(), "generate motion by the given style and content.");
        assert_eq!(Task::TextInbetween.instruction(), "generate motion by given text and key frames.");
        assert_eq!(Task::TextTrajectory.instruction(), "generate motion by given text and trajectory.");
        assert_eq!(Task::TextTrajectoryEdit.instruction(), "edit source motion by given text and trajectory.");
        assert_eq!(Task::distinct_instructions().len(), 11);
    }

    #[test]
    fn default_cfg_is_table_12_but_for_in_betweening() {
        for t in Task::ALL {
            match t {
                Task::Inbetween | Task::TextInbetween => {
                    assert_eq!(t.default_cfg(), CfgRule::Generation { condition: 1.0 }, "{t}")
                }
                _ => assert_eq!(t.default_cfg(), t.table_12_cfg(), "{t}"),
            }
        }
    }

    #[test]
    fn cfg_matches_table_12() {
        assert_eq!(Task::Text.table_12_cfg(), CfgRule::Generation { condition: 5.75 });
        assert_eq!(Task::Trajectory.table_12_cfg(), CfgRule::Generation { condition: 1.5 });
        assert_eq!(Task::Inbetween.table_12_cfg(), CfgRule::Generation { condition: 1.5 });
        assert_eq!(Task::Style.table_12_cfg(), CfgRule::Generation { condition: 1.5 });
        assert_eq!(Task::TrajectoryEdit.table_12_cfg(), CfgRule::Editing { source: 2.25, condition: 2.25 });
        assert_eq!(Task::TextEdit.table_12_cfg(), CfgRule::Editing { source: 2.25, condition: 2.25 });
        assert_eq!(Task::StyleTransfer.table_12_cfg(), CfgRule::Editing { source: 1.5, condition: 1.5 });
        assert_eq!(Task::TextInbetween.table_12_cfg(), CfgRule::Generation { condition: 1.75 });
        assert_eq!(Task::TextTrajectory.table_12_cfg(), CfgRule::Generation { condition: 1.75 });
        assert_eq!(Task::TextTrajectoryEdit.table_12_cfg(), CfgRule::Editing { source: 2.0, condition: 2.0 });
        assert_eq!(Task::MaskedReconstruction.table_12_cfg(), CfgRule::None);
    }

    #[test]
    fn edits_have_a_source_and_editing_guidance() {
        for t in Task::ALL {
            if t.is_edit() {
                assert!(t.streams().source, "{t}");
                assert!(matches!(t.default_cfg(), CfgRule::Editing { .. }), "{t}");
            }
            assert_eq!(t.hint_kind().is_some(), t.streams().hint, "{t}");
        }
    }

    #[test]
    fn names_round_trip_and_unknown_is_an_error() {
        for t in Task::ALL {
            assert_eq!(t.cli_name().parse::<Task>().unwrap(), t);
            assert_eq!(Task::ALL[t.index()], t);
        }
        let e = "dance".parse::<Task>().unwrap_err();
        assert!(e.to_string().contains("text-edit"));
    }

    #[test]
    fn pair_kinds_per_table() {
        assert_eq!(Task::TextEdit.pair_kinds(), &["ES", "EM", "ER", "EC"]);
        assert_eq!(Task::StyleTransfer.pair_kinds(), &["TS"]);
        assert_eq!(Task::Style.pair_kinds(), &["GS"]);
        assert!(Task::Text.pair_kinds().is_empty());
    }
}
