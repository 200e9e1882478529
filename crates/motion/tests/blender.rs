//! Blender reads what we write (issue 16): Debian's Blender, headless, imports our 22-joint BVH,
//! a BVH written on the user's rig and our GLB with its own importers
//! (`tests/blender/joint_positions.py`), and every joint lands within 2 mm of where our own
//! reading of the file puts it, on every frame. Skipped, loudly, where `blender` is not on PATH.

use std::path::{Path, PathBuf};
use std::process::Command;

use motion::io::bvh::{bvh_to_motion, parse_bvh};
use motion::io::bvh_rig::{export_on_rig, RigOptions};
use motion::io::gltf::{export_glb, GlbAnimation, GlbOptions};
use motion::quat::{norm, sub, Vec3};
use motion::skeleton::{JOINT_NAMES, NUM_JOINTS};

fn blender() -> Option<PathBuf> {
    let out = Command::new("blender").arg("--version").output().ok()?;
    out.status.success().then(|| PathBuf::from("blender"))
}

/// Blender's joint positions of `file`: bone name → per-frame positions (file units and axes).
fn blender_positions(bin: &Path, file: &Path) -> std::collections::HashMap<String, Vec<Vec3>> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/blender/joint_positions.py");
    let out = file.with_extension("positions.json");
    let run = Command::new(bin)
        .args(["-b", "--factory-startup", "--python-exit-code", "1", "--python"])
        .arg(&script)
        .arg("--")
        .arg(file)
        .arg(&out)
        .output()
        .expect("blender runs");
    assert!(run.status.success(), "blender failed on {}:\n{}", file.display(), String::from_utf8_lossy(&run.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    v["bones"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, frames)| {
            let f = frames.as_array().unwrap().iter().map(|p| {
                let p = p.as_array().unwrap();
                [p[0].as_f64().unwrap() as f32, p[1].as_f64().unwrap() as f32, p[2].as_f64().unwrap() as f32]
            });
            (k.clone(), f.collect())
        })
        .collect()
}

fn worst(ours: &[Vec<Vec3>], theirs: &[&Vec<Vec3>], scale: f32) -> (f32, usize) {
    let mut w = 0.0f32;
    for (a, b) in ours.iter().zip(theirs) {
        assert_eq!(a.len(), b.len(), "frame counts differ");
        for (p, q) in a.iter().zip(b.iter()) {
            w = w.max(norm(sub(*p, *q)) * scale);
        }
    }
    (w, ours.first().map_or(0, |a| a.len()))
}

#[test]
fn blender_reads_our_bvh_glb_and_rig_exports_within_2mm() {
    let Some(bin) = blender() else {
        eprintln!("SKIPPED: blender is not installed (apt-get install blender) — the Blender checks did not run");
        return;
    };
    let dir = std::env::temp_dir().join(format!("motionlab-blender-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let clip = testdata::shared().join("data/bandai-namco/dataset-1/data/dataset-1_kick_normal_001.bvh");
    let rig = parse_bvh(&std::fs::read_to_string(&clip).unwrap()).unwrap();
    let (m, _) = bvh_to_motion(&rig).unwrap();

    // 1. Our 22-joint BVH (centimetres): Blender's bone heads against the fitted motion it holds.
    let path = dir.join("ours.bvh");
    std::fs::write(&path, motion::io::bvh_export::export_bvh(&m)).unwrap();
    let b = blender_positions(&bin, &path);
    let fitted = motion::rigid::fit_rigid(&m).motion;
    let ours: Vec<Vec<Vec3>> =
        (0..NUM_JOINTS).map(|j| fitted.poses.iter().map(|p| p[j].map(|v| v * 100.0)).collect()).collect();
    let theirs: Vec<&Vec<Vec3>> = JOINT_NAMES.iter().map(|n| &b[*n]).collect();
    let (w1, n1) = worst(&ours, &theirs, 0.01);
    println!("our BVH: {n1} frames, 22 joints, worst {:.4} mm", w1 * 1e3);

    // 2. The motion written on rigs: the clip's own, and the small CC and Biovision fixtures (a
    //    bone-local CC rig with a rest frame; a toeless Biovision rig): every joint of the rig
    //    against our parser's forward kinematics of the written file.
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut w2 = 0.0f32;
    for rig_path in [clip.clone(), fixtures.join("cc_mini.bvh"), fixtures.join("biovision_mini.bvh")] {
        let rig = parse_bvh(&std::fs::read_to_string(&rig_path).unwrap()).unwrap();
        let per_unit = bvh_to_motion(&rig).unwrap().1.metres_per_unit();
        let name = rig_path.file_name().unwrap().to_string_lossy().into_owned();
        let path = dir.join(format!("on-{name}"));
        let text = export_on_rig(&m, &rig, &RigOptions { fps: Some(20.0) }).unwrap().text;
        std::fs::write(&path, &text).unwrap();
        let b = blender_positions(&bin, &path);
        let written = parse_bvh(&text).unwrap();
        let names: Vec<String> = written.joints.iter().map(|j| j.name.clone()).collect();
        let ours: Vec<Vec<Vec3>> =
            (0..names.len()).map(|i| (0..written.frames).map(|f| written.global_positions(f)[i]).collect()).collect();
        let theirs: Vec<&Vec<Vec3>> = names.iter().map(|n| &b[n]).collect();
        let (w, n) = worst(&ours, &theirs, per_unit);
        println!("on the rig {name}: {n} frames, {} joints, worst {:.4} mm", names.len(), w * 1e3);
        w2 = w2.max(w);
    }

    // 3. GLB (metres): the joints against the rigid motion the file holds.
    let path = dir.join("motion.glb");
    std::fs::write(&path, export_glb(&m, &GlbOptions { fps: None }).unwrap()).unwrap();
    let b = blender_positions(&bin, &path);
    let anim = GlbAnimation::of(&m, &GlbOptions { fps: None }).unwrap().poses();
    let ours: Vec<Vec<Vec3>> = (0..NUM_JOINTS).map(|j| anim.iter().map(|p| p[j]).collect()).collect();
    let theirs: Vec<&Vec<Vec3>> = JOINT_NAMES.iter().map(|n| &b[*n]).collect();
    let (w3, n3) = worst(&ours, &theirs, 1.0);
    println!("GLB: {n3} frames, 22 joints, worst {:.4} mm", w3 * 1e3);

    assert!(w1 < 2e-3 && w2 < 2e-3 && w3 < 2e-3, "Blender differs: BVH {w1} m, rig {w2} m, GLB {w3} m");
}
