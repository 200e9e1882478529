//! Reading a directory in the standard HumanML3D layout (DESIGN.md "From our sources to 22
//! joints", last paragraph):
//!
//! ```text
//! DIR/new_joint_vecs/<name>.npy   f32 (T, 263) features
//! DIR/new_joints/<name>.npy       f32 (T, 22, 3) recovered joints (optional)
//! DIR/texts/<name>.txt            one caption per line: caption#tokens#from#to
//! DIR/train.txt val.txt test.txt  clip names, one per line (M-prefixed mirrors included)
//! DIR/Mean.npy Std.npy            f32 (263,) (optional; used with --keep-stats)
//! ```
//!
//! A caption with `from = to = 0` (or not-a-number tags) describes the whole clip; other tags
//! describe the sub-clip of rows `[⌊20·from⌋, ⌊20·to⌋)`, as HumanML3D's loader cuts them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use motion::features::{FeatureRow, Stats, FEATURE_DIM};
use motion::io::npy::read_npy_file;
use motion::{Pose, NUM_JOINTS};

use crate::dataset::{DatasetError, Result};
use crate::splits::Split;

/// One caption line of a `texts/*.txt` file.
#[derive(Clone, Debug, PartialEq)]
pub struct Caption {
    pub text: String,
    /// The POS-tagged tokens as written (`a/DET man/NOUN ...`).
    pub tokens: String,
    /// Start and end in seconds; both 0 for the whole clip.
    pub from: f32,
    pub to: f32,
}

impl Caption {
    /// Whether the caption describes the whole clip.
    pub fn is_whole(&self) -> bool {
        self.from == 0.0 && self.to == 0.0
    }
    /// The rows `[start, end)` it describes (20 fps), `None` for the whole clip.
    pub fn rows(&self) -> Option<(usize, usize)> {
        if self.is_whole() {
            None
        } else {
            Some(((self.from * 20.0).floor() as usize, (self.to * 20.0).floor() as usize))
        }
    }
}

/// Parses a `texts/<name>.txt` file. Empty lines are skipped; a line without the three `#`
/// separators is an error naming the line.
pub fn parse_texts(text: &str, path: &Path) -> Result<Vec<Caption>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let bad = |m: &str| DatasetError::Line { path: path.to_path_buf(), line: i + 1, message: m.to_string() };
        let mut tail = line.rsplitn(3, '#');
        let to = tail.next();
        let from = tail.next();
        let head = tail.next();
        let (Some(to), Some(from), Some(head)) = (to, from, head) else {
            return Err(bad("expected caption#tokens#from#to"));
        };
        let (caption, tokens) = head.split_once('#').ok_or_else(|| bad("expected caption#tokens#from#to"))?;
        let tag = |s: &str| -> Result<f32> {
            let v: f32 = s.trim().parse().map_err(|_| bad(&format!("time tag '{s}' is not a number")))?;
            if v.is_nan() {
                Ok(0.0)
            } else if v < 0.0 || !v.is_finite() {
                Err(bad(&format!("time tag '{s}' must be finite and non-negative")))
            } else {
                Ok(v)
            }
        };
        let (f, t) = (tag(from)?, tag(to)?);
        if !(f == 0.0 && t == 0.0) && t <= f {
            return Err(bad(&format!("time tags from {f} to {t}: the end must come after the start")));
        }
        out.push(Caption { text: caption.trim().to_string(), tokens: tokens.trim().to_string(), from: f, to: t });
    }
    Ok(out)
}

/// One clip of the directory.
#[derive(Clone, Debug)]
pub struct Hml3dClip {
    pub name: String,
    pub split: Split,
    pub features: Vec<FeatureRow>,
    /// From `new_joints/` when present (checked to have one pose per feature row).
    pub joints: Option<Vec<Pose>>,
    pub captions: Vec<Caption>,
}

/// The whole directory.
#[derive(Clone, Debug)]
pub struct Hml3dDir {
    pub root: PathBuf,
    pub clips: Vec<Hml3dClip>,
    /// `Mean.npy` / `Std.npy` when both are present.
    pub stats: Option<Stats>,
    /// Names listed in a split file whose clip could not be read, and why.
    pub missing: Vec<(String, String)>,
}

