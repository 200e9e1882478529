//! glTF 2.0 export (issue 16): a written GLB is read back here on its own terms (the container's
//! chunks, the JSON through `gltf-json`, the accessors decoded from the BIN chunk, forward
//! kinematics of the joint nodes with the animation's keys as a player computes it, in f64) and
//! must hold the rigid fit of the motion within 1 mm on every frame and joint: a Bandai-Namco
//! clip and a CMU ASF/AMC trial at 20, 30 and 60 fps, every dataset-1 clip and every CMU trial
//! at 20 fps. Bad input gets typed errors. The GLBs of the two clips are written to
//! `$MOTIONLAB_GLB_DIR` (default: the target's tmp folder) for the Khronos validator
//! (`tests/browser/gltf-validate.mjs`).

use std::path::PathBuf;

use gltf_json as json;
use json::validation::Checked;
use motion::io::amc::import_asf_amc;
use motion::io::bvh::import_bvh;
use motion::io::gltf::{export_glb, GlbAnimation, GlbOptions, MAX_GLB_FRAMES};
use motion::rigid::fit_rigid;
use motion::skeleton::{forward_kinematics, target_offsets, JOINT_NAMES, NUM_JOINTS};
use motion::{JointMotion, MotionError, Pose, Quat};

type Mat = [[f64; 4]; 4];

fn mat_mul(a: &Mat, b: &Mat) -> Mat {
    let mut r = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            r[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}

/// `T · R · S` of a node's translation, rotation `[x, y, z, w]` and scale.
fn trs(t: [f64; 3], q: [f64; 4], s: [f64; 3]) -> Mat {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let (x, y, z, w) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    let r = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ];
    let mut m = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = r[i][j] * s[j];
        }
        m[i][3] = t[i];
    }
    m[3][3] = 1.0;
    m
}

/// A GLB read back: the JSON and the BIN chunk.
struct Glb {
    root: json::Root,
    bin: Vec<u8>,
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

fn read_glb(b: &[u8]) -> Glb {
    assert_eq!(&b[0..4], b"glTF", "magic");
    assert_eq!(u32_at(b, 4), 2, "container version");
    assert_eq!(u32_at(b, 8) as usize, b.len(), "total length");
    let json_len = u32_at(b, 12) as usize;
    assert_eq!(&b[16..20], b"JSON");
    assert_eq!(json_len % 4, 0, "JSON chunk padded");
    let root = json::Root::from_slice(&b[20..20 + json_len]).expect("the JSON chunk parses as glTF");
    let at = 20 + json_len;
    let bin_len = u32_at(b, at) as usize;
    assert_eq!(&b[at + 4..at + 8], b"BIN\0");
    assert_eq!(bin_len % 4, 0, "BIN chunk padded");
    assert_eq!(at + 8 + bin_len, b.len(), "nothing after the BIN chunk");
    let bin = b[at + 8..].to_vec();
    assert_eq!(root.buffers.len(), 1);
    assert!(root.buffers[0].uri.is_none() && root.buffers[0].byte_length.0 as usize <= bin.len());
    Glb { root, bin }
}

impl Glb {
    /// The float components of an accessor, `count × components`.
    fn floats(&self, index: json::Index<json::Accessor>) -> (Vec<f64>, usize) {
        let a = &self.root.accessors[index.value()];
        let Checked::Valid(ct) = a.component_type else { panic!("component type") };
        assert_eq!(ct.0, json::accessor::ComponentType::F32, "{:?}", a.name);
        let Checked::Valid(ty) = a.type_ else { panic!("type") };
        let comps = ty.multiplicity();
        let view = &self.root.buffer_views[a.buffer_view.unwrap().value()];
        assert!(view.byte_stride.is_none());
        let start = view.byte_offset.map_or(0, |o| o.0 as usize) + a.byte_offset.map_or(0, |o| o.0 as usize);
        let n = a.count.0 as usize * comps;
        assert!(
            start & 3 == 0
                && start + 4 * n <= view.byte_offset.map_or(0, |o| o.0 as usize) + view.byte_length.0 as usize
        );
        let v = (0..n)
            .map(|i| f32::from_le_bytes(self.bin[start + 4 * i..start + 4 * i + 4].try_into().unwrap()) as f64)
            .collect();
        (v, comps)
    }

