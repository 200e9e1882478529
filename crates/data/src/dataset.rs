//! The prepared-dataset format (`motionlab-prepared`, version 1) and its reader.
//!
//! `motionlab prepare` writes one directory; the trainer and the evaluator open it with
//! [`PreparedSet::open`] and get every clip's features and joints with one read per shard.
//!
//! ```text
//! OUT/
//!   manifest.json          format "motionlab-prepared", version 1, source, feature mode, counts,
//!                          vocabularies, creation parameters, skipped inputs, and for every file
//!                          below its byte size and sha256. Written last: no manifest, no dataset.
//!   features.safetensors   "features" F32 [N_rows, 263]  HumanML3D features (not normalised), all
//!                                                          clips concatenated in meta.jsonl order
//!                          "offsets"  I64 [N_clips + 1]  clip i = rows offsets[i] .. offsets[i+1]
//!   joints.safetensors     "joints"   F32 [N_rows, 22, 3] joints recovered from those features
//!                                                          (one pose per feature row, metres, Y up)
//!                          "offsets"  I64 [N_clips + 1]  identical to the features' offsets
//!   meta.jsonl             one JSON object per clip (see [`ClipMeta`]), in shard order
//!   pairs.jsonl            one JSON object per pair (see [`crate::pairs::Pair`])
//!   Mean.npy, Std.npy      f32 (263,): mean and seven-group std of the train split's clips
//!   joint_stats.npy        f32 (2, 22, 3): per joint and axis mean ([0]) and std ([1]) of the
//!                          train split's recovered joints (hint normalisation)
//!   train.txt val.txt test.txt   ids of the split's single clips (role "clip"), one per line
//! ```
//!
//! Clip ids: a Bandai-Namco take keeps its file stem (`dataset-2_walk_active_001`), a CMU trial
//! becomes `cmu_02_01`; a window of a long take appends `_w00`, `_w01`, ...; a mirror prepends
//! `M` (HumanML3D's convention, `Mdataset-2_walk_active_001_w01`); a retimed copy (target of an
//! ER pair, role "retimed", never in the split lists) appends `_r0.50` etc. `frames` is always the
//! number of feature rows (T joint frames give T − 1 rows), at 20 fps.
//!
//! Arrays are little-endian. Safetensors is the format of the `safetensors` crate (8-byte header
//! length, JSON header, raw data); any safetensors reader (candle, Python) opens the shards.

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use motion::io::npy;
use motion::{Pose, NUM_JOINTS};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

pub use motion::features::{FeatureRow, JointStats, Stats, FEATURE_DIM};

use crate::pairs::{Pair, PairKind};
use crate::splits::Split;

/// The `format` field of every manifest.
pub const FORMAT_NAME: &str = "motionlab-prepared";
/// The version this code writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// What can go wrong reading or writing a prepared dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{path}, line {line}: {message}")]
    Line { path: PathBuf, line: usize, message: String },
    #[error("{path}: {source}")]
    Motion {
        path: PathBuf,
        #[source]
        source: motion::MotionError,
    },
    #[error("{0}")]
    Input(String),
}

impl DatasetError {
    pub fn invalid(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        DatasetError::Invalid { path: path.into(), message: message.into() }
    }
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io { path: path.into(), source }
    }
}

pub type Result<T> = std::result::Result<T, DatasetError>;

/// Whether a clip is a training sample on its own (S) or only the target of a pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// A single clip (task kind S), listed in its split's `.txt`.
    Clip,
    /// A retimed copy, only the target of an ER pair.
    Retimed,
}

/// Labels of a clip as given by its source.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Labels {
    /// Index into the manifest's merged content vocabulary (after the mirror swap).
    pub content_id: Option<usize>,
    /// Index into the manifest's merged style vocabulary.
    pub style_id: Option<usize>,
    /// The source's own content label of the take, e.g. `dataset-1_walk-left` (before mirroring).
    pub source_content: Option<String>,
    /// The source's own style label, e.g. `dataset-1_masculinity`.
    pub source_style: Option<String>,
    /// A free-text description from the source (CMU's trial description).
    pub description: Option<String>,
}

