//! Frame 0 on import (issue 16): a real first frame is never dropped. An exported clip whose
//! first frame has the arms out (which the importer used to take for a T-pose reference and skip)
//! comes back with every frame; only the rig's rest pose that does not continue into frame 1 is
//! skipped automatically, and the report says what was done and why.

use std::path::PathBuf;

use motion::io::bvh::{bvh_to_motion, bvh_to_motion_with, import_bvh_with_report, parse_bvh, FirstFrame};
use motion::io::bvh_export::export_bvh;
use motion::quat::{add, dot, norm, normalize, scale, sub, Quat, Vec3};
use motion::retarget::map_skeleton;
use motion::{JointMotion, Pose};

fn shared() -> PathBuf {
    std::env::var_os("MOTIONLAB_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared")))
}

fn bn(name: &str) -> Option<JointMotion> {
    let path = shared().join("data/bandai-namco/dataset-1/data").join(name);
    match std::fs::read_to_string(&path) {
        Ok(t) => Some(import_bvh_with_report(&t).unwrap().0),
        Err(_) => {
            eprintln!("SKIPPED: {} is absent", path.display());
            None
        }
    }
}

/// Asserts equal lengths, then the largest joint distance.
fn max_error(a: &[Pose], b: &[Pose]) -> f32 {
    assert_eq!(a.len(), b.len());
    motion::skeleton::max_joint_distance(a, b)
}

/// Whether the old importer would have skipped frame 0 of this file: the geometric T-pose test
/// alone (both arms within 15° of horizontal and spread), which `map_skeleton` still reports.
fn looks_like_tpose(text: &str) -> bool {
    let b = parse_bvh(text).unwrap();
    map_skeleton(&b.source_skeleton(), &b.global_positions(0)).unwrap().report().skip_first_frame
}

/// `m` with both arms raised out to the sides (horizontal) in frame 0, easing back to the clip's
/// own arms over the first `ease` frames. Bone lengths are kept, so the motion stays rigid.
fn arms_out(m: &JointMotion, ease: usize) -> JointMotion {
    let mut out = m.clone();
    for (k, p) in out.poses.iter_mut().enumerate().take(ease) {
        let w = 1.0 - k as f32 / ease as f32;
        let w = w * w * (3.0 - 2.0 * w);
        let up = [0.0, 1.0, 0.0];
        let across = sub(p[16], p[17]);
        let left = normalize(sub(across, scale(up, dot(across, up))));
        for (sh, el, wr, dir) in [(16, 18, 20, left), (17, 19, 21, scale(left, -1.0))] {
            let (orig_el, orig_wr) = (p[el], p[wr]);
            let bend = |a: Vec3, b: Vec3| {
                let d = normalize(sub(b, a));
                let q = Quat::between(d, dir);
                Quat::IDENTITY.slerp(q, w).rotate(d)
            };
            let upper = norm(sub(orig_el, p[sh]));
            let fore = norm(sub(orig_wr, orig_el));
            let d1 = bend(p[sh], orig_el);
            let d2 = bend(orig_el, orig_wr);
            p[el] = add(p[sh], scale(d1, upper));
            p[wr] = add(p[el], scale(d2, fore));
        }
    }
    out
}

#[test]
fn an_exported_first_frame_with_the_arms_out_comes_back() {
    let mut seen = 0;
    for name in ["dataset-1_walk_normal_001.bvh", "dataset-1_kick_normal_001.bvh", "dataset-1_bow_elderly_001.bvh"] {
        let Some(m) = bn(name) else { continue };
        seen += 1;
        let m = arms_out(&m, 10);
        let text = export_bvh(&m);
        assert!(looks_like_tpose(&text), "{name}: frame 0 should look like a T-pose to the geometric test");
        let (back, rep) = import_bvh_with_report(&text).unwrap();
        let err = max_error(&m.poses, &back.poses);
        println!("{name} with the arms out in frame 0: exported {} frames, re-imported {}, max joint error {:.4} mm; first frame: {}", m.len(), back.len(), err * 1000.0, rep.first_frame);
        assert_eq!(back.len(), m.len(), "{name}: a frame was lost");
        assert!(err < 1e-3, "{name}: {err} m");
        assert!(!rep.skip_first_frame);
        assert!(rep.first_frame.starts_with("kept: looks like a T-pose"), "{}", rep.first_frame);
    }
    assert!(seen > 0 || std::env::var_os("MOTIONLAB_SHARED").is_none(), "no clips found");
}

