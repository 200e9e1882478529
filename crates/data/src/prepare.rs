//! `motionlab prepare`: builds a prepared dataset (see [`crate::dataset`]) from the Bandai-Namco
//! datasets (plus the CMU ASF/AMC sample), or from a directory in the HumanML3D layout.
//!
//! Bandai-Namco / CMU pipeline, per take (one BVH or AMC file), on all cores:
//! 1. import to 22 joints at 20 fps (`motion::io::bvh::import_bvh`, `motion::io::amc::import_asf_amc`);
//! 2. HumanML3D features (mode `hml3d`) of the take and of its mirror (`motion::mirror`);
//! 3. takes shorter than `min_rows` feature rows are skipped (reported); takes longer than
//!    `max_rows` (196) are cut into windows of `max_rows` rows every `stride` rows (98), plus one
//!    ending at the take's end unless it would start under `stride / 4` rows after the previous
//!    one (see [`window_ranges`]); each window's joints are recovered from its features;
//! 4. one ER retime per take: the first window's first rows retimed at a speed chosen by hash
//!    (see [`crate::pairs::plan_retime`]), features re-extracted, stored as a "retimed" clip.
//!
//! Then splits by take ([`crate::splits`]), pairs ([`crate::pairs`]), Mean/Std (seven-group
//! rule) and joint statistics over the train split's single clips, and the files.
//! Takes that fail (missing BVH, import error, too short) are listed with the reason in the
//! report and in the manifest's `skipped`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use motion::features::{extract_features, recover_joints, ExtractMode, FeatureRow, JointStats, Stats};
use motion::mirror::mirror_poses;
use motion::resample::retime_poses;
use motion::{Pose, FPS};

use crate::captions::{
    self, cmu_captions, cmu_fallback_captions, compose_captions, mirrored_content, CONTENTS, STYLES,
};
use crate::dataset::{ClipMeta, DatasetError, DatasetWriter, Labels, Manifest, Result, Role, Skipped, Vocab};
use crate::hml3d_dir::read_hml3d_dir;
use crate::pairs::{build_pairs, plan_retime, retime_pair, Pair, MAX_ROWS, MIN_ROWS};
use crate::splits::{assign_splits, Split, TakeKey};

/// Progress reporting (the CLI draws a bar; tests pass [`NoProgress`]).
pub trait Progress: Sync {
    /// A new stage with `total` steps (0 when unknown).
    fn stage(&self, name: &str, total: u64);
    /// `n` more steps of the current stage done.
    fn inc(&self, n: u64);
    /// A line of information.
    fn note(&self, msg: &str);
}

/// Reports nothing.
pub struct NoProgress;

impl Progress for NoProgress {
    fn stage(&self, _: &str, _: u64) {}
    fn inc(&self, _: u64) {}
    fn note(&self, _: &str) {}
}

/// Options of the Bandai-Namco and HumanML3D pipelines.
#[derive(Clone, Debug)]
pub struct PrepareOptions {
    /// Shortest clip kept, in feature rows (DESIGN: 40).
    pub min_rows: usize,
    /// Longest clip stored, in feature rows; longer takes are windowed (196).
    pub max_rows: usize,
    /// Rows between window starts (98: windows overlap by half).
    pub stride: usize,
    /// Worker threads; 0 = all cores.
    pub threads: usize,
    /// Add one ER (retimed) clip per take.
    pub retime: bool,
    /// HumanML3D input: keep its Mean.npy/Std.npy instead of recomputing them on train.
    pub keep_stats: bool,
    /// Where to unpack the shared Bandai-Namco folder (default `<out>/.unpacked`).
    pub unpack_dir: Option<PathBuf>,
}

impl Default for PrepareOptions {
    fn default() -> Self {
        PrepareOptions {
            min_rows: MIN_ROWS,
            max_rows: MAX_ROWS,
            stride: 98,
            threads: 0,
            retime: true,
            keep_stats: false,
            unpack_dir: None,
        }
    }
}

/// What a prepare run did.
#[derive(Clone, Debug)]
pub struct PrepareReport {
    pub manifest: Manifest,
    pub seconds: f64,
}

