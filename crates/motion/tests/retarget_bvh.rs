//! BVH import through the rig mapping: the tests write their own BVH fixtures, one per naming
//! vocabulary, in variants of unit, up axis, channel order (ZXY, XYZ, YZX), 3 or 6 channels per
//! joint, with and without End Sites, CRLF line ends and tabs. The motion in each file is a known
//! set of local rotations; the 22 imported joints must match forward kinematics of those rotations
//! (computed here, independently of the parser) within 1 mm. Real Bandai-Namco files must map as
//! the design's table says, and the import time of a 10,000-frame file is printed.

mod vocab;

use std::path::PathBuf;
use std::time::Instant;

use motion::io::bvh::{import_bvh, import_bvh_with_report};
use motion::quat::{add, lerp, scale, Quat, Vec3};
use motion::retarget::{Unit, UpAxis};
use motion::skeleton::{JOINT_NAMES, NUM_JOINTS};
use motion::{MotionError, Pose};
use vocab::*;

/// How a fixture file is written.
#[derive(Clone, Copy)]
struct Style {
    label: &'static str,
    /// Rotation channel order, as axis indices (Z, X, Y = [2, 0, 1]).
    order: [usize; 3],
    /// Position channels on every joint (equal to the OFFSET), not only the root.
    six_everywhere: bool,
    end_sites: bool,
    crlf: bool,
    tabs: bool,
}

const ZXY: [usize; 3] = [2, 0, 1];
const XYZ: [usize; 3] = [0, 1, 2];
const YZX: [usize; 3] = [1, 2, 0];

fn styles() -> Vec<Style> {
    let s = |label, order, six_everywhere, end_sites, crlf, tabs| Style {
        label,
        order,
        six_everywhere,
        end_sites,
        crlf,
        tabs,
    };
    vec![
        s("ZXY, 6+3 ch, End Sites", ZXY, false, true, false, false),
        s("XYZ, 6 ch all, tabs", XYZ, true, true, false, true),
        s("YZX, no End Sites, CRLF", YZX, false, false, true, false),
        s("ZXY, 6 ch all, CRLF+tabs", ZXY, true, false, true, true),
    ]
}

/// A small deterministic generator for test rotations.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

/// Euler angles (radians) of `q` for `R = R_a(α)·R_b(β)·R_c(γ)` with `(a, b, c)` an even
/// permutation of the axes (XYZ, YZX, ZXY). Checked by recomposition.
fn euler(q: Quat, order: [usize; 3]) -> [f32; 3] {
    let m = q.to_mat3();
    let [a, b, c] = order;
    let beta = m[a][c].clamp(-1.0, 1.0).asin();
    let alpha = (-m[b][c]).atan2(m[c][c]);
    let gamma = (-m[a][b]).atan2(m[a][a]);
    let ang = [alpha, beta, gamma];
    let back = compose(ang, order);
    assert!(back.dot(q).abs() > 1.0 - 1e-6, "Euler decomposition failed for {q:?} in order {order:?}");
    ang
}

fn compose(ang: [f32; 3], order: [usize; 3]) -> Quat {
    let mut q = Quat::IDENTITY;
    for k in 0..3 {
        let mut axis = [0.0; 3];
        axis[order[k]] = 1.0;
        q = q.mul(Quat::from_axis_angle(axis, ang[k]));
    }
    q
}

/// Rotation taking reference axes (Y up) to the variant's source axes (the inverse of the importer's).
fn source_axes(up: UpAxis) -> Quat {
    match up {
        UpAxis::PosY => Quat::IDENTITY,
        UpAxis::PosZ => Quat::from_axis_angle([1.0, 0.0, 0.0], std::f32::consts::FRAC_PI_2),
        UpAxis::PosX => Quat::from_axis_angle([0.0, 0.0, 1.0], -std::f32::consts::FRAC_PI_2),
        other => panic!("no fixture for {other:?}"),
    }
}

/// A fixture: BVH text plus the expected 22 joints (metres, Y up, world) per frame.
struct Fixture {
    text: String,
    expected: Vec<Pose>,
}

