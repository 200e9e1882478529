//! `prepare --humanml3d` on a small HumanML3D-layout folder written by the test itself, and the
//! reader's validation of a prepared directory.

use std::fs;
use std::path::{Path, PathBuf};

use data::dataset::{OpenOptions, PreparedSet, Role};
use data::pairs::PairKind;
use data::prepare::{prepare_humanml3d, NoProgress, PrepareOptions};
use data::splits::Split;
use motion::features::{extract_features, recover_joints, ExtractMode, FeatureRow, Stats, FEATURE_DIM};
use motion::io::npy::write_npy_file;
use motion::mirror::mirror_poses;
use motion::skeleton::{forward_kinematics, target_offsets};
use motion::{Pose, Quat, NUM_JOINTS};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("motionlab-test-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    fs::create_dir_all(&d).unwrap();
    d
}

/// A walking-like motion: the reference skeleton travelling along +Z with swinging legs.
fn walk(frames: usize, speed: f32, phase: f32) -> Vec<Pose> {
    let offsets = target_offsets();
    (0..frames)
        .map(|t| {
            let s = (t as f32 * 0.3 + phase).sin();
            let mut local = [Quat::IDENTITY; NUM_JOINTS];
            local[1] = Quat::from_axis_angle([1.0, 0.0, 0.0], 0.4 * s);
            local[2] = Quat::from_axis_angle([1.0, 0.0, 0.0], -0.4 * s);
            local[4] = Quat::from_axis_angle([1.0, 0.0, 0.0], 0.3 * (1.0 + s));
            local[16] = Quat::from_axis_angle([1.0, 0.0, 0.0], -0.3 * s);
            local[0] = Quat::from_axis_angle([0.0, 1.0, 0.0], 0.01 * t as f32);
            forward_kinematics(&local, [0.05 * s, 0.93, speed * t as f32 / 20.0], &offsets)
        })
        .collect()
}

fn flat_rows(rows: &[FeatureRow]) -> Vec<f32> {
    rows.iter().flat_map(|r| r.iter().copied()).collect()
}

fn flat_poses(p: &[Pose]) -> Vec<f32> {
    p.iter().flat_map(|q| q.iter().flatten().copied()).collect()
}

struct Written {
    rows: Vec<(String, Vec<FeatureRow>)>,
}

fn write_clip(dir: &Path, name: &str, poses: &[Pose], texts: &str, joints: bool, w: &mut Written) {
    let rows = extract_features(poses, ExtractMode::Hml3d).unwrap();
    write_npy_file(
        &dir.join("new_joint_vecs").join(format!("{name}.npy")),
        &[rows.len(), FEATURE_DIM],
        &flat_rows(&rows),
    )
    .unwrap();
    if joints {
        let j = recover_joints(&rows);
        write_npy_file(&dir.join("new_joints").join(format!("{name}.npy")), &[j.len(), NUM_JOINTS, 3], &flat_poses(&j))
            .unwrap();
    }
    fs::write(dir.join("texts").join(format!("{name}.txt")), texts).unwrap();
    w.rows.push((name.to_string(), rows));
}