/// The windows `[start, end)` of a sequence of `n` rows: the whole sequence when `n ≤ max`,
/// otherwise windows of `max` rows starting every `stride` rows, plus one ending at `n` unless
/// it would start less than `stride / 4` rows after the previous window (then at most
/// `stride / 4` rows at the end are left out, instead of storing a near-duplicate window).
pub fn window_ranges(n: usize, max: usize, stride: usize) -> Vec<(usize, usize)> {
    if n <= max {
        return vec![(0, n)];
    }
    let stride = stride.max(1);
    let min_shift = (stride / 4).max(1);
    let mut out = Vec::new();
    let mut s = 0;
    while s + max <= n {
        out.push((s, s + max));
        s += stride;
    }
    let prev = out.last().expect("n > max gives a first window").0;
    if n - max >= prev + min_shift {
        out.push((n - max, n));
    }
    out
}

/// Where a take's motion comes from.
#[derive(Clone, Debug)]
enum TakeSource {
    Bvh(PathBuf),
    Amc { asf: PathBuf, amc: PathBuf },
}

/// One recorded file with its labels.
#[derive(Clone, Debug)]
struct Take {
    id: String,
    source: &'static str,
    dataset: String,
    /// Merged content/style index (Bandai-Namco).
    content: Option<usize>,
    style: Option<usize>,
    raw_content: Option<String>,
    raw_style: Option<String>,
    description: Option<String>,
    captions: Vec<String>,
    file: TakeSource,
}

impl Take {
    fn stratum(&self) -> String {
        match (self.content, self.style) {
            (Some(c), Some(s)) => format!("{}|{}|{}", self.dataset, CONTENTS[c].name, STYLES[s].name),
            _ => format!("{}|{}", self.dataset, self.id),
        }
    }
}

/// A clip computed from a take (split filled in later).
struct ClipData {
    meta: ClipMeta,
    features: Vec<FeatureRow>,
    joints: Vec<Pose>,
}

struct TakeOutput {
    clips: Vec<ClipData>,
    /// (source clip id, target clip id, speed, source rows)
    retime: Option<(String, String, f32, usize)>,
}

/// Finds the Bandai-Namco dataset directories (`…/cfg`, `…/data`) under `dir`, unpacking the
/// shared folder (`dataset-1/` + `dataset-2_*.tar.xz` + `unpack.sh`) first when given that.
fn bandai_dirs(dir: &Path, out: &Path, opts: &PrepareOptions, progress: &dyn Progress) -> Result<Vec<PathBuf>> {
    let is_set = |p: &Path| p.join("cfg").is_dir() && p.join("data").is_dir();
    let find = |base: &Path| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(base)
            .map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| is_set(p)).collect())
            .unwrap_or_default();
        v.sort();
        v
    };
    if is_set(dir) {
        return Ok(vec![dir.to_path_buf()]);
    }
    let script = dir.join("unpack.sh");
    if !script.is_file() {
        for base in [dir.join("dataset"), dir.to_path_buf()] {
            let v = find(&base);
            if !v.is_empty() {
                return Ok(v);
            }
        }
    }
    let script = dir.join("unpack.sh");
    if script.is_file() {
        let dest = opts.unpack_dir.clone().unwrap_or_else(|| out.join(".unpacked"));
        let stamp = dest.join(".complete");
        if !stamp.exists() {
            progress.note(&format!("unpacking {} into {} (runs {})", dir.display(), dest.display(), script.display()));
            std::fs::create_dir_all(&dest).map_err(|e| DatasetError::io(&dest, e))?;
            let st = Command::new("sh")
                .arg(&script)
                .arg(&dest)
                .stdout(std::process::Stdio::null())
                .status()
                .map_err(|e| DatasetError::io(&script, e))?;
            if !st.success() {
                return Err(DatasetError::invalid(&script, format!("unpack.sh failed ({st}); see its message above")));
            }
            std::fs::write(&stamp, b"unpack.sh finished\n").map_err(|e| DatasetError::io(&stamp, e))?;
        } else {
            progress.note(&format!("using the unpacked copy in {}", dest.display()));
        }
        let v = find(&dest.join("dataset"));
        if v.is_empty() {
            return Err(DatasetError::invalid(&dest, "unpack.sh produced no dataset/*/cfg + data"));
        }
        return Ok(v);
    }
    Err(DatasetError::invalid(
        dir,
        "not a Bandai-Namco folder: expected cfg/ + data/, dataset/Bandai-Namco-Research-Motiondataset-N/, or the shared folder with unpack.sh",
    ))
}

