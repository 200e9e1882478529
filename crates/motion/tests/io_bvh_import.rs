//! BVH import onto the 22 joints: resampling plan, the Bandai-Namco rig (joint map, root split
//! over two joints, units, facing and walking direction), and typed errors on import.

use motion::io::bvh::{import_bvh, import_bvh_with_report, parse_bvh, snapped_fps};
use motion::quat::{cross, norm, normalize, sub, Quat};
use motion::resample::resample_times;
use motion::skeleton::JOINT_NAMES;
use motion::{MotionError, Pose};
use std::path::PathBuf;

fn shared() -> PathBuf {
    testdata::shared()
}

fn bn(file: &str) -> String {
    std::fs::read_to_string(shared().join("data/bandai-namco/dataset-1/data").join(file)).unwrap()
}

/// Rotation about Y taking frame 0's facing to +Z (DESIGN extraction step 4, consistent sign).
fn facing_rotation(p0: &Pose) -> Quat {
    let a = normalize([
        (p0[2][0] - p0[1][0]) + (p0[17][0] - p0[16][0]),
        0.0,
        (p0[2][2] - p0[1][2]) + (p0[17][2] - p0[16][2]),
    ]);
    let f = normalize(cross([0.0, 1.0, 0.0], a));
    Quat::between(f, [0.0, 0.0, 1.0])
}

/// (left hip x relative to the pelvis, mean forward speed m/s) after turning frame 0 to face +Z.
fn canonical_checks(poses: &[Pose], fps: f32) -> (f32, f32) {
    let q = facing_rotation(&poses[0]);
    let hip = q.rotate(sub(poses[0][1], poses[0][0]));
    let d = sub(poses[poses.len() - 1][0], poses[0][0]);
    let forward = q.rotate(d)[2] / ((poses.len() - 1) as f32 / fps);
    (hip[0], forward)
}

#[test]
fn resample_plan_30_to_20() {
    for t30 in [1usize, 2, 3, 4, 20, 31, 128, 1901] {
        let plan = resample_times(t30, 30.0, 20.0);
        assert_eq!(plan.len(), (t30 - 1) * 2 / 3 + 1, "T30 = {t30}");
        for (k, &(i0, i1, w)) in plan.iter().enumerate() {
            let s = i0 as f32 + w;
            assert!((s - 1.5 * k as f32).abs() < 1e-4);
            assert!(i1 < t30 && (0.0..1.0).contains(&w));
        }
    }
    assert_eq!(resample_times(0, 30.0, 20.0), vec![]);
    // Same rate: identity.
    assert!(resample_times(7, 20.0, 20.0).iter().enumerate().all(|(k, &(i0, _, w))| i0 == k && w == 0.0));
    assert_eq!(snapped_fps(0.0333333), 30.0);
    assert_eq!(snapped_fps(0.05), 20.0);
    assert!((snapped_fps(0.0123) - 81.300_81).abs() < 1e-3);
}

#[test]
fn bandai_namco_joint_map_follows_design_table() {
    let (m, report) = import_bvh_with_report(&bn("dataset-1_walk_normal_001.bvh")).unwrap();
    let expect = [
        "Hips",
        "UpperLeg_L",
        "UpperLeg_R",
        "Spine",
        "LowerLeg_L",
        "LowerLeg_R",
        "",
        "Foot_L",
        "Foot_R",
        "Chest",
        "Toes_L",
        "Toes_R",
        "Neck",
        "Shoulder_L",
        "Shoulder_R",
        "Head",
        "UpperArm_L",
        "UpperArm_R",
        "LowerArm_L",
        "LowerArm_R",
        "Hand_L",
        "Hand_R",
    ];
    for (j, row) in report.joints.iter().enumerate() {
        assert_eq!(row.joint, JOINT_NAMES[j]);
        if j == 6 {
            assert!(row.source.contains("Spine") && row.source.contains("Chest"), "spine2 from {}", row.source);
        } else {
            assert_eq!(row.source, expect[j], "joint {}", JOINT_NAMES[j]);
        }
    }
    assert_eq!(report.unit.name(), "cm");
    assert_eq!(report.up_axis.name(), "+Y");
    assert!(!report.skip_first_frame);
    // spine2 is the midpoint of spine1 and spine3.
    let p = &m.poses[0];
    let mid = motion::quat::lerp(p[3], p[9], 0.5);
    assert!(norm(sub(p[6], mid)) < 1e-5);
    // Metres: standing hips about 0.9 m up, head above 1.3 m.
    assert!((0.8..1.0).contains(&p[0][1]) && p[15][1] > 1.3);
}