fn build_folder(dir: &Path) -> Written {
    for sub in ["new_joint_vecs", "new_joints", "texts"] {
        fs::create_dir_all(dir.join(sub)).unwrap();
    }
    let mut w = Written { rows: Vec::new() };
    let a = walk(81, 1.2, 0.0);
    write_clip(dir, "000001", &a, "a person walks forward and turns left.#a/DET person/NOUN#0.0#0.0\nsomeone walks.#someone/PRON walk/VERB#0.0#0.0\n", true, &mut w);
    write_clip(
        dir,
        "M000001",
        &mirror_poses(&a),
        "a person walks forward and turns right.#a/DET person/NOUN#0.0#0.0\n",
        false,
        &mut w,
    );
    write_clip(dir, "000002", &walk(31, 1.0, 0.5), "too short.#too/ADV short/ADJ#0.0#0.0\n", false, &mut w);
    write_clip(
        dir,
        "000003",
        &walk(121, 0.8, 1.0),
        "a person walks slowly.#a/DET#0.0#0.0\nthe person strides.#the/DET#1.0#4.0\na man steps ahead.#a/DET#1.0#4.0\n",
        false,
        &mut w,
    );
    write_clip(dir, "000004", &walk(61, 1.5, 2.0), "a person hurries.#a/DET#0.0#0.0\n", false, &mut w);
    write_clip(dir, "000005", &walk(71, 0.5, 3.0), "a person strolls.#a/DET#0.0#0.0\n", false, &mut w);
    // A file with the wrong shape (T x 22 x 3 where T x 263 belongs) and a listed name without files.
    write_npy_file(&dir.join("new_joint_vecs/000006.npy"), &[10, NUM_JOINTS, 3], &vec![0.0; 10 * 66]).unwrap();
    fs::write(dir.join("train.txt"), "000001\nM000001\n000002\n000003\n000006\n").unwrap();
    fs::write(dir.join("val.txt"), "000004\n").unwrap();
    fs::write(dir.join("test.txt"), "000005\n000099\n").unwrap();
    let mean: Vec<f32> = (0..FEATURE_DIM).map(|i| i as f32 * 0.01).collect();
    let std: Vec<f32> = (0..FEATURE_DIM).map(|i| 0.5 + i as f32 * 0.001).collect();
    write_npy_file(&dir.join("Mean.npy"), &[FEATURE_DIM], &mean).unwrap();
    write_npy_file(&dir.join("Std.npy"), &[FEATURE_DIM], &std).unwrap();
    w
}

#[test]
fn humanml3d_folder_round_trip() {
    let root = temp_dir("hml3d");
    let input = root.join("HumanML3D");
    let written = build_folder(&input);
    let out = root.join("prepared");
    let report = prepare_humanml3d(&input, &out, &PrepareOptions::default(), &NoProgress).unwrap();
    let m = &report.manifest;

    let skipped: Vec<&str> = m.skipped.iter().map(|s| s.id.as_str()).collect();
    assert!(skipped.contains(&"000002"), "{:?}", m.skipped);
    assert!(skipped.contains(&"000006"), "{:?}", m.skipped);
    assert!(skipped.contains(&"000099"), "{:?}", m.skipped);
    assert!(m.skipped.iter().any(|s| s.id == "000006" && s.reason.contains("expected (T, 263)")), "{:?}", m.skipped);

    let set = PreparedSet::open_with(&out, OpenOptions { verify_hashes: true }).unwrap();
    let ids: Vec<&str> = set.metas().iter().map(|c| c.id.as_str()).collect();
    assert_eq!(ids, ["000001", "M000001", "000003", "000003_sub0", "000004", "000005"]);
    let names = |s: Split| set.split(s).iter().map(|&i| set.clip(i).meta.id.clone()).collect::<Vec<_>>();
    assert_eq!(names(Split::Train), ["000001", "M000001", "000003", "000003_sub0"]);
    assert_eq!(names(Split::Val), ["000004"]);
    assert_eq!(names(Split::Test), ["000005"]);

    // Features are stored bit for bit; sub-clips are rows [20, 80) of their clip.
    for (name, rows) in &written.rows {
        if let Some(c) = set.clip_by_id(name) {
            assert_eq!(c.features, rows.as_slice(), "{name}");
            assert_eq!(c.meta.frames, rows.len());
        }
    }
    let full = &written.rows.iter().find(|(n, _)| n == "000003").unwrap().1;
    let sub = set.clip_by_id("000003_sub0").unwrap();
    assert_eq!(sub.features, &full[20..80]);
    assert_eq!(sub.meta.window, Some([20, 80]));
    assert_eq!(sub.meta.captions, ["the person strides.", "a man steps ahead."]);
    assert_eq!(set.clip_by_id("000003").unwrap().meta.captions, ["a person walks slowly."]);
    // Joints: new_joints when given, otherwise recovered from the features.
    let c1 = set.clip_by_id("000001").unwrap();
    assert_eq!(c1.joints, recover_joints(c1.features).as_slice());
    assert_eq!(sub.joints, recover_joints(&full[20..80]).as_slice());
    assert!(set.clip_by_id("M000001").unwrap().meta.mirrored);
    assert_eq!(set.clip_by_id("M000001").unwrap().meta.take, "000001");

    // EM pairs join 000001 and M000001 in both directions, nothing else.
    let em: Vec<_> = set.pairs_of(PairKind::EM, Split::Train).collect();
    assert_eq!(em.len(), 2, "{em:?}");
    assert!(em.iter().any(|p| p.source.as_deref() == Some("000001") && p.target == "M000001"));
    assert!(set.pairs().iter().all(|p| p.kind == PairKind::EM));

    // Mean/Std recomputed on the train split with the seven-group rule.
    let train: Vec<&[FeatureRow]> = set.split(Split::Train).iter().map(|&i| set.clip(i).features).collect();
    let expect = Stats::from_features(&train).unwrap();
    assert_eq!(set.stats().mean.len(), FEATURE_DIM);
    for i in 0..FEATURE_DIM {
        assert!((set.stats().mean[i] - expect.mean[i]).abs() <= 1e-6 * (1.0 + expect.mean[i].abs()), "mean {i}");
        assert!((set.stats().std[i] - expect.std[i]).abs() <= 1e-6 * (1.0 + expect.std[i].abs()), "std {i}");
    }
    assert_eq!(set.stats().std[4], set.stats().std[66], "ric group shares one std");
    assert!(set.joint_stats().std.iter().flatten().all(|s| *s > 0.0));
    assert!(set.metas().iter().all(|c| c.role == Role::Clip));

    // --keep-stats keeps the input's Mean/Std.
    let out2 = root.join("kept");
    let opts = PrepareOptions { keep_stats: true, ..Default::default() };
    prepare_humanml3d(&input, &out2, &opts, &NoProgress).unwrap();
    let kept = PreparedSet::open(&out2).unwrap();
    assert_eq!(kept.stats().mean[100], 1.0);
    assert!((kept.stats().std[262] - 0.762).abs() < 1e-6);
    assert_eq!(kept.manifest.stats_source, "kept from input");

    fs::remove_dir_all(&root).unwrap();
}