    /// Joint positions of every key: the skin's joints, in the skin's order, by forward
    /// kinematics of the node tree with the animation's values at key `k` (rest TRS elsewhere).
    /// Also checks the skin against the rest pose (joint matrix = identity there) and returns
    /// the key times.
    fn joint_positions(&self) -> (Vec<Pose>, Vec<f64>) {
        let r = &self.root;
        assert_eq!(r.skins.len(), 1);
        assert_eq!(r.animations.len(), 1);
        let skin = &r.skins[0];
        let joints: Vec<usize> = skin.joints.iter().map(|i| i.value()).collect();
        assert_eq!(joints.len(), NUM_JOINTS);
        for (i, &n) in joints.iter().enumerate() {
            assert_eq!(r.nodes[n].name.as_deref(), Some(JOINT_NAMES[i]));
        }
        // Parents from the children lists; world matrices computed from the scene's roots down.
        let mut parent = vec![None; r.nodes.len()];
        for (p, node) in r.nodes.iter().enumerate() {
            for c in node.children.iter().flatten() {
                assert!(parent[c.value()].is_none(), "node {} has two parents", c.value());
                parent[c.value()] = Some(p);
            }
        }
        let scene = &r.scenes[r.scene.unwrap().value()];
        let mut order: Vec<usize> = scene.nodes.iter().map(|n| n.value()).collect();
        let mut k = 0;
        while k < order.len() {
            order.extend(r.nodes[order[k]].children.iter().flatten().map(|c| c.value()));
            k += 1;
        }
        assert!(joints.iter().all(|j| order.contains(j)), "every joint is in the scene");

        let rest_t: Vec<[f64; 3]> =
            r.nodes.iter().map(|n| n.translation.unwrap_or([0.0; 3]).map(|v| v as f64)).collect();
        let rest_r: Vec<[f64; 4]> =
            r.nodes.iter().map(|n| n.rotation.map_or([0.0, 0.0, 0.0, 1.0], |q| q.0).map(|v| v as f64)).collect();
        let rest_s: Vec<[f64; 3]> = r.nodes.iter().map(|n| n.scale.unwrap_or([1.0; 3]).map(|v| v as f64)).collect();
        let world = |t: &[[f64; 3]], q: &[[f64; 4]]| {
            let mut w = vec![[[0.0; 4]; 4]; r.nodes.len()];
            for &n in &order {
                let local = trs(t[n], q[n], rest_s[n]);
                w[n] = match parent[n] {
                    Some(p) => mat_mul(&w[p], &local),
                    None => local,
                };
            }
            w
        };
        // Skin: world(rest) · inverse bind = identity for every joint.
        let (ibm, c) = self.floats(skin.inverse_bind_matrices.unwrap());
        assert_eq!((ibm.len(), c), (16 * NUM_JOINTS, 16));
        let w_rest = world(&rest_t, &rest_r);
        for (i, &n) in joints.iter().enumerate() {
            let mut m = [[0.0; 4]; 4];
            for col in 0..4 {
                for row in 0..4 {
                    m[row][col] = ibm[16 * i + 4 * col + row];
                }
            }
            let id = mat_mul(&w_rest[n], &m);
            for (a, row) in id.iter().enumerate() {
                for (b, v) in row.iter().enumerate() {
                    assert!((v - if a == b { 1.0 } else { 0.0 }).abs() < 1e-5, "joint {i}: rest · IBM is not identity");
                }
            }
        }

        let anim = &r.animations[0];
        let mut times: Option<Vec<f64>> = None;
        let mut tracks_t: Vec<(usize, Vec<f64>)> = Vec::new();
        let mut tracks_r: Vec<(usize, Vec<f64>)> = Vec::new();
        for ch in &anim.channels {
            let s = &anim.samplers[ch.sampler.value()];
            assert!(matches!(s.interpolation, Checked::Valid(json::animation::Interpolation::Linear)));
            let (input, _) = self.floats(s.input);
            match &times {
                Some(t) => assert_eq!(t, &input, "one key time track"),
                None => times = Some(input),
            }
            let (out, comps) = self.floats(s.output);
            match ch.target.path {
                Checked::Valid(json::animation::Property::Translation) => {
                    assert_eq!(comps, 3);
                    tracks_t.push((ch.target.node.value(), out))
                }
                Checked::Valid(json::animation::Property::Rotation) => {
                    assert_eq!(comps, 4);
                    tracks_r.push((ch.target.node.value(), out))
                }
                _ => panic!("unexpected channel path"),
            }
        }
        assert_eq!(tracks_r.len(), NUM_JOINTS, "a rotation channel per joint");
        assert_eq!(tracks_t.len(), 1, "one translation channel, the pelvis's");
        assert_eq!(tracks_t[0].0, joints[0]);
        let times = times.unwrap();
        assert!(times.windows(2).all(|w| w[1] > w[0]), "increasing key times");
        let poses = (0..times.len())
            .map(|k| {
                let mut t = rest_t.clone();
                let mut q = rest_r.clone();
                for (n, v) in &tracks_t {
                    t[*n] = [v[3 * k], v[3 * k + 1], v[3 * k + 2]];
                }
                for (n, v) in &tracks_r {
                    let qk = [v[4 * k], v[4 * k + 1], v[4 * k + 2], v[4 * k + 3]];
                    let len = qk.iter().map(|x| x * x).sum::<f64>().sqrt();
                    assert!((len - 1.0).abs() < 1e-5, "unit rotation");
                    q[*n] = qk;
                }
                let w = world(&t, &q);
                std::array::from_fn(|i| {
                    let m = &w[joints[i]];
                    [m[0][3] as f32, m[1][3] as f32, m[2][3] as f32]
                })
            })
            .collect();
        (poses, times)
    }
}

/// Largest joint distance over frames and joints, metres.
fn worst(a: &[Pose], b: &[Pose]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| {
            (0..NUM_JOINTS).map(move |j| {
                let d = [p[j][0] - q[j][0], p[j][1] - q[j][1], p[j][2] - q[j][2]];
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
            })
        })
        .fold(0.0, f32::max)
}

