//! A small shard of a prepared set: the clips of a byte budget, for a machine the whole set is
//! not sent to (`motionlab prepare --shard-of DIR --max-mb 60 -o SHARD`, docs/GPU.md).
//!
//! The shard is a prepared set of its own (same format, same statistics copied verbatim; the CLI
//! adds the parent's text cache cut to the shard's strings, so no text encoder is needed), and
//! its manifest names the parent:
//! `params.shard_of` = {`manifest_hash`, `clips`, `rows`} of the set it was cut from. A run
//! trained on the parent may resume on the shard and back ([`shard_parent`]).
//!
//! Choice of clips, all stable (no randomness): first the clips of whole pairs, taking the pair
//! kinds in turn so that every editing and style task keeps examples, up to half the row budget;
//! then single clips of every split, evenly spaced through the set, up to the whole budget.
//! Pairs are kept when every clip they name is in the shard.

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use crate::dataset::{DatasetError, DatasetWriter, Manifest, PreparedSet, Result};
use crate::pairs::Pair;

/// Bytes one feature row costs in the two shards (263 features + 22 × 3 joints, f32).
const ROW_BYTES: u64 = (motion::features::FEATURE_DIM as u64 + 66) * 4;

/// What [`write_shard`] did.
#[derive(Clone, Debug)]
pub struct ShardReport {
    pub manifest: Manifest,
    pub clips: usize,
    pub rows: usize,
    pub pairs: usize,
    /// Bytes of the shard's dataset files.
    pub bytes: u64,
}

/// The manifest hash of the set a shard was cut from, if `manifest` is a shard's.
pub fn shard_parent(manifest: &Manifest) -> Option<String> {
    manifest.params.get("shard_of")?.get("manifest_hash")?.as_str().map(str::to_string)
}

/// Writes a shard of `src` into `out` holding at most `max_bytes` in its dataset files (the
/// text cache, written by the caller, is not counted).
pub fn write_shard(src: &PreparedSet, out: &Path, max_bytes: u64) -> Result<ShardReport> {
    let fixed = 64 * 1024;
    if max_bytes <= fixed + 1000 * ROW_BYTES {
        return Err(DatasetError::Input(format!(
            "a shard of {:.1} MB leaves no room for clips (1.5 MB at least)",
            max_bytes as f64 / 1e6
        )));
    }
    // meta.jsonl and pairs.jsonl grow with the clips: count them at a third of the row bytes.
    let row_budget = ((max_bytes - fixed) as f64 / (ROW_BYTES as f64 * 1.33)) as usize;

    let mut chosen: HashSet<usize> = HashSet::new();
    let mut rows = 0usize;
    let frames = |i: usize| src.metas()[i].frames;
    let ids_of = |p: &Pair| -> Option<Vec<usize>> {
        let mut v = vec![src.index_of(&p.target)?];
        for id in p.source.iter().chain(p.style.iter()) {
            v.push(src.index_of(id)?);
        }
        Some(v)
    };
    // 1. Whole pairs, the kinds in turn.
    let mut by_kind: BTreeMap<String, Vec<&Pair>> = BTreeMap::new();
    for p in src.pairs() {
        by_kind.entry(format!("{:?}", p.kind)).or_default().push(p);
    }
    let mut queues: Vec<std::collections::VecDeque<&Pair>> = by_kind
        .into_values()
        .map(|mut v| {
            // Spread through each kind's list (stable): every k-th first.
            let k = (v.len() / 64).max(1);
            v.sort_by_key(|p| {
                (
                    crate::splits::stable_hash(&p.target) % k as u64,
                    crate::splits::stable_hash(&format!("{:?}{}", p.kind, p.target)),
                )
            });
            v.into_iter().collect()
        })
        .collect();
    let half = row_budget / 2;
    'pairs: loop {
        let mut progressed = false;
        for q in queues.iter_mut() {
            let Some(p) = q.pop_front() else { continue };
            progressed = true;
            let Some(ids) = ids_of(p) else { continue };
            let new: Vec<usize> = ids.into_iter().filter(|i| !chosen.contains(i)).collect();
            let add: usize = new.iter().map(|&i| frames(i)).sum();
            if rows + add > half {
                break 'pairs;
            }
            rows += add;
            chosen.extend(new);
        }
        if !progressed {
            break;
        }
    }
    // 2. Single clips evenly through the set.
    let n = src.len();
    let remaining: Vec<usize> = (0..n).filter(|i| !chosen.contains(i)).collect();
    let mean_rows = (remaining.iter().map(|&i| frames(i)).sum::<usize>() / remaining.len().max(1)).max(1);
    let want = ((row_budget.saturating_sub(rows)) / mean_rows).max(1);
    let step = (remaining.len() as f64 / want as f64).max(1.0);
    let mut x = 0.0;
    while (x as usize) < remaining.len() {
        let i = remaining[x as usize];
        if rows + frames(i) > row_budget {
            break;
        }
        rows += frames(i);
        chosen.insert(i);
        x += step;
    }

    let mut order: Vec<usize> = chosen.into_iter().collect();
    order.sort_unstable();
    let mut w = DatasetWriter::new();
    for &i in &order {
        let c = src.clip(i);
        w.push(c.meta.clone(), c.features, c.joints)?;
    }
    let kept: HashSet<&str> = order.iter().map(|&i| src.metas()[i].id.as_str()).collect();
    let pairs: Vec<Pair> = src
        .pairs()
        .iter()
        .filter(|p| {
            kept.contains(p.target.as_str())
                && p.source.iter().chain(p.style.iter()).all(|id| kept.contains(id.as_str()))
        })
        .cloned()
        .collect();
    let mut manifest = src.manifest.clone();
    let parent = crate::dataset::manifest_hash(&src.dir)?;
    let mut params = manifest.params.clone();
    if !params.is_object() {
        params = serde_json::json!({ "parent_params": params });
    }
    params["shard_of"] = serde_json::json!({
        "manifest_hash": parent,
        "clips": src.len(),
        "rows": src.num_rows(),
        "max_bytes": max_bytes,
    });
    manifest.params = params;
    let manifest = w.write(out, &pairs, src.stats(), src.joint_stats(), manifest)?;
    let bytes = manifest.files.values().map(|f| f.bytes).sum::<u64>();
    Ok(ShardReport { clips: order.len(), rows, pairs: pairs.len(), bytes, manifest })
}
