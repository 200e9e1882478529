//! The training set in memory: clips (normalised 263-d features, captions, labels) and the
//! pairs of the editing and style tasks, plus the normalisation statistics.
//!
//! Built from a prepared data directory (`motionlab prepare`) by [`TrainSet::from_prepared`], or
//! directly from clips (tests, small experiments).

use data::dataset::PreparedSet;
use data::splits::Split;
use motion::features::{recover_joints, FeatureRow, JointStats, Stats, FEATURE_DIM};
use motion::Pose;

use crate::{Result, TrainError};

/// Width of the style embedding fed to the style stream.
pub const STYLE_DIM: usize = 256;

/// One training motion.
#[derive(Clone, Debug)]
pub struct Clip {
    pub id: String,
    /// Normalised feature rows `(T, 263)`.
    pub features: Vec<FeatureRow>,
    /// Captions (any may be used for text tasks); empty if the clip has none.
    pub captions: Vec<String>,
    /// Merged style label (0..16) if known.
    pub style: Option<usize>,
    /// Merged content label if known.
    pub content: Option<usize>,
}

impl Clip {
    pub fn frames(&self) -> usize {
        self.features.len()
    }
}

pub use data::pairs::PairKind;

/// A source → target pair (indices into [`TrainSet::clips`]).
#[derive(Clone, Debug)]
pub struct Pair {
    pub kind: PairKind,
    /// Source clip (TS: the content clip; GS: unused, equal to `target`).
    pub source: usize,
    /// Rows `[start, end)` of the source the target corresponds to (ER crops); `None`: all rows.
    pub source_range: Option<(usize, usize)>,
    pub target: usize,
    /// Clip whose style embedding is the style condition (TS, GS).
    pub style_ref: Option<usize>,
    /// Edit texts (ES, EM, ER, EC); one is drawn per sample.
    pub texts: Vec<String>,
}

/// Clips, pairs and statistics of one training run.
#[derive(Clone, Debug)]
pub struct TrainSet {
    pub clips: Vec<Clip>,
    pub pairs: Vec<Pair>,
    /// Feature normalisation (the clips' features are already normalised with it).
    pub stats: Stats,
    /// Joint statistics for hints.
    pub joint_stats: JointStats,
    /// Style embeddings per clip (`STYLE_DIM` each), from the style encoder; `None` disables the
    /// style tasks.
    pub style_embeddings: Option<Vec<Vec<f32>>>,
    /// Hash of the prepared data's manifest (recorded in checkpoints).
    pub manifest_hash: String,
    /// When the data is a shard (`motionlab prepare --shard-of`), the manifest hash of the set it
    /// was cut from: a checkpoint of either resumes on the other.
    pub shard_of: Option<String>,
}

impl TrainSet {
    /// Checks indices, shapes and statistics.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(TrainError::Data(m));
        if self.clips.is_empty() {
            return bad("no clips".into());
        }
        if self.stats.mean.len() != FEATURE_DIM || self.stats.std.len() != FEATURE_DIM {
            return bad(format!(
                "Mean/Std have {}/{} values, expected {FEATURE_DIM}",
                self.stats.mean.len(),
                self.stats.std.len()
            ));
        }
        if let Some((i, s)) = self.stats.std.iter().enumerate().find(|(_, s)| !(s.is_finite() && **s > 0.0)) {
            return bad(format!("Std[{i}] = {s}, must be positive"));
        }
        for c in &self.clips {
            if c.frames() < 4 {
                return bad(format!("clip {} has {} frames, at least 4 needed", c.id, c.frames()));
            }
        }
        for (i, p) in self.pairs.iter().enumerate() {
            for idx in [Some(p.source), Some(p.target), p.style_ref].into_iter().flatten() {
                if idx >= self.clips.len() {
                    return bad(format!("pair {i} ({}) refers to clip {idx} of {}", p.kind, self.clips.len()));
                }
            }
            if let Some((a, b)) = p.source_range {
                if a + 4 > b || b > self.clips[p.source].frames() {
                    return bad(format!(
                        "pair {i} ({}): source range {a}..{b} outside the source's {} frames",
                        p.kind,
                        self.clips[p.source].frames()
                    ));
                }
            }
        }
        if let Some(e) = &self.style_embeddings {
            if e.len() != self.clips.len() {
                return bad(format!("{} style embeddings for {} clips", e.len(), self.clips.len()));
            }
            if let Some(i) = e.iter().position(|v| v.len() != STYLE_DIM) {
                return bad(format!("style embedding {i} has {} values, expected {STYLE_DIM}", e[i].len()));
            }
        }
        Ok(())
    }

    /// Global joint positions of a window of a clip, recovered from its (denormalised) features
    /// as if the window were the whole motion, i.e. in the frame the model generates in.
    pub fn window_joints(&self, clip: usize, start: usize, len: usize) -> Vec<Pose> {
        let rows: Vec<FeatureRow> = self.clips[clip].features[start..start + len]
            .iter()
            .map(|r| {
                let mut out = *r;
                for (k, v) in out.iter_mut().enumerate() {
                    *v = *v * self.stats.std[k] + self.stats.mean[k];
                }
                out
            })
            .collect();
        recover_joints(&rows)
    }

    /// Every distinct string the batcher may ask the text table for: captions, edit texts and
    /// every task's instruction.
    pub fn all_texts(&self) -> Vec<String> {
        let mut out: Vec<String> = data::task::Task::distinct_instructions().into_iter().map(str::to_string).collect();
        for c in &self.clips {
            out.extend(c.captions.iter().cloned());
        }
        for p in &self.pairs {
            out.extend(p.texts.iter().cloned());
        }
        let mut seen = std::collections::HashSet::new();
        out.retain(|s| seen.insert(s.clone()));
        out
    }
}