/// Write `voc` as a BVH file. Frame 0 is the rest (zero) pose; later frames apply random local
/// rotations (up to ±`amp` rad per axis) and a moving root.
/// What writing one joint of the hierarchy needs: the vocabulary, the children lists, the map into
/// the source axes, the rest offsets, the newline, the style and the root's rest position.
type JointCtx<'a> = (&'a Vocab, &'a [Vec<usize>], &'a dyn Fn(Vec3) -> Vec3, &'a [Vec3], &'a str, &'a Style, Vec3);

fn fixture(voc: &Vocab, v: &Variant, st: &Style, frames: usize, amp: f32, seed: u64) -> Fixture {
    fixture_holding(voc, v, st, frames, amp, seed, false)
}

/// [`fixture`], where `hold` keeps the joints that carry none of ours (twist segments, fingers,
/// props, helpers) at their rest rotation, as rigs whose in-between bones are not animated have them.
fn fixture_holding(voc: &Vocab, v: &Variant, st: &Style, frames: usize, amp: f32, seed: u64, hold: bool) -> Fixture {
    let n = voc.joints.len();
    let skel = skeleton_of(voc);
    let rest = zero_pose();
    let rest_pos: Vec<Vec3> = voc.joints.iter().map(|j| at(&rest, j.2)).collect();
    // Offsets in the reference frame (metres, Y up).
    let off: Vec<Vec3> = (0..n)
        .map(|i| match skel.parents[i] {
            Some(p) => motion::quat::sub(rest_pos[i], rest_pos[p]),
            None => [0.0; 3],
        })
        .collect();
    let children: Vec<Vec<usize>> = (0..n).map(|i| (0..n).filter(|&c| skel.parents[c] == Some(i)).collect()).collect();
    let root = (0..n).find(|&i| skel.parents[i].is_none()).unwrap();
    // File order: depth-first from the root.
    let mut order = Vec::new();
    fn dfs(i: usize, ch: &[Vec<usize>], out: &mut Vec<usize>) {
        out.push(i);
        for &c in &ch[i] {
            dfs(c, ch, out);
        }
    }
    dfs(root, &children, &mut order);
    assert_eq!(order.len(), n, "{}: skeleton is not one tree", voc.name);

    let a = source_axes(v.up);
    let f = v.per_metre;
    let to_src = |p: Vec3| scale(a.rotate(p), f);
    let nl = if st.crlf { "\r\n" } else { "\n" };
    let ind = |d: usize| if st.tabs { "\t".repeat(d) } else { "  ".repeat(d) };
    let rot_names = ["Xrotation", "Yrotation", "Zrotation"];
    let rot_ch = format!("{} {} {}", rot_names[st.order[0]], rot_names[st.order[1]], rot_names[st.order[2]]);
    let mut text = String::from("HIERARCHY");
    text.push_str(nl);
    fn write_joint(i: usize, d: usize, text: &mut String, ctx: &JointCtx) {
        let (voc, children, to_src, off, nl, st, root_pos) = ctx;
        let ind = |d: usize| if st.tabs { "\t".repeat(d) } else { "  ".repeat(d) };
        let o = if d == 0 { to_src(*root_pos) } else { to_src(off[i]) };
        let kw = if d == 0 { "ROOT" } else { "JOINT" };
        let rot_names = ["Xrotation", "Yrotation", "Zrotation"];
        let rot_ch = format!("{} {} {}", rot_names[st.order[0]], rot_names[st.order[1]], rot_names[st.order[2]]);
        let six = d == 0 || st.six_everywhere;
        text.push_str(&format!("{}{kw} {}{nl}{}{{{nl}", ind(d), voc.joints[i].0, ind(d)));
        text.push_str(&format!("{}OFFSET {:.6} {:.6} {:.6}{nl}", ind(d + 1), o[0], o[1], o[2]));
        if six {
            text.push_str(&format!("{}CHANNELS 6 Xposition Yposition Zposition {rot_ch}{nl}", ind(d + 1)));
        } else {
            text.push_str(&format!("{}CHANNELS 3 {rot_ch}{nl}", ind(d + 1)));
        }
        for &c in &children[i] {
            write_joint(c, d + 1, text, ctx);
        }
        if children[i].is_empty() && st.end_sites {
            text.push_str(&format!(
                "{}End Site{nl}{}{{{nl}{}OFFSET 0.0 {:.6} 0.0{nl}{}}}{nl}",
                ind(d + 1),
                ind(d + 1),
                ind(d + 2),
                to_src([0.0, 0.05, 0.0])[1],
                ind(d + 1)
            ));
        }
        text.push_str(&format!("{}}}{nl}", ind(d)));
    }
    let _ = (&ind, &rot_ch);
    let root_rest = world(v, rest_pos[root]);
    let ctx: JointCtx = (voc, &children, &to_src, &off, nl, st, root_rest);
    write_joint(root, 0, &mut text, &ctx);
    text.push_str(&format!("MOTION{nl}Frames: {frames}{nl}Frame Time: 0.05{nl}"));

    // Motion and the reference positions of the source joints.
    let mut rng = Lcg(seed);
    let mut expected = Vec::with_capacity(frames);
    let yaw = Quat::yaw(v.yaw);
    let sep = if st.tabs { "\t" } else { " " };
    for k in 0..frames {
        let (local, root_p): (Vec<Quat>, Vec3) = if k == 0 {
            (vec![Quat::IDENTITY; n], rest_pos[root])
        } else {
            let l = (0..n)
                .map(|i| {
                    let e = [rng.next() * amp, rng.next() * amp, rng.next() * amp];
                    let carries = matches!(voc.joints[i].2, At::J(_) | At::Floor(_));
                    if hold && !carries {
                        Quat::IDENTITY
                    } else {
                        compose(e, ZXY)
                    }
                })
                .collect();
            let t = k as f32 * 0.02;
            (l, add(rest_pos[root], [0.3 * t.sin(), 0.05 * (3.0 * t).sin(), 0.8 * t]))
        };
        // FK in world (metres, Y up): root rotation = yaw ⊗ local[root].
        let mut g = vec![Quat::IDENTITY; n];
        let mut p = vec![[0.0f32; 3]; n];
        for &i in &order {
            match skel.parents[i] {
                None => {
                    g[i] = yaw.mul(local[i]);
                    p[i] = world(v, root_p);
                }
                Some(q) => {
                    g[i] = g[q].mul(local[i]);
                    p[i] = add(p[q], g[q].rotate(off[i]));
                }
            }
        }
        // IK targets sit on the feet at rest but do not follow them: never the expected joint.
        let row_of = |at_: At| voc.joints.iter().position(|j| j.2 == at_ && !j.0.starts_with("ik_"));
        let pose: Pose = std::array::from_fn(|j| match voc.expected[j] {
            At::Lerp(x, y, t) => lerp(p[row_of(At::J(x)).unwrap()], p[row_of(At::J(y)).unwrap()], t),
            At::Ahead(a) => {
                toe_ahead(p[row_of(At::J(a)).unwrap()], p[row_of(At::J(1)).unwrap()], p[row_of(At::J(2)).unwrap()], a)
            }
            e => p[row_of(e).unwrap_or_else(|| panic!("{}: no source joint at {e:?}", voc.name))],
        });
        expected.push(pose);
        // Channel values in file order, source axes.
        let mut vals: Vec<String> = Vec::new();
        for &i in &order {
            let is_root = skel.parents[i].is_none();
            let (q_world, pos) = if is_root { (yaw.mul(local[i]), world(v, root_p)) } else { (local[i], off[i]) };
            let q_src = a.mul(q_world).mul(a.conj());
            if is_root || st.six_everywhere {
                let s = to_src(pos);
                vals.extend(s.iter().map(|x| format!("{x:.6}")));
            }
            let e = euler(q_src, st.order);
            vals.extend(e.iter().map(|x| format!("{:.6}", x.to_degrees())));
        }
        text.push_str(&vals.join(sep));
        text.push_str(nl);
    }
    Fixture { text, expected }
}

