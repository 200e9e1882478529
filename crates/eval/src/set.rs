//! The clips the evaluator sees: the train split (to fit the evaluator models and to serve the
//! nearest-neighbour retrieval baseline) and the test split with its pairs (to score a model).
//! Built from a prepared set by [`EvalSet::from_prepared`], or directly from clips in tests.

use std::collections::HashMap;

use data::dataset::{PreparedSet, Role};
use data::pairs::PairKind;
use data::splits::Split;
use motion::features::{FeatureRow, JointStats, Stats};
use motion::Pose;

use crate::{EvalError, Result};

/// One motion with what the evaluator needs to know about it.
#[derive(Clone, Debug)]
pub struct EvalClip {
    pub id: String,
    /// Raw (denormalised) 263-d feature rows.
    pub features: Vec<FeatureRow>,
    /// Joint positions recovered from the rows, one pose per row.
    pub joints: Vec<Pose>,
    /// Paraphrased captions; may be empty.
    pub captions: Vec<String>,
    /// Merged content / style labels (indices into the vocabularies), if known.
    pub content: Option<usize>,
    pub style: Option<usize>,
    /// Clips with the same key show the same thing (same content, style and mirroring, or the
    /// same unlabelled take): they are removed from each other's negatives and never share a
    /// retrieval group.
    pub key: String,
    /// A single clip (`true`) or only the target of a pair (a retimed copy).
    pub single: bool,
}

/// A test pair (indices into [`EvalSet::test`]).
#[derive(Clone, Debug)]
pub struct EvalPair {
    pub kind: PairKind,
    /// Source (content clip for TS).
    pub source: usize,
    /// Rows `[start, end)` of the source the target corresponds to; `None`: all rows.
    pub source_range: Option<[usize; 2]>,
    pub target: usize,
    /// Style clip (TS).
    pub style: Option<usize>,
    /// Edit texts (ES, EM, ER, EC).
    pub texts: Vec<String>,
}

/// Train and test clips, the test pairs, and the normalisation of the training data.
#[derive(Clone, Debug)]
pub struct EvalSet {
    pub train: Vec<EvalClip>,
    pub test: Vec<EvalClip>,
    pub test_pairs: Vec<EvalPair>,
    /// Feature statistics of the train split (the evaluator normalises with them).
    pub stats: Stats,
    pub joint_stats: JointStats,
    pub contents: Vec<String>,
    pub styles: Vec<String>,
    /// sha256 of the prepared set's manifest (recorded with the evaluator).
    pub data_hash: String,
    /// Distinct takes of each content label over all splits (mirrored and retimed copies are
    /// the same take).
    pub takes_by_content: Vec<usize>,
}

/// The retrieval key of a clip (see [`EvalClip::key`]).
pub fn clip_key(content: Option<&str>, style: Option<&str>, mirrored: bool, take: &str) -> String {
    match (content, style) {
        (Some(c), Some(s)) => format!("{c}|{s}|{}", if mirrored { "M" } else { "-" }),
        _ => format!("take:{take}|{}", if mirrored { "M" } else { "-" }),
    }
}

impl EvalSet {
    /// The train split's single clips and every test clip (single and retimed) with the test
    /// pairs. Validation clips are not used.
    pub fn from_prepared(p: &PreparedSet) -> Result<EvalSet> {
        let mut train = Vec::new();
        let mut test = Vec::new();
        let mut test_index: HashMap<&str, usize> = HashMap::new();
        let mut takes: Vec<std::collections::HashSet<String>> =
            vec![Default::default(); p.manifest.vocab.contents.len()];
        for c in p.clips() {
            let m = c.meta;
            if let Some(k) = m.labels.content_id.filter(|&k| k < takes.len() && !m.mirrored) {
                takes[k].insert(m.take.clone());
            }
            let wanted = match m.split {
                Split::Train => m.role == Role::Clip,
                Split::Test => true,
                Split::Val => false,
            };
            if !wanted {
                continue;
            }
            let clip = EvalClip {
                id: m.id.clone(),
                features: c.features.to_vec(),
                joints: c.joints.to_vec(),
                captions: m.captions.clone(),
                content: m.labels.content_id,
                style: m.labels.style_id,
                key: clip_key(m.content.as_deref(), m.style.as_deref(), m.mirrored, &m.take),
                single: m.role == Role::Clip,
            };
            if m.split == Split::Train {
                train.push(clip);
            } else {
                test_index.insert(m.id.as_str(), test.len());
                test.push(clip);
            }
        }
        let idx = |id: &str| -> Result<usize> {
            test_index
                .get(id)
                .copied()
                .ok_or_else(|| EvalError::Data(format!("test pair refers to '{id}', which is not a test clip")))
        };
        let mut test_pairs = Vec::new();
        for pr in p.pairs().iter().filter(|pr| pr.split == Split::Test) {
            let Some(src) = pr.source.as_deref() else { continue };
            test_pairs.push(EvalPair {
                kind: pr.kind,
                source: idx(src)?,
                source_range: pr.source_range,
                target: idx(&pr.target)?,
                style: pr.style.as_deref().map(idx).transpose()?,
                texts: pr.texts.clone(),
            });
        }
        let set = EvalSet {
            train,
            test,
            test_pairs,
            stats: p.stats().clone(),
            joint_stats: p.joint_stats().clone(),
            contents: p.manifest.vocab.contents.clone(),
            styles: p.manifest.vocab.styles.clone(),
            data_hash: data::dataset::manifest_hash(&p.dir)?,
            takes_by_content: takes.iter().map(|t| t.len()).collect(),
        };
        set.validate()?;
        Ok(set)
    }

    /// Checks shapes, labels and pair indices.
    pub fn validate(&self) -> Result<()> {
        if self.train.is_empty() || self.test.is_empty() {
            return Err(EvalError::Data(format!(
                "{} train and {} test clips; both splits are needed",
                self.train.len(),
                self.test.len()
            )));
        }
        for c in self.train.iter().chain(&self.test) {
            if c.features.len() != c.joints.len() || c.features.is_empty() {
                return Err(EvalError::Data(format!(
                    "clip '{}': {} feature rows and {} poses",
                    c.id,
                    c.features.len(),
                    c.joints.len()
                )));
            }
            if c.content.is_some_and(|v| v >= self.contents.len()) || c.style.is_some_and(|v| v >= self.styles.len()) {
                return Err(EvalError::Data(format!("clip '{}': label outside the vocabulary", c.id)));
            }
        }
        for (i, p) in self.test_pairs.iter().enumerate() {
            let n = self.test.len();
            if p.source >= n || p.target >= n || p.style.is_some_and(|s| s >= n) {
                return Err(EvalError::Data(format!("test pair {i}: clip index out of range")));
            }
        }
        Ok(())
    }

    /// Indices of the single test clips (the "real" motions of the tables).
    pub fn test_singles(&self) -> Vec<usize> {
        (0..self.test.len()).filter(|&i| self.test[i].single).collect()
    }
}