#[test]
fn bandai_namco_frame_counts_follow_the_30_to_20_rule() {
    for (file, t30) in [("dataset-1_bow_active_001.bvh", 128usize), ("dataset-1_bow_angry_001.bvh", 90)] {
        let m = import_bvh(&bn(file)).unwrap();
        assert_eq!(m.fps, 20.0);
        assert_eq!(m.len(), (t30 - 1) * 2 / 3 + 1, "{file}");
    }
}

#[test]
fn resampled_frames_match_source_frames_at_shared_times() {
    // Output frame 2k samples source frame 3k exactly; odd output frames lie between two source frames.
    let text = bn("dataset-1_bow_active_001.bvh");
    let b = parse_bvh(&text).unwrap();
    let m = import_bvh(&text).unwrap();
    let hips = b.joint_index("Hips").unwrap();
    for k in [0usize, 10, 40] {
        let src = b.global_positions(3 * k)[hips];
        let out = m.poses[2 * k][0];
        for a in 0..3 {
            assert!((src[a] / 100.0 - out[a]).abs() < 1e-5, "frame {k}");
        }
    }
    let (a, c) = (b.global_positions(1)[hips], b.global_positions(2)[hips]);
    let mid = m.poses[1][0];
    for i in 0..3 {
        let lo = a[i].min(c[i]) / 100.0 - 1e-5;
        let hi = a[i].max(c[i]) / 100.0 + 1e-5;
        assert!((lo..=hi).contains(&mid[i]));
    }
}

/// Every walking, running and dashing clip faces its direction of travel after canonicalisation,
/// with the left hip on +X; walking backwards travels the other way.
#[test]
fn bandai_namco_canonical_facing_and_travel_direction() {
    let dir = shared().join("data/bandai-namco/dataset-1/data");
    let mut checked = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        let Some(content) = name.strip_prefix("dataset-1_").and_then(|s| s.split('_').next()) else { continue };
        if !name.ends_with(".bvh") || !["walk", "run", "dash", "walk-back"].contains(&content) {
            continue;
        }
        let m = import_bvh(&std::fs::read_to_string(dir.join(&name)).unwrap()).unwrap();
        let (hip_x, forward) = canonical_checks(&m.poses, m.fps);
        assert!(hip_x > 0.05, "{name}: left hip x {hip_x}");
        if content == "walk-back" {
            assert!(forward < -0.1, "{name}: forward speed {forward}");
        } else {
            assert!(forward > 0.3, "{name}: forward speed {forward}");
        }
        checked += 1;
    }
    assert_eq!(checked, 75);
}