fn read_labels(path: &Path) -> Result<Vec<String>> {
    let t = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    Ok(t.lines().map(|l| l.trim().to_string()).filter(|l| !l.is_empty()).collect())
}

/// Lists the takes of one Bandai-Namco dataset directory; clips without BVH or with bad labels
/// go to `skipped`.
fn bandai_takes(dir: &Path, takes: &mut Vec<Take>, skipped: &mut Vec<Skipped>) -> Result<()> {
    let contents = read_labels(&dir.join("cfg/content_label.txt"))?;
    let styles = read_labels(&dir.join("cfg/style_label.txt"))?;
    let data = dir.join("data");
    let mut entries: Vec<PathBuf> = std::fs::read_dir(&data)
        .map_err(|e| DatasetError::io(&data, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for p in &entries {
        let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("");
        let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or("").to_string();
        if ext == "bvh" && !p.with_extension("json").exists() {
            skipped.push(Skipped { id: stem, reason: "BVH without its .json labels".into() });
            continue;
        }
        if ext != "json" {
            continue;
        }
        let bvh = p.with_extension("bvh");
        if !bvh.exists() {
            skipped.push(Skipped { id: stem, reason: "no BVH file (only its .json labels)".into() });
            continue;
        }
        let labels = (|| -> std::result::Result<(String, String), String> {
            let t = std::fs::read_to_string(p).map_err(|e| e.to_string())?;
            let v: serde_json::Value = serde_json::from_str(&t).map_err(|e| format!("labels: {e}"))?;
            let get = |k: &str, list: &[String]| -> std::result::Result<String, String> {
                let i = v.get(k).and_then(|x| x.as_u64()).ok_or(format!("labels: no integer '{k}'"))? as usize;
                list.get(i).cloned().ok_or(format!("labels: {k} {i} outside the {} labels of cfg", list.len()))
            };
            Ok((get("content", &contents)?, get("style", &styles)?))
        })();
        let (rc, rs) = match labels {
            Ok(x) => x,
            Err(reason) => {
                skipped.push(Skipped { id: stem, reason });
                continue;
            }
        };
        let (Some(ci), Some(si)) = (captions::content_index(&rc), captions::style_index(&rs)) else {
            skipped.push(Skipped {
                id: stem,
                reason: format!("labels '{rc}' / '{rs}' are not in the merged vocabularies"),
            });
            continue;
        };
        let dataset = rc.split_once('_').map(|(d, _)| d.to_string()).unwrap_or_else(|| "bandai-namco".into());
        takes.push(Take {
            id: stem,
            source: "bandai-namco",
            dataset,
            content: Some(ci),
            style: Some(si),
            raw_content: Some(rc),
            raw_style: Some(rs),
            description: None,
            captions: compose_captions(ci, si),
            file: TakeSource::Bvh(bvh),
        });
    }
    Ok(())
}

/// Lists the CMU trials of `descriptions.tsv` (`subjects/SS/SS.asf` + `SS_TT.amc`).
fn cmu_takes(dir: &Path, takes: &mut Vec<Take>, skipped: &mut Vec<Skipped>) -> Result<()> {
    let path = dir.join("descriptions.tsv");
    let t = std::fs::read_to_string(&path).map_err(|e| DatasetError::io(&path, e))?;
    for (i, line) in t.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<&str> = line.split('\t').collect();
        if cols.len() < 3 {
            return Err(DatasetError::Line {
                path,
                line: i + 1,
                message: "expected trial, subject, description".into(),
            });
        }
        let (trial, subject, description) = (cols[0].trim(), cols[1].trim(), cols[2].trim());
        let id = format!("cmu_{trial}");
        let asf = dir.join("subjects").join(subject).join(format!("{subject}.asf"));
        let amc = dir.join("subjects").join(subject).join(format!("{trial}.amc"));
        if !asf.exists() || !amc.exists() {
            skipped.push(Skipped { id, reason: format!("missing {} or {}", asf.display(), amc.display()) });
            continue;
        }
        takes.push(Take {
            id,
            source: "cmu",
            dataset: "cmu".into(),
            content: None,
            style: None,
            raw_content: None,
            raw_style: None,
            description: Some(description.to_string()),
            captions: cmu_captions(trial).unwrap_or_else(|| cmu_fallback_captions(description)),
            file: TakeSource::Amc { asf, amc },
        });
    }
    Ok(())
}

fn read_text(p: &Path) -> std::result::Result<String, String> {
    std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))
}

