//! Pair builders (DESIGN.md "Tasks → Pair kinds"): which clip is the source, which the target,
//! which the style clip, and the edit texts, for the pair kinds ES, EM, ER, EC, TS, GS.
//! (S, the single clip, needs no pair: every clip of role "clip" is one.)
//!
//! Pairs never cross splits: source, target and style clip always share the split. All random
//! choices are [`crate::splits::pick`] / [`crate::splits::unit`] of a key built from the clip ids,
//! so the pairs are the same on every run and do not depend on the order clips were listed in.

use std::collections::{BTreeMap, HashMap};
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::captions::{
    content_edit_texts, mirror_edit_texts, retime_edit_texts, style_edit_texts, RETIME_SPEEDS, STYLES,
};
use crate::dataset::{ClipMeta, Role};
use crate::splits::{pick, unit, Split};

/// The kinds of pairs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum PairKind {
    /// Style swap (text edit): same content and dataset, another style.
    ES,
    /// Mirror: clip → its mirror, frame-aligned.
    EM,
    /// Retime: target = source played at another speed (a stored "retimed" clip).
    ER,
    /// Content swap, same style and dataset (walk ↔ run, walk ↔ turn, one hand ↔ both hands).
    EC,
    /// Style-transfer triplet: content clip (source), style clip (style), target.
    TS,
    /// Style-based generation: target and a style clip of the same style label.
    GS,
}

impl PairKind {
    pub const ALL: [PairKind; 6] = [PairKind::ES, PairKind::EM, PairKind::ER, PairKind::EC, PairKind::TS, PairKind::GS];
}

impl fmt::Display for PairKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self:?}")
    }
}

/// One line of `pairs.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pair {
    pub kind: PairKind,
    pub split: Split,
    /// Source clip id (ES, EM, ER, EC; the content clip of TS); `None` for GS.
    pub source: Option<String>,
    /// Rows `[start, end)` of the source the target corresponds to (ER: the retimed crop);
    /// `None` means the whole source.
    pub source_range: Option<[usize; 2]>,
    pub target: String,
    /// Style clip id (TS, GS).
    pub style: Option<String>,
    /// Speed of an ER pair (target = source played `speed` times as fast).
    pub speed: Option<f32>,
    /// Edit texts, paraphrases (ES, EM, ER, EC); empty for TS and GS.
    pub texts: Vec<String>,
}

/// Longest clip (rows) a prepared set stores and an ER target may have.
pub const MAX_ROWS: usize = 196;
/// Shortest clip (rows) a prepared set stores by default.
pub const MIN_ROWS: usize = 40;

/// The retime an ER pair of a take uses: `(speed, source rows)` such that the retimed target has
/// between `min_rows` and [`MAX_ROWS`] rows (≈ source rows / speed). The speed is chosen by hash
/// of the take id among the speeds that fit; `None` when none fits.
pub fn plan_retime(id: &str, rows: usize, min_rows: usize) -> Option<(f32, usize)> {
    let fits: Vec<(f32, usize)> = RETIME_SPEEDS
        .iter()
        .filter_map(|&r| {
            let src = rows.min((MAX_ROWS as f32 * r).floor() as usize);
            let target = (src as f32 / r).floor() as usize;
            (target >= min_rows && src >= 2).then_some((r, src))
        })
        .collect();
    if fits.is_empty() {
        return None;
    }
    Some(fits[pick(&format!("ER|{id}"), fits.len())])
}

/// The ER pair of a source clip and its retimed copy.
pub fn retime_pair(source: &ClipMeta, target: &ClipMeta, speed: f32, source_rows: usize) -> Pair {
    Pair {
        kind: PairKind::ER,
        split: source.split,
        source: Some(source.id.clone()),
        source_range: Some([0, source_rows]),
        target: target.id.clone(),
        style: None,
        speed: Some(speed),
        texts: retime_edit_texts(speed),
    }
}

type PoolKey<'a> = (Split, &'a str, &'a str, &'a str);