fn glb_dir() -> PathBuf {
    let d = std::env::var_os("MOTIONLAB_GLB_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("gltf"));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes `m` at 20, 30 and 60 fps, reads each back and checks it against the fit; returns the
/// worst errors (metres) per rate. `save` writes the files for the validator.
fn round_trip(name: &str, m: &JointMotion, save: Option<&str>) -> [f32; 3] {
    let fit = fit_rigid(m);
    let mut out = [0.0; 3];
    for (slot, fps) in [20u32, 30, 60].into_iter().enumerate() {
        let bytes = export_glb(m, &GlbOptions { fps: Some(fps) }).unwrap();
        if let Some(stem) = save {
            let path = glb_dir().join(format!("{stem}-{fps}fps.glb"));
            std::fs::write(&path, &bytes).unwrap();
            println!("wrote {}", path.display());
        }
        let (poses, times) = read_glb(&bytes).joint_positions();
        let reference = if fps == 20 {
            fit.motion.poses.clone()
        } else {
            GlbAnimation::of(m, &GlbOptions { fps: Some(fps) }).unwrap().poses()
        };
        assert_eq!(poses.len(), reference.len(), "{name} at {fps} fps: key count");
        assert_eq!(poses.len(), (m.len() - 1) * fps as usize / 20 + 1, "{name} at {fps} fps: key count");
        for (k, t) in times.iter().enumerate() {
            assert!((t - k as f64 / fps as f64).abs() < 1e-5, "{name}: key {k} at {t} s");
        }
        let err = worst(&poses, &reference);
        // Keys that fall on a 20 fps frame are that fitted frame itself (at 30 fps every 3rd key
        // is every 2nd fitted frame, at 60 fps every 3rd key every fitted frame).
        let on_fit: Vec<(usize, usize)> = match fps {
            20 => (0..m.len()).map(|k| (k, k)).collect(),
            30 => (0..poses.len()).step_by(3).map(|k| (k, 2 * k / 3)).collect(),
            _ => (0..poses.len()).step_by(3).map(|k| (k, k / 3)).collect(),
        };
        let a: Vec<Pose> = on_fit.iter().map(|&(k, _)| poses[k]).collect();
        let b: Vec<Pose> = on_fit.iter().map(|&(_, f)| fit.motion.poses[f]).collect();
        let err_fit = worst(&a, &b);
        assert!(err < 1e-3 && err_fit < 1e-3, "{name} at {fps} fps: {err} m from the fit ({err_fit} m on its frames)");
        out[slot] = err.max(err_fit);
    }
    out
}

fn bandai(stem: &str) -> JointMotion {
    let p = testdata::shared_path(format!("data/bandai-namco/dataset-1/data/{stem}.bvh"));
    import_bvh(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn cmu(trial: &str) -> JointMotion {
    let subject = trial.split('_').next().unwrap();
    let dir = testdata::shared_path(format!("data/cmu-asfamc/subjects/{subject}"));
    let asf = std::fs::read_to_string(dir.join(format!("{subject}.asf"))).unwrap();
    let amc = std::fs::read_to_string(dir.join(format!("{trial}.amc"))).unwrap();
    import_asf_amc(&asf, &amc).unwrap()
}

fn report(name: &str, frames: usize, e: [f32; 3]) {
    println!(
        "{name:<40} {frames:>5} frames: max error 20 fps {:.4} mm, 30 fps {:.4} mm, 60 fps {:.4} mm",
        e[0] * 1e3,
        e[1] * 1e3,
        e[2] * 1e3
    );
}

#[test]
fn a_bandai_namco_clip_round_trips_at_every_rate() {
    let stem = "dataset-1_dance-short_normal_001";
    let m = bandai(stem);
    report(stem, m.len(), round_trip(stem, &m, Some("bandai-dance-short")));
}

#[test]
fn a_cmu_trial_round_trips_at_every_rate() {
    let m = cmu("05_02");
    report("CMU 05_02 (dance, pirouette)", m.len(), round_trip("CMU 05_02", &m, Some("cmu-05_02")));
}

#[test]
fn every_dataset_1_clip_and_cmu_trial_round_trips_at_20_fps() {
    let dir = testdata::shared_path("data/bandai-namco/dataset-1/data");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bvh"))
        .collect();
    files.sort();
    assert!(!files.is_empty());
    let check = |name: &str, m: &JointMotion| {
        let bytes = export_glb(m, &GlbOptions::default()).unwrap();
        let (poses, _) = read_glb(&bytes).joint_positions();
        let e = worst(&poses, &fit_rigid(m).motion.poses);
        assert!(e < 1e-3, "{name}: {e} m from the fit");
        e
    };
    let mut worst_bandai = 0.0f32;
    for f in &files {
        let m = import_bvh(&std::fs::read_to_string(f).unwrap()).unwrap();
        worst_bandai = worst_bandai.max(check(&f.display().to_string(), &m));
    }
    let t = std::fs::read_to_string(testdata::shared_path("data/cmu-asfamc/descriptions.tsv")).unwrap();
    let mut worst_cmu = 0.0f32;
    let mut trials = 0;
    for l in t.lines().skip(1) {
        let trial = l.split('\t').next().unwrap();
        worst_cmu = worst_cmu.max(check(trial, &cmu(trial)));
        trials += 1;
    }
    println!(
        "20 fps: {} dataset-1 clips, max error {:.4} mm; {trials} CMU trials, max error {:.4} mm",
        files.len(),
        worst_bandai * 1e3,
        worst_cmu * 1e3
    );
}

fn rest_motion(frames: usize) -> JointMotion {
    let p = forward_kinematics(&[Quat::IDENTITY; NUM_JOINTS], [0.0, 0.95, 0.0], &target_offsets());
    JointMotion::new(20.0, vec![p; frames])
}

#[test]
fn bad_input_gets_typed_errors() {
    let opts = GlbOptions::default();
    assert!(matches!(
        export_glb(&JointMotion::new(20.0, vec![]), &opts),
        Err(MotionError::TooShort { frames: 0, min: 1 })
    ));
    let long = rest_motion(MAX_GLB_FRAMES + 1);
    let e = export_glb(&long, &opts).unwrap_err();
    assert!(matches!(e, MotionError::TooLong { frames, max } if frames == MAX_GLB_FRAMES + 1 && max == MAX_GLB_FRAMES));
    // The limit counts written frames: 12 001 frames at 20 fps are 36 001 at 60 fps.
    let e = export_glb(&rest_motion(12_001), &GlbOptions { fps: Some(60) }).unwrap_err();
    assert!(matches!(e, MotionError::TooLong { frames: 36_001, .. }), "{e}");
    assert!(export_glb(&rest_motion(12_001), &GlbOptions { fps: Some(30) }).is_ok());
    for fps in [0, 24, 25, 120] {
        let e = export_glb(&rest_motion(3), &GlbOptions { fps: Some(fps) }).unwrap_err();
        assert!(matches!(e, MotionError::Invalid { .. }) && e.to_string().contains("20, 30 or 60"), "{e}");
    }
    let mut nan = rest_motion(4);
    nan.poses[2][7][1] = f32::NAN;
    let e = export_glb(&nan, &opts).unwrap_err();
    assert!(e.to_string().contains("frame 2, joint left_ankle"), "{e}");
    let mut zero = rest_motion(4);
    zero.fps = 0.0;
    assert!(matches!(export_glb(&zero, &opts), Err(MotionError::Invalid { .. })));
    // One frame is a still pose: one key.
    let one = export_glb(&rest_motion(1), &GlbOptions { fps: Some(60) }).unwrap();
    let (poses, times) = read_glb(&one).joint_positions();
    assert_eq!((poses.len(), times), (1, vec![0.0]));
}
