//! Fixtures: a tiny in-memory training set cut from the HumanML3D reference clip, and a text
//! table of deterministic pseudo-random vectors (stand-ins for MiniLM outputs; the batching and
//! training mechanics do not depend on what the vectors mean).

use std::path::PathBuf;

use motion::features::{recover_joints, FeatureRow, JointStats, Stats};
use motion::io::npy::read_npy_file;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use train::set::{Clip, Pair, PairKind, TrainSet, STYLE_DIM};
use train::texts::MemoryTextTable;

pub fn shared() -> PathBuf {
    testdata::shared()
}

fn rows(path: PathBuf) -> Vec<FeatureRow> {
    read_npy_file(&path).unwrap().to_rows::<263>().unwrap()
}

pub fn tiny_set() -> TrainSet {
    let dir = shared().join("data/humanml3d-reference/HumanML3D");
    let raw = rows(dir.join("new_joint_vecs/012314.npy"));
    let mean = read_npy_file(&dir.join("Mean.npy")).unwrap().data;
    let std = read_npy_file(&dir.join("Std.npy")).unwrap().data;
    let stats = Stats { mean, std };
    let joints = recover_joints(&raw);
    let joint_stats = JointStats::from_joints(&[&joints]).unwrap();
    let norm = |a: usize, b: usize| -> Vec<FeatureRow> {
        raw[a..b].iter().map(|r| std::array::from_fn(|i| (r[i] - stats.mean[i]) / stats.std[i])).collect()
    };
    let clip = |id: &str, a, b, captions: &[&str], style, content| Clip {
        id: id.into(),
        features: norm(a, b),
        captions: captions.iter().map(|s| s.to_string()).collect(),
        style: Some(style),
        content: Some(content),
    };
    let clips = vec![
        clip("c0", 0, 100, &["a person walks forward", "someone walks ahead"], 0, 0),
        clip("c1", 50, 170, &["a person waves with the right hand"], 0, 1),
        clip("c2", 20, 140, &[], 1, 0),
        clip("c3", 60, 160, &["a person raises both hands"], 1, 1),
    ];
    let pairs = vec![
        Pair {
            kind: PairKind::ES,
            source: 0,
            source_range: None,
            target: 2,
            style_ref: None,
            texts: vec!["do it in an elderly way".into()],
        },
        Pair {
            kind: PairKind::ER,
            source: 1,
            source_range: Some((10, 110)),
            target: 3,
            style_ref: None,
            texts: vec!["do it faster".into(), "walk faster".into()],
        },
        Pair { kind: PairKind::TS, source: 0, source_range: None, target: 2, style_ref: Some(3), texts: vec![] },
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let style_embeddings =
        Some((0..clips.len()).map(|_| (0..STYLE_DIM).map(|_| rng.random_range(-1.0f32..1.0)).collect()).collect());
    TrainSet {
        clips,
        pairs,
        stats,
        joint_stats,
        style_embeddings,
        manifest_hash: "fixture-0001".into(),
        shard_of: None,
    }
}

/// Deterministic vectors per string: 3 + (length mod 5) tokens, unit sentence vector.
pub fn text_table(strings: &[String]) -> MemoryTextTable {
    let mut t = MemoryTextTable::new();
    for s in strings {
        t.insert(s, fake_tokens(s).0, fake_tokens(s).1);
    }
    t
}

pub fn fake_tokens(s: &str) -> (Vec<f32>, [f32; 384]) {
    let seed = s.bytes().fold(1469598103934665603u64, |h, b| (h ^ b as u64).wrapping_mul(1099511628211));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let l = 3 + s.len() % 5;
    let tokens: Vec<f32> = (0..l * 384).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let mut sent = [0f32; 384];
    for v in sent.iter_mut() {
        *v = rng.random_range(-1.0f32..1.0);
    }
    let n = sent.iter().map(|v| v * v).sum::<f32>().sqrt();
    sent.iter_mut().for_each(|v| *v /= n);
    (tokens, sent)
}