/// Builds the ES, EM, EC, TS and GS pairs among `clips` (ER pairs come from
/// [`retime_pair`], since they need motion data). Only clips of role "clip" take part.
pub fn build_pairs(clips: &[ClipMeta]) -> Vec<Pair> {
    let usable: Vec<usize> = (0..clips.len()).filter(|&i| clips[i].role == Role::Clip).collect();
    let index: HashMap<&str, usize> = usable.iter().map(|&i| (clips[i].id.as_str(), i)).collect();
    // (split, dataset, content, style) -> clips, and (split, style) -> clips.
    let mut pool: BTreeMap<PoolKey<'_>, Vec<usize>> = BTreeMap::new();
    let mut by_style: BTreeMap<(Split, &str), Vec<usize>> = BTreeMap::new();
    for &i in &usable {
        let m = &clips[i];
        if let (Some(c), Some(s)) = (m.content.as_deref(), m.style.as_deref()) {
            pool.entry((m.split, m.dataset.as_str(), c, s)).or_default().push(i);
            by_style.entry((m.split, s)).or_default().push(i);
        }
    }
    for v in pool.values_mut().chain(by_style.values_mut()) {
        v.sort_by(|a, b| clips[*a].id.cmp(&clips[*b].id));
    }
    // styles present per (split, dataset, content)
    let mut styles_of: BTreeMap<(Split, &str, &str), Vec<&str>> = BTreeMap::new();
    for (split, ds, c, s) in pool.keys() {
        styles_of.entry((*split, *ds, *c)).or_default().push(*s);
    }
    let style_id = |name: &str| STYLES.iter().position(|s| s.name == name);

    let mut out = Vec::new();
    let pair = |kind, src: Option<&ClipMeta>, tgt: &ClipMeta, style: Option<&ClipMeta>, texts: Vec<String>| Pair {
        kind,
        split: tgt.split,
        source: src.map(|m| m.id.clone()),
        source_range: None,
        target: tgt.id.clone(),
        style: style.map(|m| m.id.clone()),
        speed: None,
        texts,
    };

    for &i in &usable {
        let a = &clips[i];
        // EM: both directions, frame-aligned.
        let twin = if a.mirrored { a.id.strip_prefix('M').map(str::to_string) } else { Some(format!("M{}", a.id)) };
        if let Some(&j) = twin.as_deref().and_then(|t| index.get(t)).filter(|&&j| clips[j].split == a.split) {
            let cid = a.labels.content_id;
            out.push(pair(PairKind::EM, Some(a), &clips[j], None, mirror_edit_texts(cid)));
        }
        let (Some(c), Some(s)) = (a.content.as_deref(), a.style.as_deref()) else { continue };
        let ds = a.dataset.as_str();
        // ES: every other style of the same content in the same dataset and split.
        for &s2 in styles_of.get(&(a.split, ds, c)).map(|v| v.as_slice()).unwrap_or(&[]) {
            if s2 == s {
                continue;
            }
            let cands = &pool[&(a.split, ds, c, s2)];
            let t = &clips[cands[pick(&format!("ES|{}|{s2}", a.id), cands.len())]];
            if let (Some(f), Some(g)) = (style_id(s), style_id(s2)) {
                out.push(pair(PairKind::ES, Some(a), t, None, style_edit_texts(f, g)));
            }
        }
        // EC: the content swaps, same style and dataset.
        for (from, to, _) in crate::captions::CONTENT_EDITS {
            if *from != c {
                continue;
            }
            if let Some(cands) = pool.get(&(a.split, ds, *to, s)) {
                let t = &clips[cands[pick(&format!("EC|{}|{to}", a.id), cands.len())]];
                out.push(pair(PairKind::EC, Some(a), t, None, content_edit_texts(from, to).unwrap_or_default()));
            }
        }
        // TS: content clip a, style clip of s_b, target (c, s_b).
        for &sb in styles_of.get(&(a.split, ds, c)).map(|v| v.as_slice()).unwrap_or(&[]) {
            if sb == s {
                continue;
            }
            let cands = &pool[&(a.split, ds, c, sb)];
            let ti = cands[pick(&format!("TS|{}|{sb}", a.id), cands.len())];
            let styled = &by_style[&(a.split, sb)];
            let other_content = unit(&format!("TS-content|{}|{sb}", a.id)) < 0.5;
            let mut style_cands: Vec<usize> = styled
                .iter()
                .copied()
                .filter(|&k| k != ti && (clips[k].content.as_deref() != Some(c)) == other_content)
                .collect();
            if style_cands.is_empty() {
                style_cands = styled.iter().copied().filter(|&k| k != ti).collect();
            }
            if style_cands.is_empty() {
                continue;
            }
            let b = &clips[style_cands[pick(&format!("TS-style|{}|{sb}", a.id), style_cands.len())]];
            out.push(pair(PairKind::TS, Some(a), &clips[ti], Some(b), Vec::new()));
        }
        // GS: a style clip of the same style, preferring another content.
        let styled = &by_style[&(a.split, s)];
        let mut cands: Vec<usize> =
            styled.iter().copied().filter(|&k| k != i && clips[k].content.as_deref() != Some(c)).collect();
        if cands.is_empty() {
            cands = styled.iter().copied().filter(|&k| k != i && clips[k].take != a.take).collect();
        }
        if !cands.is_empty() {
            let b = &clips[cands[pick(&format!("GS|{}", a.id), cands.len())]];
            out.push(pair(PairKind::GS, None, a, Some(b), Vec::new()));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Labels;

    fn clip(id: &str, dataset: &str, content: &str, style: &str, split: Split, mirrored: bool) -> ClipMeta {
        ClipMeta {
            id: id.into(),
            source: "bandai-namco".into(),
            dataset: dataset.into(),
            content: Some(content.into()),
            style: Some(style.into()),
            take: id.trim_start_matches('M').into(),
            mirrored,
            role: Role::Clip,
            window: None,
            speed: None,
            frames: 60,
            split,
            captions: vec![],
            labels: Labels {
                content_id: crate::captions::content_index(content),
                style_id: crate::captions::style_index(style),
                ..Default::default()
            },
        }
    }

    fn set() -> Vec<ClipMeta> {
        let mut v = Vec::new();
        for (k, style) in ["normal", "active", "elderly"].iter().enumerate() {
            for take in 0..3 {
                for content in ["walk", "run", "wave-left-hand", "wave-both-hands"] {
                    let id = format!("dataset-2_{content}_{style}_{take:03}");
                    let split = if take == 2 && k == 0 { Split::Test } else { Split::Train };
                    v.push(clip(&id, "dataset-2", content, style, split, false));
                    let mc = if content == "wave-left-hand" { "wave-right-hand" } else { content };
                    v.push(clip(&format!("M{id}"), "dataset-2", mc, style, split, true));
                }
            }
        }
        v
    }

    #[test]
    fn pairs_stay_in_split_and_follow_their_rules() {
        let clips = set();
        let pairs = build_pairs(&clips);
        let by_id: HashMap<&str, &ClipMeta> = clips.iter().map(|c| (c.id.as_str(), c)).collect();
        let mut kinds = BTreeMap::new();
        for p in &pairs {
            *kinds.entry(p.kind).or_insert(0) += 1;
            let t = by_id[p.target.as_str()];
            assert_eq!(t.split, p.split);
            if let Some(s) = &p.source {
                let s = by_id[s.as_str()];
                assert_eq!(s.split, p.split, "{p:?}");
                match p.kind {
                    PairKind::ES => {
                        assert_eq!(s.content, t.content);
                        assert_ne!(s.style, t.style);
                        assert!(!p.texts.is_empty());
                    }
                    PairKind::EM => {
                        assert_ne!(s.mirrored, t.mirrored);
                        assert_eq!(s.take, t.take);
                    }
                    PairKind::EC => {
                        assert_eq!(s.style, t.style);
                        assert!(
                            content_edit_texts(s.content.as_deref().unwrap(), t.content.as_deref().unwrap()).is_some()
                        );
                    }
                    PairKind::TS => {
                        let b = by_id[p.style.as_deref().unwrap()];
                        assert_eq!(b.style, t.style);
                        assert_ne!(s.style, t.style);
                        assert_eq!(s.content, t.content);
                    }
                    _ => {}
                }
            } else {
                assert_eq!(p.kind, PairKind::GS);
                let b = by_id[p.style.as_deref().unwrap()];
                assert_eq!(b.style, t.style);
                assert_ne!(b.id, t.id);
            }
        }
        for k in [PairKind::ES, PairKind::EM, PairKind::EC, PairKind::TS, PairKind::GS] {
            assert!(kinds.get(&k).copied().unwrap_or(0) > 0, "no {k} pairs: {kinds:?}");
        }
        // Every clip (original or mirror) is the source of exactly one EM pair.
        assert_eq!(kinds[&PairKind::EM], clips.len());
        // Determinism and order independence.
        let mut rev = clips.clone();
        rev.reverse();
        let mut a: Vec<String> = pairs.iter().map(|p| format!("{p:?}")).collect();
        let mut b: Vec<String> = build_pairs(&rev).iter().map(|p| format!("{p:?}")).collect();
        a.sort();
        b.sort();
        assert_eq!(a, b);
    }

    #[test]
    fn retime_plan_fits_lengths() {
        for rows in [20usize, 40, 60, 100, 196] {
            match plan_retime("x", rows, MIN_ROWS) {
                Some((r, src)) => {
                    assert!(src <= rows);
                    let t = (src as f32 / r).floor() as usize;
                    assert!((MIN_ROWS..=MAX_ROWS).contains(&t), "rows {rows} r {r} src {src} t {t}");
                }
                None => assert!(rows < 30, "{rows}"),
            }
        }
        // 196 rows at speed 0.5 must be cropped to 98 source rows.
        for id in 0..50 {
            if let Some((r, src)) = plan_retime(&format!("take{id}"), 196, MIN_ROWS) {
                if r == 0.5 {
                    assert_eq!(src, 98);
                }
            }
        }
    }
}