/// One line of `meta.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClipMeta {
    pub id: String,
    /// `bandai-namco`, `cmu` or `humanml3d`.
    pub source: String,
    /// `dataset-1`, `dataset-2`, `cmu`, `humanml3d`.
    pub dataset: String,
    /// Merged content label of what the clip shows (mirrors carry the swapped label).
    pub content: Option<String>,
    /// Merged style label.
    pub style: Option<String>,
    /// The take (recorded file) the clip was cut from; the split unit.
    pub take: String,
    pub mirrored: bool,
    pub role: Role,
    /// Rows `[start, end)` of the take's feature sequence this clip covers (windows, ER crops).
    pub window: Option<[usize; 2]>,
    /// Speed of a retimed copy (target = source played `speed` times as fast).
    pub speed: Option<f32>,
    /// Number of feature rows.
    pub frames: usize,
    pub split: Split,
    /// Paraphrased captions (the first is the canonical one); may be empty.
    pub captions: Vec<String>,
    pub labels: Labels,
}

/// Size and checksum of one file of the dataset.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    pub bytes: u64,
    pub sha256: String,
}

/// An input that was not turned into clips, and why.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Skipped {
    pub id: String,
    pub reason: String,
}

/// Counts stored in the manifest (recomputed and checked on open).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    pub clips: usize,
    pub rows: usize,
    pub pairs: usize,
    /// Single clips (role "clip") per split.
    pub clips_by_split: BTreeMap<String, usize>,
    pub retimed_clips: usize,
    pub pairs_by_kind: BTreeMap<String, usize>,
    /// Distinct takes per split.
    pub takes_by_split: BTreeMap<String, usize>,
}

/// Label vocabularies: `Labels::content_id` / `style_id` index these.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Vocab {
    pub contents: Vec<String>,
    pub styles: Vec<String>,
}

/// `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    /// What the set was built from, e.g. `bandai-namco+cmu` or `humanml3d`.
    pub source: String,
    /// Feature extraction mode (`hml3d`).
    pub feature_mode: String,
    pub fps: f32,
    pub feature_dim: usize,
    pub num_joints: usize,
    pub counts: Counts,
    pub vocab: Vocab,
    /// Where Mean/Std come from: `train split` or `kept from input`.
    pub stats_source: String,
    /// Creation parameters (inputs, lengths, window stride, speeds, tool version).
    pub params: serde_json::Value,
    pub skipped: Vec<Skipped>,
    pub files: BTreeMap<String, FileEntry>,
}

/// One clip as stored: its metadata, features (rows × 263) and joints (rows poses).
#[derive(Clone, Copy, Debug)]
pub struct ClipRef<'a> {
    pub index: usize,
    pub meta: &'a ClipMeta,
    pub features: &'a [FeatureRow],
    pub joints: &'a [Pose],
}

/// Options of [`PreparedSet::open_with`].
#[derive(Clone, Copy, Debug, Default)]
pub struct OpenOptions {
    /// Recompute the sha256 of every file and compare with the manifest (a few seconds per GB).
    pub verify_hashes: bool,
}

/// A prepared dataset in memory.
#[derive(Debug)]
pub struct PreparedSet {
    pub dir: PathBuf,
    pub manifest: Manifest,
    clips: Vec<ClipMeta>,
    /// clip i = rows offsets[i]..offsets[i+1]
    offsets: Vec<usize>,
    features: Vec<FeatureRow>,
    joints: Vec<Pose>,
    pairs: Vec<Pair>,
    stats: Stats,
    joint_stats: JointStats,
    splits: BTreeMap<Split, Vec<usize>>,
    index: HashMap<String, usize>,
}