/// In four clips the travel is on `joint_Root` and `Hips` only moves locally: the two compose.
#[test]
fn bandai_namco_root_translation_split_over_two_joints() {
    for file in [
        "dataset-1_dash_normal_001.bvh",
        "dataset-1_run_normal_001.bvh",
        "dataset-1_walk_normal_002.bvh",
        "dataset-1_walk-back_normal_001.bvh",
    ] {
        let text = bn(file);
        let b = parse_bvh(&text).unwrap();
        let root = b.joint_index("joint_Root").unwrap();
        assert!(b.joints[root].parent.is_none() && b.joints[root].channels.len() == 6);
        // joint_Root's Zposition is channel 2 of every frame; Hips' own translation barely moves.
        let root_z = |f: usize| b.frame(f)[2];
        let m = import_bvh(&text).unwrap();
        let kk = (m.len() - 1) / 2 * 2; // an even output frame: source frame 1.5·kk exactly
        let d = sub(m.poses[kk][0], m.poses[0][0]);
        let dist = (d[0] * d[0] + d[2] * d[2]).sqrt();
        let root_travel = (root_z(kk * 3 / 2) - root_z(0)).abs() / 100.0;
        assert!(root_travel > 1.0, "{file}: joint_Root travels {root_travel} m");
        assert!((dist - root_travel).abs() < 0.05, "{file}: pelvis travels {dist} m, joint_Root {root_travel} m");
        // No jump: the pelvis never moves more than 0.5 m between two 20 fps frames.
        for w in m.poses.windows(2) {
            let s = sub(w[1][0], w[0][0]);
            assert!((s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt() < 0.5, "{file}");
        }
    }
}

/// A humanoid in our own joint names (so the mapping succeeds), one frame, frame time 2 s.
const SLOW: &str = "HIERARCHY
ROOT pelvis
{
 OFFSET 0 0 0
 CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
 JOINT left_hip
 {
  OFFSET 10 -5 0
  JOINT left_knee
  {
   OFFSET 0 -40 0
   JOINT left_ankle
   {
    OFFSET 0 -40 0
    JOINT left_foot
    {
     OFFSET 0 -5 12
     End Site
     {
      OFFSET 0 0 5
     }
    }
   }
  }
 }
 JOINT right_hip
 {
  OFFSET -10 -5 0
  JOINT right_knee
  {
   OFFSET 0 -40 0
   JOINT right_ankle
   {
    OFFSET 0 -40 0
    JOINT right_foot
    {
     OFFSET 0 -5 12
     End Site
     {
      OFFSET 0 0 5
     }
    }
   }
  }
 }
 JOINT spine1
 {
  OFFSET 0 12 0
  JOINT spine2
  {
   OFFSET 0 13 0
   JOINT spine3
   {
    OFFSET 0 6 0
    JOINT neck
    {
     OFFSET 0 22 0
     JOINT head
     {
      OFFSET 0 10 3
      End Site
      {
       OFFSET 0 10 0
      }
     }
    }
    JOINT left_collar
    {
     OFFSET 8 15 0
     JOINT left_shoulder
     {
      OFFSET 10 0 0
      JOINT left_elbow
      {
       OFFSET 0 -26 0
       JOINT left_wrist
       {
        OFFSET 0 -26 0
        End Site
        {
         OFFSET 0 -8 0
        }
       }
      }
     }
    }
    JOINT right_collar
    {
     OFFSET -8 15 0
     JOINT right_shoulder
     {
      OFFSET -10 0 0
      JOINT right_elbow
      {
       OFFSET 0 -26 0
       JOINT right_wrist
       {
        OFFSET 0 -26 0
        End Site
        {
         OFFSET 0 -8 0
        }
       }
      }
     }
    }
   }
  }
 }
}
MOTION
Frames: 3
Frame Time: 2
0 95 0 0 0 0
0 95 10 0 0 0
0 95 20 0 0 0
";

#[test]
fn import_errors_are_typed() {
    // The same figure at 20 fps imports (the guard below is about the rate only).
    let ok = SLOW.replace("Frame Time: 2", "Frame Time: 0.05");
    assert_eq!(import_bvh(&ok).unwrap().len(), 3);
    assert!(matches!(import_bvh(""), Err(MotionError::Parse { line: 1, .. })));
    let no_frames = "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n}\nMOTION\nFrames: 0\nFrame Time: 0.033\n";
    assert!(matches!(import_bvh(no_frames), Err(MotionError::TooShort { frames: 0, .. })));
    // A two-joint chain is not a humanoid.
    // A frame time of 2 s would up-sample 40× to 20 fps: refused instead of allocating.
    let slow = SLOW.to_string();
    assert!(matches!(import_bvh(&slow), Err(MotionError::Invalid { message, .. }) if message.contains("up-sample")));
    let chain = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\nJOINT b\n{\nOFFSET 0 10 0\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0\n";
    assert!(matches!(import_bvh(chain), Err(MotionError::Mapping(_))));
}

/// Import time of the longest dataset-1 clip (1,901 frames at 30 fps). Figure only, printed.
#[test]
fn import_time_of_the_longest_dataset1_clip() {
    let text = bn("dataset-1_dance-short_normal_001.bvh");
    let t = std::time::Instant::now();
    let m = import_bvh(&text).unwrap();
    let dt = t.elapsed();
    assert_eq!(m.len(), (1901 - 1) * 2 / 3 + 1);
    eprintln!("import_bvh dance-short_normal_001 (1901 frames, {} bytes): {:?}", text.len(), dt);
}