/// Which single clips and which pairs a batcher draws from (indices into the set).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Selection {
    pub clips: Vec<usize>,
    pub pairs: Vec<usize>,
}

impl Selection {
    /// Every clip and pair of a set.
    pub fn all(set: &TrainSet) -> Self {
        Selection { clips: (0..set.clips.len()).collect(), pairs: (0..set.pairs.len()).collect() }
    }
}

/// A training set read from a prepared directory, with each split's single clips and pairs.
pub struct Prepared {
    pub set: TrainSet,
    pub train: Selection,
    pub val: Selection,
    pub test: Selection,
}

/// sha256 (hex) of a prepared directory's `manifest.json`.
pub fn manifest_hash(dir: &std::path::Path) -> Result<String> {
    data::dataset::manifest_hash(dir).map_err(|e| TrainError::Data(e.to_string()))
}

impl TrainSet {
    /// Reads every clip (normalised with the set's Mean/Std) and pair of a prepared set.
    /// `train`/`val`/`test` list the single clips of each split; pairs keep their split's clips
    /// (a pair belongs to the split of its target).
    pub fn from_prepared(p: &PreparedSet) -> Result<Prepared> {
        let stats = p.stats().clone();
        let mut clips = Vec::with_capacity(p.len());
        for c in p.clips() {
            clips.push(Clip {
                id: c.meta.id.clone(),
                features: c.features.iter().map(|r| p.normalise(r)).collect(),
                captions: c.meta.captions.clone(),
                style: c.meta.labels.style_id,
                content: c.meta.labels.content_id,
            });
        }
        let idx =
            |id: &str| p.index_of(id).ok_or_else(|| TrainError::Data(format!("pair refers to unknown clip {id}")));
        let mut pairs = Vec::new();
        let mut pair_split = Vec::new();
        for q in p.pairs() {
            let target = idx(&q.target)?;
            let source = match &q.source {
                Some(s) => idx(s)?,
                None => target,
            };
            let style_ref = match &q.style {
                Some(s) => Some(idx(s)?),
                None => None,
            };
            pairs.push(Pair {
                kind: q.kind,
                source,
                source_range: q.source_range.map(|[a, b]| (a, b)),
                target,
                style_ref,
                texts: q.texts.clone(),
            });
            pair_split.push(q.split);
        }
        let set = TrainSet {
            clips,
            pairs,
            stats,
            joint_stats: p.joint_stats().clone(),
            style_embeddings: None,
            manifest_hash: manifest_hash(&p.dir)?,
            shard_of: data::shard::shard_parent(&p.manifest),
        };
        let sel = |sp: Split| Selection {
            clips: p.split(sp).to_vec(),
            pairs: (0..set.pairs.len()).filter(|&i| pair_split[i] == sp).collect(),
        };
        let (train, val, test) = (sel(Split::Train), sel(Split::Val), sel(Split::Test));
        set.validate()?;
        Ok(Prepared { set, train, val, test })
    }
}