impl PreparedSet {
    /// Opens and validates a dataset: format name and version, file sizes, shard shapes,
    /// offsets, meta and pair references, split lists, statistics shapes. Hashes are not
    /// recomputed (see [`PreparedSet::open_with`]).
    pub fn open(dir: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(dir, OpenOptions::default())
    }

    pub fn open_with(dir: impl AsRef<Path>, opts: OpenOptions) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        let mpath = dir.join("manifest.json");
        let mtext = fs::read_to_string(&mpath).map_err(|e| DatasetError::io(&mpath, e))?;
        let manifest: Manifest =
            serde_json::from_str(&mtext).map_err(|e| DatasetError::invalid(&mpath, format!("not a manifest: {e}")))?;
        if manifest.format != FORMAT_NAME {
            return Err(DatasetError::invalid(
                &mpath,
                format!("format is '{}', expected '{FORMAT_NAME}'", manifest.format),
            ));
        }
        if manifest.version != FORMAT_VERSION {
            return Err(DatasetError::invalid(
                &mpath,
                format!(
                    "format version {} is not supported (this build reads version {FORMAT_VERSION})",
                    manifest.version
                ),
            ));
        }
        if manifest.feature_dim != FEATURE_DIM || manifest.num_joints != NUM_JOINTS {
            return Err(DatasetError::invalid(
                &mpath,
                format!(
                    "feature_dim {} / num_joints {} (expected {FEATURE_DIM} / {NUM_JOINTS})",
                    manifest.feature_dim, manifest.num_joints
                ),
            ));
        }
        for name in REQUIRED_FILES {
            if !manifest.files.contains_key(*name) {
                return Err(DatasetError::invalid(&mpath, format!("the manifest lists no '{name}'")));
            }
        }
        let mut bytes_of: BTreeMap<&str, Vec<u8>> = BTreeMap::new();
        for (name, entry) in &manifest.files {
            let path = dir.join(name);
            let data = fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
            if data.len() as u64 != entry.bytes {
                return Err(DatasetError::invalid(
                    &path,
                    format!("{} bytes, the manifest says {}", data.len(), entry.bytes),
                ));
            }
            if opts.verify_hashes {
                let h = sha256_hex(&data);
                if h != entry.sha256 {
                    return Err(DatasetError::invalid(
                        &path,
                        format!("sha256 {h} does not match the manifest's {}", entry.sha256),
                    ));
                }
            }
            bytes_of.insert(name.as_str(), data);
        }

        let fpath = dir.join("features.safetensors");
        let (features, offsets) = read_shard(&fpath, &bytes_of["features.safetensors"], "features", &[FEATURE_DIM])?;
        let features: Vec<FeatureRow> =
            features.chunks_exact(FEATURE_DIM).map(|r| std::array::from_fn(|i| r[i])).collect();
        let jpath = dir.join("joints.safetensors");
        let (joints, joffsets) = read_shard(&jpath, &bytes_of["joints.safetensors"], "joints", &[NUM_JOINTS, 3])?;
        if joffsets != offsets {
            return Err(DatasetError::invalid(&jpath, "offsets differ from features.safetensors"));
        }
        let joints: Vec<Pose> = joints
            .chunks_exact(NUM_JOINTS * 3)
            .map(|p| std::array::from_fn(|j| [p[3 * j], p[3 * j + 1], p[3 * j + 2]]))
            .collect();
        if joints.len() != features.len() {
            return Err(DatasetError::invalid(
                &jpath,
                format!("{} rows, features have {}", joints.len(), features.len()),
            ));
        }