/// Imports and processes one take; `Err` is the reason it is skipped.
fn process_take(t: &Take, opts: &PrepareOptions) -> std::result::Result<TakeOutput, String> {
    let motion = match &t.file {
        TakeSource::Bvh(p) => motion::io::bvh::import_bvh(&read_text(p)?),
        TakeSource::Amc { asf, amc } => motion::io::amc::import_asf_amc(&read_text(asf)?, &read_text(amc)?),
    }
    .map_err(|e| format!("import: {e}"))?;
    if (motion.fps - FPS).abs() > 1e-3 {
        return Err(format!("import gave {} fps, expected {FPS}", motion.fps));
    }
    let poses = motion.poses;
    let rows = extract_features(&poses, ExtractMode::Hml3d).map_err(|e| format!("features: {e}"))?;
    if rows.len() < opts.min_rows {
        return Err(format!("too short: {} feature rows (at least {} needed)", rows.len(), opts.min_rows));
    }
    let mposes = mirror_poses(&poses);
    let mrows = extract_features(&mposes, ExtractMode::Hml3d).map_err(|e| format!("features of the mirror: {e}"))?;
    if mrows.len() != rows.len() {
        return Err(format!("mirror has {} rows, original {}", mrows.len(), rows.len()));
    }
    let windows = window_ranges(rows.len(), opts.max_rows, opts.stride);
    let mut clips = Vec::new();
    for mirrored in [false, true] {
        let all = if mirrored { &mrows } else { &rows };
        let content = t.content.map(|c| if mirrored { mirrored_content(c) } else { c });
        let caps: Vec<String> = match (content, t.style) {
            (Some(c), Some(s)) => compose_captions(c, s),
            _ if mirrored => t.captions.iter().map(|c| motion::mirror::mirror_text(c)).collect(),
            _ => t.captions.clone(),
        };
        for (k, &(a, b)) in windows.iter().enumerate() {
            let base = if windows.len() == 1 { t.id.clone() } else { format!("{}_w{k:02}", t.id) };
            let id = if mirrored { format!("M{base}") } else { base };
            let features = all[a..b].to_vec();
            let joints = recover_joints(&features);
            clips.push(ClipData {
                meta: meta(t, id, mirrored, content, Role::Clip, [a, b], None, caps.clone()),
                features,
                joints,
            });
        }
    }
    let mut retime = None;
    if opts.retime {
        let (a, b) = windows[0];
        if let Some((speed, n)) = plan_retime(&t.id, b - a, opts.min_rows) {
            // Rows a..a+n come from joint frames a..=a+n.
            let crop = &poses[a..a + n + 1];
            let rposes = retime_poses(crop, speed).map_err(|e| format!("retime: {e}"))?;
            let mut rrows = extract_features(&rposes, ExtractMode::Hml3d)
                .map_err(|e| format!("features of the retimed copy: {e}"))?;
            rrows.truncate(opts.max_rows);
            if rrows.len() >= opts.min_rows {
                let src_id = clips[0].meta.id.clone();
                let id = format!("{src_id}_r{speed:.2}");
                let joints = recover_joints(&rrows);
                let m = meta(
                    t,
                    id.clone(),
                    false,
                    t.content,
                    Role::Retimed,
                    [a, a + n],
                    Some(speed),
                    clips[0].meta.captions.clone(),
                );
                clips.push(ClipData { meta: m, features: rrows, joints });
                retime = Some((src_id, id, speed, n));
            }
        }
    }
    Ok(TakeOutput { clips, retime })
}

