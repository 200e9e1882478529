//! `prepare --bandai` on a small subset of Bandai-Namco dataset-1 (copied into the upstream
//! layout in a temporary directory, with a broken BVH and a clip without BVH), and the full set
//! (ignored by default: it takes minutes).
//!
//! Needs the shared data folder (`testdata::shared`: `$MOTIONLAB_SHARED` or `../shared` beside the
//! workspace).

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use data::dataset::{OpenOptions, PreparedSet, Role};
use data::pairs::PairKind;
use data::prepare::{prepare_bandai, NoProgress, PrepareOptions};
use data::splits::Split;
use motion::features::{extract_features, recover_joints, ExtractMode, FEATURE_DIM};
use motion::mirror::mirror_poses;

fn shared() -> PathBuf {
    testdata::shared_path("data/bandai-namco/dataset-1/data");
    testdata::shared()
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("motionlab-test-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    fs::create_dir_all(&d).unwrap();
    d
}

const TAKES: &[&str] = &[
    "dataset-1_bow_masculinity_001",
    "dataset-1_bow_angry_001",
    "dataset-1_bow_childish_001",
    "dataset-1_bow_chimpira_001",
    "dataset-1_bow_normal_001",
    "dataset-1_bow_happy_001",
    "dataset-1_walk-left_active_001",
    "dataset-1_walk-left_normal_001",
    "dataset-1_walk-left_masculinity_001",
    "dataset-1_walk_normal_001",
    "dataset-1_walk_happy_002",
    "dataset-1_walk_normal_002", // 31 frames at 30 fps: too short
    "dataset-1_kick_normal_001", // 358 frames: two windows
];

/// The upstream layout with a handful of clips, one broken BVH and one JSON without BVH.
fn subset(root: &Path) -> PathBuf {
    let src = shared().join("data/bandai-namco/dataset-1");
    let d1 = root.join("dataset/Bandai-Namco-Research-Motiondataset-1");
    fs::create_dir_all(d1.join("data")).unwrap();
    fs::create_dir_all(d1.join("cfg")).unwrap();
    for f in ["content_label.txt", "style_label.txt"] {
        fs::copy(src.join("cfg").join(f), d1.join("cfg").join(f)).unwrap();
    }
    for t in TAKES {
        for ext in ["bvh", "json"] {
            fs::copy(src.join("data").join(format!("{t}.{ext}")), d1.join("data").join(format!("{t}.{ext}"))).unwrap();
        }
    }
    // Broken: the motion section cut in the middle of a line.
    let text = fs::read_to_string(src.join("data/dataset-1_bow_proud_001.bvh")).unwrap();
    fs::write(d1.join("data/dataset-1_bow_proud_001.bvh"), &text[..text.len() * 2 / 3]).unwrap();
    fs::copy(src.join("data/dataset-1_bow_proud_001.json"), d1.join("data/dataset-1_bow_proud_001.json")).unwrap();
    // Labels only, as upstream's missing clip.
    fs::copy(
        src.join("data/dataset-1_dance-long_normal_001.json"),
        d1.join("data/dataset-1_dance-long_normal_001.json"),
    )
    .unwrap();
    root.to_path_buf()
}

#[test]
fn bandai_subset() {
    let root = temp_dir("bandai-subset");
    let input = subset(&root.join("in"));
    let out = root.join("out");
    let report = prepare_bandai(&input, None, &out, &PrepareOptions::default(), &NoProgress).unwrap();
    let m = &report.manifest;

    // Reported and skipped: the missing BVH, the broken one, the too-short one.
    let reason = |id: &str| m.skipped.iter().find(|s| s.id == id).map(|s| s.reason.clone());
    assert!(reason("dataset-1_dance-long_normal_001").unwrap().contains("no BVH"), "{:?}", m.skipped);
    assert!(reason("dataset-1_bow_proud_001").unwrap().starts_with("import"), "{:?}", m.skipped);
    assert!(reason("dataset-1_walk_normal_002").unwrap().contains("too short"), "{:?}", m.skipped);
    assert_eq!(m.skipped.len(), 3, "{:?}", m.skipped);

    let set = PreparedSet::open_with(&out, OpenOptions { verify_hashes: true }).unwrap();
    assert_eq!(set.manifest.vocab.contents.len(), 25);
    assert_eq!(set.manifest.vocab.styles.len(), 16);
    let takes: BTreeSet<&str> = set.metas().iter().map(|c| c.take.as_str()).collect();
    assert_eq!(takes.len(), TAKES.len() - 1);

    // Every take: original + mirror in the same split; long takes windowed to <= 196 rows.
    let mut split_of_take: BTreeMap<&str, Split> = BTreeMap::new();
    for c in set.clips() {
        assert!((40..=196).contains(&c.meta.frames), "{} has {} rows", c.meta.id, c.meta.frames);
        let s = *split_of_take.entry(c.meta.take.as_str()).or_insert(c.meta.split);
        assert_eq!(s, c.meta.split, "{} is not in its take's split", c.meta.id);
        assert_eq!(c.features.len(), c.joints.len());
        if c.meta.role == Role::Clip && !c.meta.mirrored {
            let twin = set.clip_by_id(&format!("M{}", c.meta.id)).expect("mirror present");
            assert_eq!(twin.meta.frames, c.meta.frames);
            assert_eq!(twin.meta.split, c.meta.split);
        }
    }
    let kick: Vec<&str> = set
        .metas()
        .iter()
        .filter(|c| c.take == "dataset-1_kick_normal_001" && c.role == Role::Clip)
        .map(|c| c.id.as_str())
        .collect();
    assert_eq!(
        kick,
        [
            "dataset-1_kick_normal_001_w00",
            "dataset-1_kick_normal_001_w01",
            "Mdataset-1_kick_normal_001_w00",
            "Mdataset-1_kick_normal_001_w01"
        ]
    );

    // Stored features are exactly what the motion crate extracts from the BVH (and its mirror).
    let bvh = fs::read_to_string(
        input.join("dataset/Bandai-Namco-Research-Motiondataset-1/data/dataset-1_bow_angry_001.bvh"),
    )
    .unwrap();
    let poses = motion::io::bvh::import_bvh(&bvh).unwrap().poses;
    let rows = extract_features(&poses, ExtractMode::Hml3d).unwrap();
    let c = set.clip_by_id("dataset-1_bow_angry_001").unwrap();
    assert_eq!(c.features, rows.as_slice());
    assert_eq!(c.joints, recover_joints(&rows).as_slice());
    let mrows = extract_features(&mirror_poses(&poses), ExtractMode::Hml3d).unwrap();
    assert_eq!(set.clip_by_id("Mdataset-1_bow_angry_001").unwrap().features, mrows.as_slice());
    let kick_bvh = fs::read_to_string(
        input.join("dataset/Bandai-Namco-Research-Motiondataset-1/data/dataset-1_kick_normal_001.bvh"),
    )
    .unwrap();
    let krows = extract_features(&motion::io::bvh::import_bvh(&kick_bvh).unwrap().poses, ExtractMode::Hml3d).unwrap();
    let w1 = set.clip_by_id("dataset-1_kick_normal_001_w01").unwrap();
    let [a, b] = w1.meta.window.unwrap();
    assert_eq!((b, b - a), (krows.len(), 196));
    assert_eq!(w1.features, &krows[a..b]);

    // Labels, captions, the mirror's swapped content.
    let wl = set.clip_by_id("dataset-1_walk-left_active_001").unwrap().meta;
    assert_eq!(wl.content.as_deref(), Some("walk-left"));
    assert_eq!(wl.style.as_deref(), Some("active"));
    assert_eq!(wl.labels.source_content.as_deref(), Some("dataset-1_walk-left"));
    assert!(wl.captions.len() >= 3 && wl.captions[0].contains("walks to the left"), "{:?}", wl.captions);
    let mwl = set.clip_by_id("Mdataset-1_walk-left_active_001").unwrap().meta;
    assert_eq!(mwl.content.as_deref(), Some("walk-right"));
    assert!(mwl.captions[0].contains("walks to the right"), "{:?}", mwl.captions);
    let masc = set.clip_by_id("dataset-1_bow_masculinity_001").unwrap().meta;
    assert_eq!(masc.style.as_deref(), Some("masculine"));

    // Split lists hold exactly the single clips; retimed clips are only ER targets.
    let mut listed = 0;
    for s in Split::ALL {
        for &i in set.split(s) {
            assert_eq!(set.clip(i).meta.role, Role::Clip);
            listed += 1;
        }
    }
    assert_eq!(listed, set.metas().iter().filter(|c| c.role == Role::Clip).count());
    let er: Vec<_> = set.pairs().iter().filter(|p| p.kind == PairKind::ER).collect();
    assert_eq!(er.len(), set.manifest.counts.retimed_clips);
    assert!(!er.is_empty());
    for p in &er {
        let t = set.clip_by_id(&p.target).unwrap();
        let [a, b] = p.source_range.unwrap();
        let r = p.speed.unwrap();
        assert_eq!(t.meta.role, Role::Retimed);
        let expect = ((b - a) as f32 / r).floor() as i64;
        assert!((t.meta.frames as i64 - expect).abs() <= 1, "{p:?}: {} rows", t.meta.frames);
        assert!(!p.texts.is_empty());
    }
    // The other pair kinds appear, and never cross splits.
    for k in [PairKind::EM, PairKind::ES, PairKind::GS] {
        assert!(set.pairs().iter().any(|p| p.kind == k), "no {k} pair");
    }
    for p in set.pairs() {
        for id in p.source.iter().chain(Some(&p.target)).chain(p.style.iter()) {
            assert_eq!(set.clip_by_id(id).unwrap().meta.split, p.split, "{p:?}");
        }
    }

    // Statistics: shapes and the train-split rule.
    let st = set.stats();
    assert_eq!((st.mean.len(), st.std.len()), (FEATURE_DIM, FEATURE_DIM));
    assert!(st.std.iter().all(|s| *s > 0.0));
    assert!(set.joint_stats().std[0].iter().all(|s| *s > 0.0));

    // Deterministic: a second run writes identical clips, pairs and shards.
    let out2 = root.join("out2");
    let m2 = prepare_bandai(&input, None, &out2, &PrepareOptions { threads: 1, ..Default::default() }, &NoProgress)
        .unwrap()
        .manifest;
    for f in
        ["features.safetensors", "joints.safetensors", "meta.jsonl", "pairs.jsonl", "Mean.npy", "train.txt", "test.txt"]
    {
        assert_eq!(m.files[f], m2.files[f], "{f} differs between runs");
    }
    fs::remove_dir_all(&root).unwrap();
}

#[test]
fn bandai_bad_input_is_a_typed_error() {
    let root = temp_dir("bandai-bad");
    let e = prepare_bandai(&root, None, &root.join("out"), &PrepareOptions::default(), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a Bandai-Namco folder"), "{e}");
    let d = root.join("only");
    fs::create_dir_all(d.join("cfg")).unwrap();
    fs::create_dir_all(d.join("data")).unwrap();
    let e =
        prepare_bandai(&d, None, &root.join("out"), &PrepareOptions::default(), &NoProgress).unwrap_err().to_string();
    assert!(e.contains("content_label.txt"), "{e}");
    fs::remove_dir_all(&root).unwrap();
}

/// The whole Bandai-Namco set (+ CMU): unpacks the shared folder into target/ and prepares it.
/// Ignored by default: it takes several minutes.
#[test]
#[ignore]
fn bandai_full_set() {
    let s = shared();
    let out = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../target/test-prepared-full"));
    let r = prepare_bandai(
        &s.join("data/bandai-namco"),
        Some(&s.join("data/cmu-asfamc")),
        &out,
        &PrepareOptions::default(),
        &NoProgress,
    )
    .unwrap();
    let m = &r.manifest;
    // Only the missing clip and too-short takes may be skipped.
    for sk in &m.skipped {
        assert!(sk.reason.contains("no BVH") || sk.reason.contains("too short"), "{sk:?}");
    }
    let t = std::time::Instant::now();
    let set = PreparedSet::open(&out).unwrap();
    eprintln!(
        "prepare {:.1} s; PreparedSet::open {:.2} s ({} clips, {} rows)",
        r.seconds,
        t.elapsed().as_secs_f64(),
        set.len(),
        set.num_rows()
    );
    let t = std::time::Instant::now();
    PreparedSet::open_with(&out, OpenOptions { verify_hashes: true }).unwrap();
    eprintln!("PreparedSet::open_with(verify_hashes) {:.2} s", t.elapsed().as_secs_f64());
    let takes: BTreeSet<&str> = set.metas().iter().map(|c| c.take.as_str()).collect();
    assert_eq!(takes.len() + m.skipped.len(), 3077 + 15);
    let train = m.counts.takes_by_split["train"] as f64 / takes.len() as f64;
    assert!((0.75..0.85).contains(&train), "train fraction {train}");
}