        let meta_path = dir.join("meta.jsonl");
        let clips: Vec<ClipMeta> = read_jsonl(&meta_path, &bytes_of["meta.jsonl"])?;
        if clips.len() + 1 != offsets.len() {
            return Err(DatasetError::invalid(
                &meta_path,
                format!("{} clips, the shards index {}", clips.len(), offsets.len() - 1),
            ));
        }
        let mut index = HashMap::with_capacity(clips.len());
        for (i, c) in clips.iter().enumerate() {
            let rows = offsets[i + 1] - offsets[i];
            if rows != c.frames {
                return Err(DatasetError::Line {
                    path: meta_path.clone(),
                    line: i + 1,
                    message: format!("clip '{}' says {} frames, the shards hold {rows} rows", c.id, c.frames),
                });
            }
            if index.insert(c.id.clone(), i).is_some() {
                return Err(DatasetError::Line {
                    path: meta_path.clone(),
                    line: i + 1,
                    message: format!("duplicate id '{}'", c.id),
                });
            }
        }

        let pairs_path = dir.join("pairs.jsonl");
        let pairs: Vec<Pair> = read_jsonl(&pairs_path, &bytes_of["pairs.jsonl"])?;
        for (line, p) in pairs.iter().enumerate() {
            for id in p.source.iter().chain(std::iter::once(&p.target)).chain(p.style.iter()) {
                if !index.contains_key(id) {
                    return Err(DatasetError::Line {
                        path: pairs_path.clone(),
                        line: line + 1,
                        message: format!("{} pair refers to unknown clip '{id}'", p.kind),
                    });
                }
            }
            if let (Some(src), Some([a, b])) = (&p.source, p.source_range) {
                let n = clips[index[src]].frames;
                if a >= b || b > n {
                    return Err(DatasetError::Line {
                        path: pairs_path.clone(),
                        line: line + 1,
                        message: format!("source_range [{a}, {b}) outside clip '{src}' of {n} rows"),
                    });
                }
            }
        }