fn max_err(a: &[Pose], b: &[Pose]) -> f32 {
    a.iter().zip(b).map(|(x, y)| vocab::max_err(x, y)).fold(0.0, f32::max)
}

#[test]
fn bvh_fixtures_of_every_vocabulary_import_within_1mm() {
    let vars = variants();
    // Unit/axis variants paired with file styles so each vocabulary sees every style and several units.
    let picks: Vec<(usize, usize)> = vec![(1, 0), (0, 1), (2, 2), (3, 3), (5, 0), (6, 1)];
    let mut failures = Vec::new();
    println!("{:<46} {:<28} {:<26} {:>6} {:>10}", "vocabulary", "variant", "file style", "mapped", "max err");
    for voc in vocabularies() {
        for &(vi, si) in &picks {
            let v = vars[vi];
            let st = styles()[si];
            let fx = fixture(&voc, &v, &st, 12, 0.35, 7 + vi as u64 * 13 + si as u64);
            match import_bvh_with_report(&fx.text) {
                Ok((m, rep)) => {
                    let fix = if v.unit == Unit::Arbitrary { rep.units_per_metre / v.per_metre } else { 1.0 };
                    let got: Vec<Pose> = m.poses.iter().map(|p| std::array::from_fn(|j| scale(p[j], fix))).collect();
                    let err = if got.len() == fx.expected.len() { max_err(&got, &fx.expected) } else { f32::INFINITY };
                    println!("{:<46} {:<28} {:<26} {:>6} {:>8.3}mm", voc.name, v.label, st.label, "yes", err * 1000.0);
                    if err > 1e-3 {
                        failures.push(format!(
                            "{} / {} / {}: {} frames, max error {:.3} mm\n{rep}",
                            voc.name,
                            v.label,
                            st.label,
                            got.len(),
                            err * 1000.0
                        ));
                    }
                    if rep.unit != v.unit || rep.up_axis != v.up {
                        failures.push(format!(
                            "{} / {} / {}: detected {:?} {:?}",
                            voc.name, v.label, st.label, rep.unit, rep.up_axis
                        ));
                    }
                    for &(j, n) in &voc.names {
                        if rep.joints[j].source != n {
                            failures.push(format!(
                                "{} / {}: {} from {}, expected {n}",
                                voc.name, st.label, JOINT_NAMES[j], rep.joints[j].source
                            ));
                        }
                    }
                }
                Err(e) => {
                    println!("{:<46} {:<28} {:<26} {:>6}", voc.name, v.label, st.label, "NO");
                    failures.push(format!("{} / {} / {}: {e}", voc.name, v.label, st.label));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn a_non_humanoid_bvh_gets_a_mapping_error() {
    let text = "HIERARCHY\nROOT Base\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n  JOINT Arm1\n  {\n    OFFSET 0 30 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    JOINT Arm2\n    {\n      OFFSET 0 30 0\n      CHANNELS 3 Zrotation Xrotation Yrotation\n      End Site\n      {\n        OFFSET 0 10 0\n      }\n    }\n  }\n}\nMOTION\nFrames: 2\nFrame Time: 0.0333333\n0 0 0 0 0 0 0 0 0 0 0 0\n0 0 0 0 0 0 10 0 0 0 0 0\n";
    match import_bvh(text) {
        Err(MotionError::Mapping(m)) => assert!(m.contains("not a humanoid") && m.contains("ankle"), "{m}"),
        other => panic!("expected a mapping error, got {other:?}"),
    }
}

fn shared() -> PathBuf {
    testdata::shared()
}

#[test]
fn real_bandai_namco_files_map_as_the_design_table_says() {
    let dir = shared().join("data/bandai-namco/dataset-1/data");
    let files = [
        "dataset-1_walk_normal_001.bvh",
        "dataset-1_run_normal_001.bvh",
        "dataset-1_dash_normal_001.bvh",
        "dataset-1_walk-back_normal_001.bvh",
        "dataset-1_kick_normal_001.bvh",
        "dataset-1_bow_elderly_001.bvh",
    ];
    let table = [
        "Hips",
        "UpperLeg_L",
        "UpperLeg_R",
        "Spine",
        "LowerLeg_L",
        "LowerLeg_R",
        "interpolated (Spine, Chest, 0.500)",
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
    let mut seen = 0;
    for f in files {
        let path = dir.join(f);
        let Ok(text) = std::fs::read_to_string(&path) else {
            println!("skipped (absent): {}", path.display());
            continue;
        };
        seen += 1;
        let (m, rep) = import_bvh_with_report(&text).unwrap_or_else(|e| panic!("{f}: {e}"));
        for (j, row) in rep.joints.iter().enumerate() {
            assert_eq!(row.source, table[j], "{f}: {}", JOINT_NAMES[j]);
        }
        assert_eq!(rep.unit, Unit::Centimetre, "{f}");
        assert_eq!(rep.up_axis, UpAxis::PosY, "{f}");
        assert!((1.4..2.0).contains(&rep.height_m), "{f}: height {}", rep.height_m);
        assert!(!rep.skip_first_frame, "{f}");
        assert_eq!(rep.ignored, vec!["joint_Root".to_string()], "{f}");
        assert!(rep.warnings.is_empty(), "{f}: {:?}", rep.warnings);
        // Hips at about 0.9 m and toes near the floor in frame 0.
        let p0 = m.poses[0];
        assert!((0.75..1.05).contains(&p0[0][1]), "{f}: pelvis height {}", p0[0][1]);
        assert!(p0[10][1].min(p0[11][1]) < 0.15, "{f}: toes at {} / {}", p0[10][1], p0[11][1]);
        println!("{f}: {} frames at 20 fps, height {:.3} m", m.poses.len(), rep.height_m);
        if seen == 1 {
            println!("{rep}");
        }
    }
    assert!(seen > 0, "no Bandai-Namco files found in {}", dir.display());
}

#[test]
fn import_time_of_a_10000_frame_file() {
    // Mixamo with fingers and twist bones: the largest synthetic rig here.
    let voc = vocabularies().into_iter().find(|v| v.name == "Mixamo/HumanIK").unwrap();
    let mut v = variants()[1];
    v.label = "cm, Y up";
    let st = Style { label: "ZXY", order: ZXY, six_everywhere: false, end_sites: true, crlf: false, tabs: false };
    let fx = fixture(&voc, &v, &st, 10_000, 0.3, 99);
    let t0 = Instant::now();
    let (m, _rep) = import_bvh_with_report(&fx.text).unwrap();
    let dt = t0.elapsed();
    println!(
        "import of a 10,000-frame BVH ({} joints, {:.1} MB, 20 fps, no resampling): {:.1} ms",
        voc.joints.len(),
        fx.text.len() as f64 / 1e6,
        dt.as_secs_f64() * 1e3
    );
    assert_eq!(m.poses.len(), 10_000);
    assert!(max_err(&m.poses, &fx.expected) < 1e-3);
    let _ = NUM_JOINTS;
}

/// Export onto the user's rig (`motion::io::bvh_rig`): every vocabulary's fixture, imported,
/// written back on its own rig and imported again, gives the imported joints back (within 1 mm);
/// an edit (elbows and knees bent, an arm raised: poses no frame of the file holds) comes back
/// within 1 cm. Files are written at the rig's own rate (20 fps) and at 60 fps.
#[test]
fn every_vocabulary_written_on_its_own_rig_comes_back() {
    rig_round_trips(true, 1e-3, 1e-2);
}

/// The same with every joint of the file animated, the in-between bones too (twist segments
/// swung off their bone, CMU's hip joints and lower back, fingers): those joints are not ours, so
/// the export holds them at the reference pose or re-aims them at their one driven descendant,
/// which cannot always restore a bone whose in-between joint bent it. The figures are printed.
#[test]
fn rigs_whose_in_between_bones_move_come_back_within_5cm() {
    rig_round_trips(false, 5e-2, 5e-2);
}

fn rig_round_trips(hold: bool, tol_same: f32, tol_edit: f32) {
    use motion::io::bvh::parse_bvh;
    use motion::io::bvh_rig::{export_on_rig, RigOptions};
    use motion::JointMotion;
    let vars = variants();
    let picks: Vec<(usize, usize)> = vec![(1, 0), (0, 1), (2, 2), (3, 3), (5, 0), (6, 1)];
    let mut failures = Vec::new();
    let mut worst = (0.0f32, 0.0f32);
    println!(
        "{:<46} {:<28} {:<26} {:>10} {:>10} {:>7}",
        "vocabulary", "variant", "file style", "same", "edited", "driven"
    );
    for voc in vocabularies() {
        for &(vi, si) in &picks {
            let (v, st) = (vars[vi], styles()[si]);
            let fx = fixture_holding(&voc, &v, &st, 12, 0.35, 11 + vi as u64 * 7 + si as u64, hold);
            let rig = parse_bvh(&fx.text).unwrap();
            let (m, rep) = import_bvh_with_report(&fx.text).unwrap();
            // A toe the rig lacks is estimated from the ankle and hips on import, not driven.
            let estimated: Vec<usize> =
                (0..NUM_JOINTS).filter(|&j| rep.joints[j].source.starts_with("ahead of")).collect();
            // The edit: forearms, shins and the left upper arm turned about their joints (bone
            // lengths and the rest of the body kept; poses no frame of the file holds).
            let edited: Vec<Pose> = m
                .poses
                .iter()
                .map(|p| {
                    let mut p = *p;
                    for (j, a) in [(18, 0.5f32), (19, -0.4), (4, -0.3), (5, 0.25), (16, 0.6)] {
                        let q = Quat::from_axis_angle([1.0, 0.0, 0.0], a);
                        for d in 0..NUM_JOINTS {
                            let mut k = d;
                            while k != 0 && k != j {
                                k = motion::skeleton::PARENTS[k];
                            }
                            if k == j && d != j {
                                p[d] = add(p[j], q.rotate(motion::quat::sub(p[d], p[j])));
                            }
                        }
                    }
                    p
                })
                .collect();
            let edit = JointMotion::new(m.fps, edited);
            let mut errs = [0.0f32; 2];
            let mut driven = 0;
            for (k, (motion, fps)) in [(&m, None), (&edit, Some(60.0))].into_iter().enumerate() {
                let out = match export_on_rig(motion, &rig, &RigOptions { fps }) {
                    Ok(o) => o,
                    Err(e) => {
                        failures.push(format!("{} / {} / {}: {e}", voc.name, v.label, st.label));
                        continue;
                    }
                };
                driven = out.report.driven.len();
                let back =
                    import_bvh(&out.text).unwrap_or_else(|e| panic!("{}: re-import: {e}\n{}", voc.name, out.text));
                errs[k] = if back.poses.len() == motion.poses.len() {
                    let keep = |p: &Pose| -> Pose {
                        std::array::from_fn(|j| if estimated.contains(&j) { [0.0; 3] } else { p[j] })
                    };
                    let (b2, m2): (Vec<Pose>, Vec<Pose>) =
                        back.poses.iter().zip(&motion.poses).map(|(a, b)| (keep(a), keep(b))).unzip();
                    let e = max_err(&b2, &m2);
                    if e > 1e-3 {
                        let per: Vec<String> = (0..NUM_JOINTS)
                            .map(|j| {
                                let w = back
                                    .poses
                                    .iter()
                                    .zip(&motion.poses)
                                    .map(|(a, b)| motion::quat::norm(motion::quat::sub(a[j], b[j])))
                                    .fold(0.0f32, f32::max);
                                (j, w)
                            })
                            .filter(|(_, w)| *w > 1e-3)
                            .map(|(j, w)| format!("{} {:.1}", JOINT_NAMES[j], w * 1e3))
                            .collect();
                        println!("    {k}: {}", per.join(", "));
                    }
                    e
                } else {
                    failures.push(format!(
                        "{} / {}: {} frames written back as {}",
                        voc.name,
                        v.label,
                        motion.poses.len(),
                        back.poses.len()
                    ));
                    f32::INFINITY
                };
            }
            println!(
                "{:<46} {:<28} {:<26} {:>8.3}mm {:>8.3}mm {:>7}",
                voc.name,
                v.label,
                st.label,
                errs[0] * 1e3,
                errs[1] * 1e3,
                driven
            );
            worst = (worst.0.max(errs[0]), worst.1.max(errs[1]));
            if errs[0] > tol_same || errs[1] > tol_edit {
                failures.push(format!(
                    "{} / {} / {}: back {:.3} mm, edited {:.3} mm",
                    voc.name,
                    v.label,
                    st.label,
                    errs[0] * 1e3,
                    errs[1] * 1e3
                ));
            }
        }
    }
    println!("worst: {:.3} mm (the rig's own motion), {:.3} mm (edited)", worst.0 * 1e3, worst.1 * 1e3);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