/// Reads the split lists and every listed clip. Unreadable clips are reported in `missing`;
/// a directory without `new_joint_vecs/` or without any split file is an error.
pub fn read_hml3d_dir(root: &Path) -> Result<Hml3dDir> {
    let vecs = root.join("new_joint_vecs");
    if !vecs.is_dir() {
        return Err(DatasetError::invalid(root, "not a HumanML3D directory: no new_joint_vecs/"));
    }
    let mut names: Vec<(String, Split)> = Vec::new();
    let mut seen: BTreeMap<String, Split> = BTreeMap::new();
    let mut any = false;
    for split in Split::ALL {
        let path = root.join(format!("{split}.txt"));
        if !path.exists() {
            continue;
        }
        any = true;
        let text = std::fs::read_to_string(&path).map_err(|e| DatasetError::io(&path, e))?;
        for (i, line) in text.lines().enumerate() {
            let name = line.trim();
            if name.is_empty() {
                continue;
            }
            if name.contains('/') || name.contains('\\') || name.starts_with('.') {
                return Err(DatasetError::Line {
                    path: path.clone(),
                    line: i + 1,
                    message: format!("'{name}' is not a clip name"),
                });
            }
            if let Some(prev) = seen.get(name) {
                return Err(DatasetError::Line {
                    path: path.clone(),
                    line: i + 1,
                    message: format!("'{name}' is already listed in {prev}.txt"),
                });
            }
            seen.insert(name.to_string(), split);
            names.push((name.to_string(), split));
        }
    }
    if !any {
        return Err(DatasetError::invalid(root, "no train.txt, val.txt or test.txt"));
    }
    let mut clips = Vec::new();
    let mut missing = Vec::new();
    for (name, split) in names {
        match read_clip(root, &name, split) {
            Ok(c) => clips.push(c),
            Err(e) => missing.push((name, e.to_string())),
        }
    }
    let (mp, sp) = (root.join("Mean.npy"), root.join("Std.npy"));
    let stats = if mp.exists() && sp.exists() {
        Some(Stats::from_npy_files(&mp, &sp).map_err(|e| DatasetError::Motion { path: mp.clone(), source: e })?)
    } else {
        None
    };
    Ok(Hml3dDir { root: root.to_path_buf(), clips, stats, missing })
}

fn read_clip(root: &Path, name: &str, split: Split) -> Result<Hml3dClip> {
    let fpath = root.join("new_joint_vecs").join(format!("{name}.npy"));
    let a = read_npy_file(&fpath).map_err(|e| DatasetError::Motion { path: fpath.clone(), source: e })?;
    if a.shape.len() != 2 || a.shape[1] != FEATURE_DIM {
        return Err(DatasetError::invalid(&fpath, format!("shape {:?}, expected (T, {FEATURE_DIM})", a.shape)));
    }
    if let Some(i) = a.data.iter().position(|x| !x.is_finite()) {
        return Err(DatasetError::invalid(&fpath, format!("value {i} is not finite")));
    }
    let features: Vec<FeatureRow> = a.data.chunks_exact(FEATURE_DIM).map(|r| std::array::from_fn(|i| r[i])).collect();
    let jpath = root.join("new_joints").join(format!("{name}.npy"));
    let joints = if jpath.exists() {
        let j = read_npy_file(&jpath).map_err(|e| DatasetError::Motion { path: jpath.clone(), source: e })?;
        if j.shape != [features.len(), NUM_JOINTS, 3] {
            return Err(DatasetError::invalid(
                &jpath,
                format!("shape {:?}, expected ({}, {NUM_JOINTS}, 3) to match new_joint_vecs", j.shape, features.len()),
            ));
        }
        Some(
            j.data
                .chunks_exact(NUM_JOINTS * 3)
                .map(|p| std::array::from_fn(|k| [p[3 * k], p[3 * k + 1], p[3 * k + 2]]))
                .collect(),
        )
    } else {
        None
    };
    let tpath = root.join("texts").join(format!("{name}.txt"));
    let captions = if tpath.exists() {
        let t = std::fs::read_to_string(&tpath).map_err(|e| DatasetError::io(&tpath, e))?;
        parse_texts(&t, &tpath)?
    } else {
        Vec::new()
    };
    Ok(Hml3dClip { name: name.to_string(), split, features, joints, captions })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn caption_lines() {
        let p = Path::new("texts/000001.txt");
        let c = parse_texts(
            "a man kicks with his left leg.#a/DET man/NOUN kick/VERB#0.0#0.0\n\nsomeone jumps#someone/PRON jump/VERB#1.5#3.25\nx#y#nan#nan\n",
            p,
        )
        .unwrap();
        assert_eq!(c.len(), 3);
        assert!(c[0].is_whole());
        assert_eq!(c[0].text, "a man kicks with his left leg.");
        assert_eq!(c[1].rows(), Some((30, 65)));
        assert!(c[2].is_whole());
        let e = parse_texts("ok#t#0#0\nno separators here\n", p).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        let e = parse_texts("a#b#2.0#1.0\n", p).unwrap_err().to_string();
        assert!(e.contains("end must come after"), "{e}");
        let e = parse_texts("a#b#x#1.0\n", p).unwrap_err().to_string();
        assert!(e.contains("not a number"), "{e}");
    }
}