        let mut splits = BTreeMap::new();
        for split in Split::ALL {
            let path = dir.join(format!("{split}.txt"));
            let text = std::str::from_utf8(&bytes_of[format!("{split}.txt").as_str()])
                .map_err(|_| DatasetError::invalid(&path, "not UTF-8"))?
                .to_string();
            let mut ids = Vec::new();
            for (line, id) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
                let Some(&i) = index.get(id.trim()) else {
                    return Err(DatasetError::Line {
                        path,
                        line: line + 1,
                        message: format!("unknown clip '{}'", id.trim()),
                    });
                };
                if clips[i].split != split {
                    return Err(DatasetError::Line {
                        path,
                        line: line + 1,
                        message: format!("clip '{}' belongs to the {} split", clips[i].id, clips[i].split),
                    });
                }
                ids.push(i);
            }
            splits.insert(split, ids);
        }

        let mean = read_vec(&dir.join("Mean.npy"), &bytes_of["Mean.npy"], &[FEATURE_DIM])?;
        let std = read_vec(&dir.join("Std.npy"), &bytes_of["Std.npy"], &[FEATURE_DIM])?;
        if let Some(i) = std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(DatasetError::invalid(dir.join("Std.npy"), format!("std[{i}] = {} is not positive", std[i])));
        }
        let js = read_vec(&dir.join("joint_stats.npy"), &bytes_of["joint_stats.npy"], &[2, NUM_JOINTS, 3])?;
        let pose_at = |base: usize| -> Pose {
            std::array::from_fn(|j| [js[base + 3 * j], js[base + 3 * j + 1], js[base + 3 * j + 2]])
        };
        let joint_stats = JointStats { mean: pose_at(0), std: pose_at(NUM_JOINTS * 3) };
        if let Some(i) = joint_stats.std.iter().flatten().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(DatasetError::invalid(dir.join("joint_stats.npy"), format!("std entry {i} is not positive")));
        }
        let stats = Stats { mean, std };

        let set =
            PreparedSet { dir, manifest, clips, offsets, features, joints, pairs, stats, joint_stats, splits, index };
        let counts = set.count();
        if counts != set.manifest.counts {
            return Err(DatasetError::invalid(
                mpath,
                format!("counts {:?} do not match the data {:?}", set.manifest.counts, counts),
            ));
        }
        Ok(set)
    }

    fn count(&self) -> Counts {
        count(&self.clips, &self.pairs, self.features.len())
    }

    /// Number of clips (single clips and retimed copies).
    pub fn len(&self) -> usize {
        self.clips.len()
    }
    pub fn is_empty(&self) -> bool {
        self.clips.is_empty()
    }
    /// Total feature rows over all clips.
    pub fn num_rows(&self) -> usize {
        self.features.len()
    }
    /// Clip `i` (in `meta.jsonl` order). Panics when out of range, like slice indexing.
    pub fn clip(&self, i: usize) -> ClipRef<'_> {
        let (a, b) = (self.offsets[i], self.offsets[i + 1]);
        ClipRef { index: i, meta: &self.clips[i], features: &self.features[a..b], joints: &self.joints[a..b] }
    }
    pub fn clip_by_id(&self, id: &str) -> Option<ClipRef<'_>> {
        self.index.get(id).map(|&i| self.clip(i))
    }
    pub fn index_of(&self, id: &str) -> Option<usize> {
        self.index.get(id).copied()
    }
    /// Metadata of all clips.
    pub fn metas(&self) -> &[ClipMeta] {
        &self.clips
    }
    /// Every clip in order.
    pub fn clips(&self) -> impl Iterator<Item = ClipRef<'_>> + '_ {
        (0..self.clips.len()).map(|i| self.clip(i))
    }
    /// Indices of the single clips (S) of a split, in the order of its `.txt`.
    pub fn split(&self, split: Split) -> &[usize] {
        &self.splits[&split]
    }
    pub fn pairs(&self) -> &[Pair] {
        &self.pairs
    }
    /// Pairs of one kind in one split.
    pub fn pairs_of(&self, kind: PairKind, split: Split) -> impl Iterator<Item = &Pair> + '_ {
        self.pairs.iter().filter(move |p| p.kind == kind && p.split == split)
    }
    /// Feature Mean/Std (`Mean.npy`, `Std.npy`).
    pub fn stats(&self) -> &Stats {
        &self.stats
    }
    /// Joint mean/std for hints (`joint_stats.npy`).
    pub fn joint_stats(&self) -> &JointStats {
        &self.joint_stats
    }
    /// `(x − Mean) / Std` of one row.
    pub fn normalise(&self, row: &FeatureRow) -> FeatureRow {
        std::array::from_fn(|i| (row[i] - self.stats.mean[i]) / self.stats.std[i])
    }
    /// The concatenated features of all clips (N_rows) and the clip offsets (N_clips + 1).
    pub fn all_features(&self) -> (&[FeatureRow], &[usize]) {
        (&self.features, &self.offsets)
    }
    pub fn all_joints(&self) -> &[Pose] {
        &self.joints
    }
}

/// The files every dataset has (besides the manifest).
pub const REQUIRED_FILES: &[&str] = &[
    "features.safetensors",
    "joints.safetensors",
    "meta.jsonl",
    "pairs.jsonl",
    "Mean.npy",
    "Std.npy",
    "joint_stats.npy",
    "train.txt",
    "val.txt",
    "test.txt",
];

fn count(clips: &[ClipMeta], pairs: &[Pair], rows: usize) -> Counts {
    let mut c = Counts { clips: clips.len(), rows, pairs: pairs.len(), ..Default::default() };
    let mut takes: BTreeMap<String, std::collections::BTreeSet<&str>> = BTreeMap::new();
    for s in Split::ALL {
        c.clips_by_split.insert(s.to_string(), 0);
        takes.insert(s.to_string(), Default::default());
    }
    for m in clips {
        match m.role {
            Role::Clip => *c.clips_by_split.get_mut(m.split.as_str()).unwrap() += 1,
            Role::Retimed => c.retimed_clips += 1,
        }
        takes.get_mut(m.split.as_str()).unwrap().insert(&m.take);
    }
    c.takes_by_split = takes.into_iter().map(|(k, v)| (k, v.len())).collect();
    for p in pairs {
        *c.pairs_by_kind.entry(p.kind.to_string()).or_default() += 1;
    }
    c
}