/// Every real clip of the data set whose frame 0 the old rule took for a T-pose reference: the
/// number found is printed; each must survive export → re-import with all its frames.
#[test]
fn real_clips_keep_every_frame_through_export_and_reimport() {
    let dir = shared().join("data/bandai-namco/dataset-1/data");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        eprintln!("SKIPPED: {} is absent", dir.display());
        return;
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bvh"))
        .collect();
    files.sort();
    let (mut tposed, mut checked, mut worst) = (0, 0, 0.0f32);
    for (i, f) in files.iter().enumerate() {
        let text = std::fs::read_to_string(f).unwrap();
        let t = looks_like_tpose(&text);
        // All T-pose-looking clips, and every 12th clip besides.
        if !t && i % 12 != 0 {
            continue;
        }
        tposed += usize::from(t);
        let (m, rep) = import_bvh_with_report(&text).unwrap();
        assert!(!rep.skip_first_frame, "{}: {}", f.display(), rep.first_frame);
        let exported = export_bvh(&m);
        let (back, rep2) = import_bvh_with_report(&exported).unwrap();
        assert_eq!(back.len(), m.len(), "{}: {}", f.display(), rep2.first_frame);
        let e = max_error(&m.poses, &back.poses);
        worst = worst.max(e);
        checked += 1;
    }
    println!("Bandai-Namco dataset-1: {checked} clips exported and re-imported ({tposed} with a T-pose-looking frame 0), no frame lost, worst joint error {:.4} mm", worst * 1000.0);
    assert!(worst < 1e-3);
}

/// A reference frame prepended to an exported file (every channel zero: the rig's rest pose at
/// the origin) is skipped, and the report says so; asked to, the importer keeps it.
#[test]
fn a_rest_pose_reference_frame_is_skipped_and_reported() {
    let Some(m) = bn("dataset-1_walk_normal_001.bvh") else {
        return;
    };
    let text = export_bvh(&m);
    let (head, body) = text.split_once("Frame Time:").unwrap();
    let (ft_line, data) = body.split_once('\n').unwrap();
    let channels = data.lines().next().unwrap().split_whitespace().count();
    let frames: usize = head.rsplit("Frames:").next().unwrap().trim().parse().unwrap();
    let head = head.replace(&format!("Frames: {frames}"), &format!("Frames: {}", frames + 1));
    let zero = vec!["0"; channels].join(" ");
    let with_ref = format!("{head}Frame Time:{ft_line}\n{zero}\n{data}");
    let b = parse_bvh(&with_ref).unwrap();
    let (back, map) = bvh_to_motion(&b).unwrap();
    let rep = map.report();
    println!("first frame: {}", rep.first_frame);
    assert!(rep.skip_first_frame && rep.first_frame.starts_with("skipped: a reference frame"), "{}", rep.first_frame);
    assert_eq!(back.len(), m.len());
    assert!(max_error(&m.poses, &back.poses) < 1e-3);
    assert!(rep.to_string().contains("first frame: skipped"));
    let (kept, map) = bvh_to_motion_with(&b, FirstFrame::Keep).unwrap();
    assert_eq!(kept.len(), m.len() + 1);
    assert_eq!(map.report().first_frame, "kept (asked for)");
    // Skipping explicitly drops frame 0 of a file that has no reference frame.
    let b = parse_bvh(&text).unwrap();
    let (skipped, map) = bvh_to_motion_with(&b, FirstFrame::Skip).unwrap();
    assert_eq!(skipped.len(), m.len() - 1);
    assert!(map.report().skip_first_frame);
    assert!(max_error(&m.poses[1..], &skipped.poses) < 1e-3);
}

/// The exported rest pose itself (every rotation zero) as the first frame of a motion that starts
/// from it and moves on smoothly: a real frame, kept.
#[test]
fn a_rest_pose_that_continues_into_the_motion_is_kept() {
    let Some(m) = bn("dataset-1_walk_normal_001.bvh") else {
        return;
    };
    let text = export_bvh(&m);
    let b = parse_bvh(&text).unwrap();
    // Frame 0 with the root's position of frame 0 and every rotation of frame 0 scaled to zero,
    // frames 1..9 easing from it to the clip: continuous by construction.
    let n = b.num_channels();
    let mut data = b.data.clone();
    let ease = 10;
    for f in 0..ease {
        let w = f as f32 / ease as f32;
        for c in 3..n {
            data[f * n + c] *= w;
        }
    }
    let b2 = motion::io::bvh::Bvh { data, ..b };
    assert!(b2.is_rest_frame(0));
    let (back, map) = bvh_to_motion(&b2).unwrap();
    let rep = map.report();
    println!("first frame: {}", rep.first_frame);
    assert_eq!(back.len(), m.len());
    assert!(
        !rep.skip_first_frame && rep.first_frame.starts_with("kept: every rotation channel is zero"),
        "{}",
        rep.first_frame
    );
}