#[test]
fn reader_rejects_damaged_sets() {
    let root = temp_dir("hml3d-damage");
    let input = root.join("HumanML3D");
    build_folder(&input);
    let out = root.join("prepared");
    prepare_humanml3d(&input, &out, &PrepareOptions::default(), &NoProgress).unwrap();
    PreparedSet::open_with(&out, OpenOptions { verify_hashes: true }).unwrap();

    // Same length, different bytes: only the hash check sees it.
    let meta = out.join("meta.jsonl");
    let original = fs::read_to_string(&meta).unwrap();
    fs::write(&meta, original.replacen("\"train\"", "\"tr\0in\"", 1)).unwrap();
    let e = PreparedSet::open_with(&out, OpenOptions { verify_hashes: true }).unwrap_err().to_string();
    assert!(e.contains("sha256"), "{e}");
    // A different length is caught without hashing.
    fs::write(&meta, format!("{original}\n")).unwrap();
    let e = PreparedSet::open(&out).unwrap_err().to_string();
    assert!(e.contains("bytes"), "{e}");
    fs::write(&meta, &original).unwrap();

    // A newer format version is refused with a clear message.
    let mpath = out.join("manifest.json");
    let m = fs::read_to_string(&mpath).unwrap();
    fs::write(&mpath, m.replace("\"version\": 1", "\"version\": 2")).unwrap();
    let e = PreparedSet::open(&out).unwrap_err().to_string();
    assert!(e.contains("version 2"), "{e}");
    fs::write(&mpath, &m).unwrap();
    PreparedSet::open(&out).unwrap();

    // No manifest: not a dataset.
    fs::remove_file(&mpath).unwrap();
    assert!(PreparedSet::open(&out).is_err());

    // Input problems are typed errors.
    let e =
        prepare_humanml3d(&root.join("nowhere"), &root.join("x"), &PrepareOptions::default(), &NoProgress).unwrap_err();
    assert!(e.to_string().contains("new_joint_vecs"), "{e}");
    fs::write(input.join("texts/000004.txt"), "broken line without tags\n").unwrap();
    let r = prepare_humanml3d(&input, &root.join("y"), &PrepareOptions::default(), &NoProgress).unwrap();
    assert!(
        r.manifest.skipped.iter().any(|s| s.id == "000004" && s.reason.contains("line 1")),
        "{:?}",
        r.manifest.skipped
    );

    fs::remove_dir_all(&root).unwrap();
}