pub(crate) fn sha256_hex(data: &[u8]) -> String {
    let d = Sha256::digest(data);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

fn read_shard(path: &Path, bytes: &[u8], name: &str, row_shape: &[usize]) -> Result<(Vec<f32>, Vec<usize>)> {
    use safetensors::{Dtype, SafeTensors};
    let st = SafeTensors::deserialize(bytes)
        .map_err(|e| DatasetError::invalid(path, format!("not a safetensors file: {e}")))?;
    let t = st.tensor(name).map_err(|e| DatasetError::invalid(path, format!("tensor '{name}': {e}")))?;
    if t.dtype() != Dtype::F32 || t.shape().len() != 1 + row_shape.len() || t.shape()[1..] != *row_shape {
        return Err(DatasetError::invalid(
            path,
            format!("tensor '{name}' is {:?} {:?}, expected F32 [N, {row_shape:?}]", t.dtype(), t.shape()),
        ));
    }
    let n_rows = t.shape()[0];
    let data: Vec<f32> = t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    let o = st.tensor("offsets").map_err(|e| DatasetError::invalid(path, format!("tensor 'offsets': {e}")))?;
    if o.dtype() != Dtype::I64 || o.shape().len() != 1 || o.shape()[0] == 0 {
        return Err(DatasetError::invalid(
            path,
            format!("tensor 'offsets' is {:?} {:?}, expected I64 [N_clips + 1]", o.dtype(), o.shape()),
        ));
    }
    let mut offsets = Vec::with_capacity(o.shape()[0]);
    for b in o.data().chunks_exact(8) {
        let v = i64::from_le_bytes(b.try_into().unwrap());
        if v < 0 || v as u64 > n_rows as u64 {
            return Err(DatasetError::invalid(path, format!("offset {v} outside 0..={n_rows}")));
        }
        offsets.push(v as usize);
    }
    if offsets[0] != 0 || *offsets.last().unwrap() != n_rows || offsets.windows(2).any(|w| w[0] > w[1]) {
        return Err(DatasetError::invalid(path, format!("offsets must rise from 0 to {n_rows}")));
    }
    Ok((data, offsets))
}

fn read_jsonl<T: serde::de::DeserializeOwned>(path: &Path, bytes: &[u8]) -> Result<Vec<T>> {
    let text = std::str::from_utf8(bytes).map_err(|_| DatasetError::invalid(path, "not UTF-8"))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v = serde_json::from_str(line).map_err(|e| DatasetError::Line {
            path: path.to_path_buf(),
            line: i + 1,
            message: e.to_string(),
        })?;
        out.push(v);
    }
    Ok(out)
}

fn read_vec(path: &Path, bytes: &[u8], shape: &[usize]) -> Result<Vec<f32>> {
    let a = npy::read_npy(bytes).map_err(|e| DatasetError::Motion { path: path.to_path_buf(), source: e })?;
    if a.shape != shape {
        return Err(DatasetError::invalid(path, format!("shape {:?}, expected {shape:?}", a.shape)));
    }
    Ok(a.data)
}

/// Accumulates clips and writes a dataset directory.
#[derive(Default)]
pub struct DatasetWriter {
    clips: Vec<ClipMeta>,
    offsets: Vec<usize>,
    /// Little-endian f32 bytes of all feature rows.
    features: Vec<u8>,
    /// Little-endian f32 bytes of all joints.
    joints: Vec<u8>,
}

impl DatasetWriter {
    pub fn new() -> Self {
        DatasetWriter { offsets: vec![0], ..Default::default() }
    }