#[allow(clippy::too_many_arguments)]
fn meta(
    t: &Take,
    id: String,
    mirrored: bool,
    content: Option<usize>,
    role: Role,
    window: [usize; 2],
    speed: Option<f32>,
    captions: Vec<String>,
) -> ClipMeta {
    ClipMeta {
        id,
        source: t.source.to_string(),
        dataset: t.dataset.clone(),
        content: content.map(|c| CONTENTS[c].name.to_string()),
        style: t.style.map(|s| STYLES[s].name.to_string()),
        take: t.id.clone(),
        mirrored,
        role,
        window: Some(window),
        speed,
        frames: 0,
        split: Split::Train,
        captions,
        labels: Labels {
            content_id: content,
            style_id: t.style,
            source_content: t.raw_content.clone(),
            source_style: t.raw_style.clone(),
            description: t.description.clone(),
        },
    }
}

fn threads(opts: &PrepareOptions) -> usize {
    if opts.threads > 0 {
        opts.threads
    } else {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    }
}

/// Runs `f` over `items` on `n` threads; results in input order.
fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    n: usize,
    progress: &dyn Progress,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let mut parts: Vec<Vec<(usize, R)>> = Vec::new();
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..n.max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= items.len() {
                            break;
                        }
                        out.push((i, f(&items[i])));
                        progress.inc(1);
                    }
                    out
                })
            })
            .collect();
        for h in handles {
            parts.push(h.join().expect("a prepare worker panicked"));
        }
    });
    let mut all: Vec<(usize, R)> = parts.into_iter().flatten().collect();
    all.sort_by_key(|(i, _)| *i);
    all.into_iter().map(|(_, r)| r).collect()
}

fn vocab() -> Vocab {
    Vocab {
        contents: CONTENTS.iter().map(|c| c.name.to_string()).collect(),
        styles: STYLES.iter().map(|s| s.name.to_string()).collect(),
    }
}

fn empty_manifest(
    source: &str,
    stats_source: &str,
    params: serde_json::Value,
    skipped: Vec<Skipped>,
    vocab: Vocab,
) -> Manifest {
    Manifest {
        format: String::new(),
        version: 0,
        source: source.to_string(),
        feature_mode: "hml3d".into(),
        fps: FPS,
        feature_dim: 0,
        num_joints: 0,
        counts: Default::default(),
        vocab,
        stats_source: stats_source.to_string(),
        params,
        skipped,
        files: Default::default(),
    }
}

/// Statistics over the train split's single clips.
fn train_stats(clips: &[ClipData]) -> Result<(Stats, JointStats)> {
    let train: Vec<&ClipData> =
        clips.iter().filter(|c| c.meta.split == Split::Train && c.meta.role == Role::Clip).collect();
    let f: Vec<&[FeatureRow]> = train.iter().map(|c| c.features.as_slice()).collect();
    let j: Vec<&[Pose]> = train.iter().map(|c| c.joints.as_slice()).collect();
    let stats = Stats::from_features(&f).map_err(|e| DatasetError::Input(format!("train statistics: {e}")))?;
    let js = JointStats::from_joints(&j).map_err(|e| DatasetError::Input(format!("train joint statistics: {e}")))?;
    Ok((stats, js))
}

fn write_all(
    out: &Path,
    clips: Vec<ClipData>,
    pairs: &[Pair],
    stats: &Stats,
    js: &JointStats,
    manifest: Manifest,
) -> Result<Manifest> {
    let mut w = DatasetWriter::new();
    for c in clips {
        w.push(c.meta, &c.features, &c.joints)?;
    }
    w.write(out, pairs, stats, js, manifest)
}

