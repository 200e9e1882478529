//! One rigid skeleton from the model to the file (issue 16): the round-trip error positions → BVH
//! → re-import, before (the file against the positions a viewport shows today) and after (the
//! file against the rigid fit, which is what a viewport would show), with the fit's residual, on
//! every dataset-1 Bandai-Namco clip, every CMU ASF/AMC trial here, and a HumanML3D clip with
//! drifting bone lengths (as generated motions have). Figures are printed; the file must
//! reproduce the fit within 1 mm everywhere.

use std::path::PathBuf;

use motion::io::amc::import_asf_amc;
use motion::io::bvh::import_bvh;
use motion::io::bvh_export::export_bvh;
use motion::io::npy::read_npy;
use motion::rigid::{bone_length_spread, fit_rigid, FitResidual};
use motion::{JointMotion, Pose};

fn shared() -> PathBuf {
    std::env::var_os("MOTIONLAB_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared")))
}

struct Row {
    name: String,
    frames: usize,
    spread_mm: f32,
    before: (f32, f32),
    residual: FitResidual,
    after: (f32, f32),
    refit: f32,
}

fn measure(name: &str, m: &JointMotion) -> Row {
    let back = import_bvh(&export_bvh(m)).unwrap();
    assert_eq!(back.len(), m.len(), "{name}: frame count");
    let before = FitResidual::between(&back.poses, &m.poses).overall();
    let fit = fit_rigid(m);
    let after = FitResidual::between(&back.poses, &fit.motion.poses).overall();
    // Writing the fitted motion gives the same file's motion back too.
    let back2 = import_bvh(&export_bvh(&fit.motion)).unwrap();
    let refit = FitResidual::between(&back2.poses, &fit.motion.poses).overall().1;
    let spread_mm = bone_length_spread(m).iter().cloned().fold(0.0, f32::max) * 1000.0;
    Row { name: name.to_string(), frames: m.len(), spread_mm, before, residual: fit.residual, after, refit }
}

fn print(rows: &[Row]) {
    println!(
        "{:<44} {:>6} {:>9} {:>17} {:>17} {:>17} {:>9}",
        "clip", "frames", "bone sd", "before mean/max", "fit resid mean/max", "after mean/max", "refit max"
    );
    for r in rows {
        let (rm, rx) = r.residual.overall();
        println!(
            "{:<44} {:>6} {:>7.2}mm {:>7.2}/{:>7.2}mm {:>7.2}/{:>7.2}mm {:>7.4}/{:>7.4}mm {:>7.4}mm",
            r.name,
            r.frames,
            r.spread_mm,
            r.before.0 * 1e3,
            r.before.1 * 1e3,
            rm * 1e3,
            rx * 1e3,
            r.after.0 * 1e3,
            r.after.1 * 1e3,
            r.refit * 1e3
        );
    }
}

fn check(rows: &[Row]) {
    for r in rows {
        assert!(r.after.1 < 1e-3 && r.refit < 1e-3, "{}: the file is {} m from the fit", r.name, r.after.1);
    }
}

#[test]
fn bandai_namco_clips_round_trip_before_and_after_the_fit() {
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
    let mut rows = Vec::new();
    for f in &files {
        let m = import_bvh(&std::fs::read_to_string(f).unwrap()).unwrap();
        rows.push(measure(f.file_stem().unwrap().to_str().unwrap(), &m));
    }
    print(&rows[..rows.len().min(6)]);
    let worst = |g: fn(&Row) -> f32| rows.iter().map(g).fold(0.0, f32::max) * 1e3;
    println!(
        "all {} dataset-1 clips: before max {:.4} mm, fit residual max {:.4} mm, after max {:.4} mm, refit max {:.4} mm",
        rows.len(),
        worst(|r| r.before.1),
        worst(|r| r.residual.overall().1),
        worst(|r| r.after.1),
        worst(|r| r.refit)
    );
    check(&rows);
}

#[test]
fn cmu_trials_round_trip_before_and_after_the_fit() {
    let root = shared().join("data/cmu-asfamc");
    let Ok(t) = std::fs::read_to_string(root.join("descriptions.tsv")) else {
        eprintln!("SKIPPED: {} is absent", root.display());
        return;
    };
    let mut lines = t.lines();
    let header: Vec<&str> = lines.next().unwrap().split('\t').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (ct, cs) = (col("trial"), col("subject"));
    let mut rows = Vec::new();
    let mut groups: Vec<(&str, f32, f32)> = Vec::new();
    for l in lines {
        let r: Vec<&str> = l.split('\t').collect();
        let dir = root.join("subjects").join(r[cs]);
        let (Ok(asf), Ok(amc)) = (
            std::fs::read_to_string(dir.join(format!("{}.asf", r[cs]))),
            std::fs::read_to_string(dir.join(format!("{}.amc", r[ct]))),
        ) else {
            continue;
        };
        let m = import_asf_amc(&asf, &amc).unwrap();
        let row = measure(&format!("CMU {}", r[ct]), &m);
        for (k, (g, mean, worst)) in row.residual.groups().into_iter().enumerate() {
            if groups.len() <= k {
                groups.push((g, 0.0, 0.0));
            }
            groups[k].1 = groups[k].1.max(mean);
            groups[k].2 = groups[k].2.max(worst);
        }
        rows.push(row);
    }
    print(&rows);
    for (g, mean, worst) in &groups {
        println!("CMU fit residual, {g}: mean up to {:.2} mm, worst {:.2} mm", mean * 1e3, worst * 1e3);
    }
    check(&rows);
}

/// A HumanML3D clip with smooth per-joint drift of a few centimetres (bone lengths vary as in a
/// generated motion): the file used to differ from the positions by the drift; now it holds
/// the fit, which the viewport can show.
#[test]
fn a_motion_with_drifting_bone_lengths_round_trips_onto_its_fit() {
    let path = shared().join("data/humanml3d-reference/HumanML3D/new_joints/012314.npy");
    let Ok(bytes) = std::fs::read(&path) else {
        eprintln!("SKIPPED: {} is absent", path.display());
        return;
    };
    let m = JointMotion::new(20.0, read_npy(&bytes).unwrap().to_poses().unwrap());
    let mut rows = vec![measure("HumanML3D 012314", &m)];
    for amp in [0.01f32, 0.03] {
        let drift: Vec<Pose> = m
            .poses
            .iter()
            .enumerate()
            .map(|(k, p)| {
                std::array::from_fn(|j| {
                    let t = k as f32 * 0.15;
                    let ph = j as f32 * 1.7;
                    if j == 0 {
                        p[0]
                    } else {
                        [
                            p[j][0] + amp * (t + ph).sin(),
                            p[j][1] + amp * (0.7 * t + 2.0 * ph).sin(),
                            p[j][2] + amp * (1.3 * t + 0.5 * ph).cos(),
                        ]
                    }
                })
            })
            .collect();
        rows.push(measure(&format!("HumanML3D 012314 + {:.0} cm drift", amp * 100.0), &JointMotion::new(20.0, drift)));
    }
    print(&rows);
    for (g, mean, worst) in rows[2].residual.groups() {
        println!("3 cm drift, fit residual, {g}: mean {:.2} mm, worst {:.2} mm", mean * 1e3, worst * 1e3);
    }
    check(&rows);
}