    /// Adds one clip; `features` and `joints` must have `meta.frames` rows.
    pub fn push(&mut self, mut meta: ClipMeta, features: &[FeatureRow], joints: &[Pose]) -> Result<()> {
        if features.len() != joints.len() {
            return Err(DatasetError::Input(format!(
                "clip '{}': {} feature rows but {} poses",
                meta.id,
                features.len(),
                joints.len()
            )));
        }
        meta.frames = features.len();
        for r in features {
            for v in r {
                self.features.extend_from_slice(&v.to_le_bytes());
            }
        }
        for p in joints {
            for v in p.iter().flatten() {
                self.joints.extend_from_slice(&v.to_le_bytes());
            }
        }
        self.offsets.push(self.offsets.last().unwrap() + features.len());
        self.clips.push(meta);
        Ok(())
    }

    pub fn metas(&self) -> &[ClipMeta] {
        &self.clips
    }
    pub fn len(&self) -> usize {
        self.clips.len()
    }
    pub fn is_empty(&self) -> bool {
        self.clips.is_empty()
    }

    /// Features of clip `i` (decoded from the buffer).
    pub fn features_of(&self, i: usize) -> Vec<FeatureRow> {
        let (a, b) = (self.offsets[i], self.offsets[i + 1]);
        self.features[a * FEATURE_DIM * 4..b * FEATURE_DIM * 4]
            .chunks_exact(FEATURE_DIM * 4)
            .map(|r| std::array::from_fn(|k| f32::from_le_bytes(r[4 * k..4 * k + 4].try_into().unwrap())))
            .collect()
    }

    /// Joints of clip `i` (decoded from the buffer).
    pub fn joints_of(&self, i: usize) -> Vec<Pose> {
        let (a, b) = (self.offsets[i], self.offsets[i + 1]);
        let w = NUM_JOINTS * 3 * 4;
        self.joints[a * w..b * w]
            .chunks_exact(w)
            .map(|p| {
                let f = |k: usize| f32::from_le_bytes(p[4 * k..4 * k + 4].try_into().unwrap());
                std::array::from_fn(|j| [f(3 * j), f(3 * j + 1), f(3 * j + 2)])
            })
            .collect()
    }