/// Builds a prepared dataset from Bandai-Namco (and optionally the CMU sample) into `out`.
pub fn prepare_bandai(
    bandai_dir: &Path,
    cmu_dir: Option<&Path>,
    out: &Path,
    opts: &PrepareOptions,
    progress: &dyn Progress,
) -> Result<PrepareReport> {
    let t0 = Instant::now();
    let mut takes = Vec::new();
    let mut skipped = Vec::new();
    let dirs = bandai_dirs(bandai_dir, out, opts, progress)?;
    for d in &dirs {
        bandai_takes(d, &mut takes, &mut skipped)?;
    }
    if let Some(c) = cmu_dir {
        cmu_takes(c, &mut takes, &mut skipped)?;
    }
    if takes.is_empty() {
        return Err(DatasetError::invalid(bandai_dir, "no clips found"));
    }
    takes.sort_by(|a, b| a.id.cmp(&b.id));
    if let Some(w) = takes.windows(2).find(|w| w[0].id == w[1].id) {
        return Err(DatasetError::Input(format!("clip '{}' appears twice in the input", w[0].id)));
    }
    let n_threads = threads(opts);
    progress.stage(&format!("import {} takes on {n_threads} threads", takes.len()), takes.len() as u64);
    let results = parallel_map(&takes, n_threads, progress, |t| process_take(t, opts));

    // Splits over the takes that produced clips.
    let mut ok: Vec<(Take, TakeOutput)> = Vec::new();
    for (t, r) in takes.into_iter().zip(results) {
        match r {
            Ok(o) => ok.push((t, o)),
            Err(reason) => skipped.push(Skipped { id: t.id.clone(), reason }),
        }
    }
    skipped.sort_by(|a, b| a.id.cmp(&b.id));
    let keys: Vec<TakeKey> = ok.iter().map(|(t, _)| TakeKey { stratum: t.stratum(), name: t.id.clone() }).collect();
    let splits = assign_splits(&keys);
    let mut clips: Vec<ClipData> = Vec::new();
    let mut retimes = Vec::new();
    for ((_, o), split) in ok.into_iter().zip(splits) {
        for mut c in o.clips {
            c.meta.split = split;
            clips.push(c);
        }
        if let Some(r) = o.retime {
            retimes.push(r);
        }
    }
    progress.stage("pairs and statistics", 0);
    let metas: Vec<ClipMeta> = clips.iter().map(|c| c.meta.clone()).collect();
    let mut pairs = build_pairs(&metas);
    let by_id: BTreeMap<&str, &ClipMeta> = metas.iter().map(|m| (m.id.as_str(), m)).collect();
    for (src, tgt, speed, n) in &retimes {
        pairs.push(retime_pair(by_id[src.as_str()], by_id[tgt.as_str()], *speed, *n));
    }
    pairs.sort_by(|a, b| (a.kind, &a.target, &a.source).cmp(&(b.kind, &b.target, &b.source)));
    let (stats, js) = train_stats(&clips)?;
    let params = serde_json::json!({
        "bandai": bandai_dir.display().to_string(),
        "bandai_datasets": dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>(),
        "cmu": cmu_dir.map(|c| c.display().to_string()),
        "min_rows": opts.min_rows,
        "max_rows": opts.max_rows,
        "window_stride": opts.stride,
        "retime": opts.retime,
        "retime_speeds": captions::RETIME_SPEEDS,
        "split_rule": "80/10/10 % of takes per (dataset, content, style) by stable hash; strata under 5 takes by hash of the take name",
        "tool": concat!("motionlab ", env!("CARGO_PKG_VERSION")),
    });
    let source = if cmu_dir.is_some() { "bandai-namco+cmu" } else { "bandai-namco" };
    progress.stage("write", 0);
    let manifest =
        write_all(out, clips, &pairs, &stats, &js, empty_manifest(source, "train split", params, skipped, vocab()))?;
    Ok(PrepareReport { manifest, seconds: t0.elapsed().as_secs_f64() })
}

