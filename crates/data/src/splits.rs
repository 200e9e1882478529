//! Train/val/test splits by take (DESIGN.md "Evaluation → Our evaluator").
//!
//! A *take* is one recorded file (one BVH or AMC). Every clip cut from a take (its windows, its
//! mirror, the mirror's windows, its retimed copies) lands in the take's split, so no motion leaks
//! between splits.
//!
//! Rule, per stratum (dataset, content, style):
//! - `n ≥ 5` takes: the takes are ordered by [`stable_hash`] of their names; the first
//!   `round(n / 10)` go to test, the next `round(n / 10)` to val, the rest to train
//!   (80/10/10 %).
//! - `n < 5` (the single-take Bandai-Namco dataset-1 combinations, the two-take walks, the CMU
//!   trials): each take on its own, by its hash: `h % 10 == 0` → test, `h % 10 == 1` → val,
//!   otherwise train. A quota would round to zero there, so the hash keeps the expected 10/10 %.
//!
//! The result depends only on the names, never on the order in which takes are listed.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

/// One of the three splits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Split {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "train" => Ok(Split::Train),
            "val" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            other => Err(format!("unknown split '{other}' (expected train, val or test)")),
        }
    }
}

/// A 64-bit hash of a string that never changes between runs, platforms or versions:
/// FNV-1a over the UTF-8 bytes followed by the splitmix64 finaliser (so low bits mix well).
pub fn stable_hash(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.as_bytes() {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    splitmix(h)
}

/// The splitmix64 finaliser.
pub fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Deterministic choice of an index in `0..n` keyed by a string (`n > 0`).
pub fn pick(key: &str, n: usize) -> usize {
    debug_assert!(n > 0);
    (stable_hash(key) % n as u64) as usize
}

/// Deterministic uniform number in [0, 1) keyed by a string.
pub fn unit(key: &str) -> f64 {
    (stable_hash(key) >> 11) as f64 / (1u64 << 53) as f64
}

/// A take to be assigned: its stratum key (e.g. `"dataset-2|walk|active"`) and its unique name.
#[derive(Clone, Debug)]
pub struct TakeKey {
    pub stratum: String,
    pub name: String,
}

/// Strata with fewer takes than this are assigned take by take by hash.
pub const MIN_QUOTA_TAKES: usize = 5;

/// Assigns every take a split (same order as `takes`). Duplicate names get the same split.
pub fn assign_splits(takes: &[TakeKey]) -> Vec<Split> {
    let mut strata: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for t in takes {
        let names = strata.entry(t.stratum.as_str()).or_default();
        if !names.contains(&t.name.as_str()) {
            names.push(t.name.as_str());
        }
    }
    let mut by_name: BTreeMap<(&str, &str), Split> = BTreeMap::new();
    for (stratum, mut names) in strata {
        let n = names.len();
        if n < MIN_QUOTA_TAKES {
            for name in names {
                let s = match stable_hash(name) % 10 {
                    0 => Split::Test,
                    1 => Split::Val,
                    _ => Split::Train,
                };
                by_name.insert((stratum, name), s);
            }
        } else {
            names.sort_by(|a, b| stable_hash(a).cmp(&stable_hash(b)).then(a.cmp(b)));
            let tenth = (n as f64 / 10.0).round() as usize;
            for (i, name) in names.into_iter().enumerate() {
                let s = if i < tenth {
                    Split::Test
                } else if i < 2 * tenth {
                    Split::Val
                } else {
                    Split::Train
                };
                by_name.insert((stratum, name), s);
            }
        }
    }
    takes.iter().map(|t| by_name[&(t.stratum.as_str(), t.name.as_str())]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn takes(stratum: &str, n: usize) -> Vec<TakeKey> {
        (0..n).map(|i| TakeKey { stratum: stratum.into(), name: format!("{stratum}_{i:03}") }).collect()
    }

    #[test]
    fn quota_is_80_10_10_and_order_free() {
        let mut t = takes("dataset-2|walk|active", 30);
        let s = assign_splits(&t);
        let count = |s: &[Split], x: Split| s.iter().filter(|v| **v == x).count();
        assert_eq!((count(&s, Split::Train), count(&s, Split::Val), count(&s, Split::Test)), (24, 3, 3));
        let before: BTreeMap<String, Split> = t.iter().map(|k| k.name.clone()).zip(s).collect();
        t.reverse();
        let s2 = assign_splits(&t);
        for (k, v) in t.iter().zip(s2) {
            assert_eq!(before[&k.name], v, "{}", k.name);
        }
    }

    #[test]
    fn small_strata_by_hash() {
        // Over many single-take strata the hash gives roughly 10 % each to val and test.
        let t: Vec<TakeKey> =
            (0..2000).map(|i| TakeKey { stratum: format!("s{i}"), name: format!("take{i}") }).collect();
        let s = assign_splits(&t);
        let test = s.iter().filter(|v| **v == Split::Test).count();
        let val = s.iter().filter(|v| **v == Split::Val).count();
        assert!((150..250).contains(&test), "{test}");
        assert!((150..250).contains(&val), "{val}");
        assert_eq!(stable_hash("abc"), stable_hash("abc"));
        assert_ne!(stable_hash("abc"), stable_hash("abd"));
    }

    #[test]
    fn hash_is_pinned() {
        // The split of every published dataset depends on this value; it must never change.
        // Values from an independent implementation (Python) of FNV-1a + splitmix64.
        assert_eq!(stable_hash(""), 0xc381_7c01_6ba4_ff30);
        assert_eq!(stable_hash("dataset-1_bow_active_001"), 0xbe87_2f2a_9143_8eb0);
        assert_eq!("test".parse::<Split>().unwrap(), Split::Test);
        assert!("dev".parse::<Split>().is_err());
    }
}