    /// Writes every file of the dataset into `out` (created if missing), the manifest last.
    /// `manifest` supplies source, feature mode, vocab, params, skipped and stats source;
    /// counts and files are filled in here.
    pub fn write(
        self,
        out: &Path,
        pairs: &[Pair],
        stats: &Stats,
        joint_stats: &JointStats,
        mut manifest: Manifest,
    ) -> Result<Manifest> {
        fs::create_dir_all(out).map_err(|e| DatasetError::io(out, e))?;
        let mpath = out.join("manifest.json");
        if mpath.exists() {
            fs::remove_file(&mpath).map_err(|e| DatasetError::io(&mpath, e))?;
        }
        let n_rows = *self.offsets.last().unwrap();
        let offsets_bytes: Vec<u8> = self.offsets.iter().flat_map(|o| (*o as i64).to_le_bytes()).collect();
        let mut files = BTreeMap::new();
        let mut put = |name: &str, data: &[u8]| -> Result<()> {
            let path = out.join(name);
            write_file(&path, data)?;
            files.insert(name.to_string(), FileEntry { bytes: data.len() as u64, sha256: sha256_hex(data) });
            Ok(())
        };
        put(
            "features.safetensors",
            &safetensors_bytes(&[
                ("features", safetensors::Dtype::F32, vec![n_rows, FEATURE_DIM], &self.features),
                ("offsets", safetensors::Dtype::I64, vec![self.offsets.len()], &offsets_bytes),
            ])?,
        )?;
        put(
            "joints.safetensors",
            &safetensors_bytes(&[
                ("joints", safetensors::Dtype::F32, vec![n_rows, NUM_JOINTS, 3], &self.joints),
                ("offsets", safetensors::Dtype::I64, vec![self.offsets.len()], &offsets_bytes),
            ])?,
        )?;
        let mut meta = String::new();
        for m in &self.clips {
            meta.push_str(&serde_json::to_string(m).expect("clip meta serialises"));
            meta.push('\n');
        }
        put("meta.jsonl", meta.as_bytes())?;
        let mut pj = String::new();
        for p in pairs {
            pj.push_str(&serde_json::to_string(p).expect("pair serialises"));
            pj.push('\n');
        }
        put("pairs.jsonl", pj.as_bytes())?;
        put("Mean.npy", &npy::write_npy(&[FEATURE_DIM], &stats.mean))?;
        put("Std.npy", &npy::write_npy(&[FEATURE_DIM], &stats.std))?;
        let js: Vec<f32> = joint_stats.mean.iter().chain(joint_stats.std.iter()).flatten().copied().collect();
        put("joint_stats.npy", &npy::write_npy(&[2, NUM_JOINTS, 3], &js))?;
        for split in Split::ALL {
            let mut text = String::new();
            for m in self.clips.iter().filter(|m| m.split == split && m.role == Role::Clip) {
                text.push_str(&m.id);
                text.push('\n');
            }
            put(&format!("{split}.txt"), text.as_bytes())?;
        }
        manifest.format = FORMAT_NAME.to_string();
        manifest.version = FORMAT_VERSION;
        manifest.feature_dim = FEATURE_DIM;
        manifest.num_joints = NUM_JOINTS;
        manifest.counts = count(&self.clips, pairs, n_rows);
        manifest.files = files;
        let text = serde_json::to_string_pretty(&manifest).expect("manifest serialises");
        write_file(&mpath, text.as_bytes())?;
        Ok(manifest)
    }
}

fn write_file(path: &Path, data: &[u8]) -> Result<()> {
    let mut f = fs::File::create(path).map_err(|e| DatasetError::io(path, e))?;
    f.write_all(data).map_err(|e| DatasetError::io(path, e))
}

type TensorSpec<'a> = (&'a str, safetensors::Dtype, Vec<usize>, &'a [u8]);

fn safetensors_bytes(tensors: &[TensorSpec<'_>]) -> Result<Vec<u8>> {
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .map(|(name, dtype, shape, data)| {
            safetensors::tensor::TensorView::new(*dtype, shape.clone(), data)
                .map(|v| (name.to_string(), v))
                .map_err(|e| DatasetError::Input(format!("tensor '{name}': {e}")))
        })
        .collect::<Result<_>>()?;
    let mut info = HashMap::new();
    info.insert("format".to_string(), FORMAT_NAME.to_string());
    safetensors::tensor::serialize(views, Some(info)).map_err(|e| DatasetError::Input(format!("safetensors: {e}")))
}

/// File name of the text embedding cache inside a prepared directory: the MiniLM token states
/// and sentence vectors of every string of [`PreparedSet::texts`], built once on first use.
pub const TEXT_CACHE: &str = "text_cache.safetensors";

/// sha256 (hex) of a prepared directory's `manifest.json` (which run or evaluator was fitted
/// on which data).
pub fn manifest_hash(dir: &Path) -> Result<String> {
    let path = dir.join("manifest.json");
    let bytes = fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
    Ok(Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect())
}

impl PreparedSet {
    /// Every distinct string a model or the evaluator may ask the text cache for: the task
    /// instructions, captions and edit texts, in first-seen order.
    pub fn texts(&self) -> Vec<String> {
        let mut out: Vec<String> = crate::task::Task::distinct_instructions().into_iter().map(str::to_string).collect();
        for m in self.metas() {
            out.extend(m.captions.iter().cloned());
        }
        for p in self.pairs() {
            out.extend(p.texts.iter().cloned());
        }
        let mut seen = std::collections::HashSet::new();
        out.retain(|s| seen.insert(s.clone()));
        out
    }
}