/// Builds a prepared dataset from a directory in the HumanML3D layout. Clips (and caption
/// sub-clips) keep HumanML3D's length rule `min_rows ≤ rows < 200`; EM pairs join `X` and `MX`.
pub fn prepare_humanml3d(
    dir: &Path,
    out: &Path,
    opts: &PrepareOptions,
    progress: &dyn Progress,
) -> Result<PrepareReport> {
    let t0 = Instant::now();
    progress.stage("read HumanML3D directory", 0);
    let h = read_hml3d_dir(dir)?;
    let mut skipped: Vec<Skipped> =
        h.missing.iter().map(|(n, r)| Skipped { id: n.clone(), reason: r.clone() }).collect();
    const HML3D_MAX: usize = 200;
    let mut clips = Vec::new();
    progress.stage("clips", h.clips.len() as u64);
    for c in &h.clips {
        let mirrored = c.name.starts_with('M');
        let take = if mirrored { c.name[1..].to_string() } else { c.name.clone() };
        let mk = |id: String, window: [usize; 2], captions: Vec<String>| ClipMeta {
            id,
            source: "humanml3d".into(),
            dataset: "humanml3d".into(),
            content: None,
            style: None,
            take: take.clone(),
            mirrored,
            role: Role::Clip,
            window: Some(window),
            speed: None,
            frames: 0,
            split: c.split,
            captions,
            labels: Labels::default(),
        };
        let n = c.features.len();
        let whole: Vec<String> = c.captions.iter().filter(|x| x.is_whole()).map(|x| x.text.clone()).collect();
        if (opts.min_rows..HML3D_MAX).contains(&n) {
            let joints = c.joints.clone().unwrap_or_else(|| recover_joints(&c.features));
            clips.push(ClipData { meta: mk(c.name.clone(), [0, n], whole), features: c.features.clone(), joints });
        } else {
            skipped.push(Skipped {
                id: c.name.clone(),
                reason: format!("{n} rows outside [{}, {HML3D_MAX})", opts.min_rows),
            });
        }
        // Sub-clips: one per distinct time range, in order of appearance.
        let mut ranges: Vec<((usize, usize), Vec<String>)> = Vec::new();
        for cap in &c.captions {
            if let Some(r) = cap.rows() {
                match ranges.iter_mut().find(|(x, _)| *x == r) {
                    Some((_, v)) => v.push(cap.text.clone()),
                    None => ranges.push((r, vec![cap.text.clone()])),
                }
            }
        }
        for (k, ((a, b), texts)) in ranges.into_iter().enumerate() {
            let id = format!("{}_sub{k}", c.name);
            let b = b.min(n);
            if a >= b || !(opts.min_rows..HML3D_MAX).contains(&(b - a)) {
                skipped.push(Skipped {
                    id,
                    reason: format!("sub-clip rows [{a}, {b}) of {n}: length outside [{}, {HML3D_MAX})", opts.min_rows),
                });
                continue;
            }
            let features = c.features[a..b].to_vec();
            let joints = recover_joints(&features);
            clips.push(ClipData { meta: mk(id, [a, b], texts), features, joints });
        }
        progress.inc(1);
    }
    if clips.is_empty() {
        return Err(DatasetError::invalid(dir, "no clip of usable length"));
    }
    let metas: Vec<ClipMeta> = clips.iter().map(|c| c.meta.clone()).collect();
    let pairs = build_pairs(&metas);
    let (mut stats, js) = train_stats(&clips)?;
    let stats_source = if opts.keep_stats {
        stats = h
            .stats
            .clone()
            .ok_or_else(|| DatasetError::invalid(dir, "--keep-stats needs Mean.npy and Std.npy in the directory"))?;
        "kept from input"
    } else {
        "train split"
    };
    let params = serde_json::json!({
        "humanml3d": dir.display().to_string(),
        "min_rows": opts.min_rows,
        "max_rows_exclusive": HML3D_MAX,
        "keep_stats": opts.keep_stats,
        "tool": concat!("motionlab ", env!("CARGO_PKG_VERSION")),
    });
    progress.stage("write", 0);
    let manifest = write_all(
        out,
        clips,
        &pairs,
        &stats,
        &js,
        empty_manifest("humanml3d", stats_source, params, skipped, Vocab::default()),
    )?;
    Ok(PrepareReport { manifest, seconds: t0.elapsed().as_secs_f64() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_cover_and_respect_bounds() {
        assert_eq!(window_ranges(150, 196, 98), vec![(0, 150)]);
        assert_eq!(window_ranges(196, 196, 98), vec![(0, 196)]);
        assert_eq!(window_ranges(199, 196, 98), vec![(0, 196)]);
        assert_eq!(window_ranges(238, 196, 98), vec![(0, 196), (42, 238)]);
        assert_eq!(window_ranges(458, 196, 98), vec![(0, 196), (98, 294), (196, 392), (262, 458)]);
        assert_eq!(window_ranges(392, 196, 98), vec![(0, 196), (98, 294), (196, 392)]);
        for n in 197..1000 {
            let w = window_ranges(n, 196, 98);
            assert_eq!(w[0].0, 0);
            assert!(w.last().unwrap().1 + 24 >= n && w.last().unwrap().1 <= n, "{n}: {w:?}");
            for &(a, b) in &w {
                assert_eq!(b - a, 196);
            }
            for p in w.windows(2) {
                assert!(p[1].0 >= p[0].0 + 24 && p[1].0 <= p[0].1, "{n}: {p:?}");
            }
        }
    }
}
