//! Rig families that used to fail on the way in (issue 16, item 0), as BVH fixtures generated
//! here from a real Bandai-Namco clip's motion, so the poses are realistic:
//! - Reallusion Character Creator: `CC_Base_BoneRoot` → `CC_Base_Hip`, a `CC_Base_Pelvis` that
//!   carries the legs beside `CC_Base_Waist` that carries the spine, `NeckTwist` neck bones, twist,
//!   share, finger and face bones, and bone-local rest axes (the all-zero pose has the legs
//!   pointing up); with and without a rest-pose reference frame 0;
//! - Daz (Genesis 2 style, `hip` → `pelvis` → `lThigh`, `lShldr`), no toe joints: `lFoot` ends in
//!   an End Site at the toe;
//! - classic Biovision (`LeftHip`, `LeftKnee`, `LeftAnkle`), no toe joints, with and without the
//!   ankle's End Site.
//!
//! Every fixture reproduces the clip's world positions of its joints exactly, so its import must
//! match the import of the original clip within 1 mm (toes from End Sites included); toes
//! estimated without an End Site are measured against the clip's real toes.

use std::path::PathBuf;

use motion::io::bvh::{bvh_to_motion, bvh_to_motion_with, import_bvh_with_report, parse_bvh, Bvh, FirstFrame};
use motion::quat::{add, norm, scale, sub, Quat, Vec3};
use motion::retarget::{map_skeleton_frames, Decided};
use motion::skeleton::{JOINT_NAMES, NUM_JOINTS};
use motion::{JointMotion, Pose};

fn shared() -> PathBuf {
    std::env::var_os("MOTIONLAB_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared")))
}

/// A real clip, or `None` (the test says so) where the shared data is absent.
fn clip(name: &str) -> Option<(String, Bvh)> {
    let path = shared().join("data/bandai-namco/dataset-1/data").join(name);
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            let b = parse_bvh(&text).unwrap();
            Some((text, b))
        }
        Err(_) => {
            eprintln!("SKIPPED: {} is absent", path.display());
            None
        }
    }
}

/// World rotations and positions of every joint of `b` in every frame.
fn world(b: &Bvh) -> Vec<(Vec<Quat>, Vec<Vec3>)> {
    (0..b.frames)
        .map(|f| {
            let (r, t) = b.local_transforms(f);
            let mut w: Vec<Quat> = Vec::with_capacity(r.len());
            let mut p: Vec<Vec3> = Vec::with_capacity(r.len());
            for (i, j) in b.joints.iter().enumerate() {
                match j.parent {
                    None => {
                        w.push(r[i]);
                        p.push(t[i]);
                    }
                    Some(q) => {
                        p.push(add(p[q], w[q].rotate(t[i])));
                        w.push(w[q].mul(r[i]).normalized());
                    }
                }
            }
            (w, p)
        })
        .collect()
}

/// One joint of a generated rig: it moves rigidly with source joint `src` (at `e` in that
/// joint's frame); `bind` is its world orientation in the clip's first frame (identity = the
/// source's axes; a leg joint's 180° makes the all-zero pose have the legs up); `site`: an End
/// Site at source joint `site.0` plus `site.1` (in that joint's frame).
struct Spec {
    name: String,
    parent: Option<usize>,
    src: usize,
    e: Vec3,
    bind: Quat,
    site: Option<(usize, Vec3)>,
}

/// Euler angles (radians) of `q` for `R = Rz(α)·Rx(β)·Ry(γ)`, in f64, gimbal lock included.
fn euler_zxy(q: Quat) -> [f64; 3] {
    let (w, x, y, z) = (q.w as f64, q.x as f64, q.y as f64, q.z as f64);
    let n = (w * w + x * x + y * y + z * z).sqrt();
    let (w, x, y, z) = (w / n, x / n, y / n, z / n);
    let m = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ];
    let beta = m[2][1].clamp(-1.0, 1.0).asin();
    if beta.cos() < 1e-7 {
        // Rz(α)·Rx(±90°): the first column is Rz(α)·X.
        return [m[1][0].atan2(m[0][0]), beta, 0.0];
    }
    [(-m[0][1]).atan2(m[1][1]), beta, (-m[2][0]).atan2(m[2][2])]
}

/// Writes a BVH of the rig `spec` that follows `b`'s motion exactly. Joints whose offset from
/// their parent changes over the clip get position channels. With `rest_frame`, a reference
/// frame 0 is prepended: every channel zero (the rig's rest pose, at the origin).
fn write_rig(b: &Bvh, spec: &[Spec], rest_frame: bool) -> String {
    let wp = world(b);
    let n = spec.len();
    let src_world = |f: usize, k: usize| -> (Quat, Vec3) {
        let (w, p) = &wp[f];
        let s = spec[k].src;
        (w[s], add(p[s], w[s].rotate(spec[k].e)))
    };
    // C_k: the constant rotation from the source joint's frame to the new joint's frame.
    let c: Vec<Quat> = (0..n).map(|k| src_world(0, k).0.inv().mul(spec[k].bind).normalized()).collect();
    let new_world = |f: usize, k: usize| -> (Quat, Vec3) {
        let (w, p) = src_world(f, k);
        (w.mul(c[k]).normalized(), p)
    };
    let local_offset = |f: usize, k: usize| -> Vec3 {
        let par = spec[k].parent.unwrap();
        let (wp_, pp) = new_world(f, par);
        wp_.inv().rotate(sub(new_world(f, k).1, pp))
    };
    let six: Vec<bool> = (0..n)
        .map(|k| {
            spec[k].parent.is_none() || {
                let o0 = local_offset(0, k);
                (0..b.frames).any(|f| norm(sub(local_offset(f, k), o0)) > 1e-3)
            }
        })
        .collect();
    let children: Vec<Vec<usize>> = (0..n).map(|i| (0..n).filter(|&k| spec[k].parent == Some(i)).collect()).collect();
    let mut order = Vec::new();
    let mut text = String::from("HIERARCHY\n");
    #[allow(clippy::too_many_arguments)]
    fn emit(
        k: usize,
        d: usize,
        spec: &[Spec],
        ch: &[Vec<usize>],
        six: &[bool],
        off: &dyn Fn(usize) -> Vec3,
        site: &dyn Fn(usize) -> Option<Vec3>,
        text: &mut String,
        order: &mut Vec<usize>,
    ) {
        let ind = "  ".repeat(d);
        let kw = if d == 0 { "ROOT" } else { "JOINT" };
        text.push_str(&format!("{ind}{kw} {}\n{ind}{{\n", spec[k].name));
        let o = if d == 0 { [0.0; 3] } else { off(k) };
        text.push_str(&format!("{ind}  OFFSET {:.6} {:.6} {:.6}\n", o[0], o[1], o[2]));
        if six[k] {
            text.push_str(&format!("{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"));
        } else {
            text.push_str(&format!("{ind}  CHANNELS 3 Zrotation Xrotation Yrotation\n"));
        }
        order.push(k);
        for &c in &ch[k] {
            emit(c, d + 1, spec, ch, six, off, site, text, order);
        }
        if let Some(s) = site(k) {
            text.push_str(&format!(
                "{ind}  End Site\n{ind}  {{\n{ind}    OFFSET {:.6} {:.6} {:.6}\n{ind}  }}\n",
                s[0], s[1], s[2]
            ));
        }
        text.push_str(&format!("{ind}}}\n"));
    }
    let site = |k: usize| -> Option<Vec3> {
        let (s, e) = spec[k].site?;
        let (w, p) = &wp[0];
        let at = add(p[s], w[s].rotate(e));
        let (wk, pk) = new_world(0, k);
        Some(wk.inv().rotate(sub(at, pk)))
    };
    let off0 = |k: usize| local_offset(0, k);
    let root = (0..n).find(|&k| spec[k].parent.is_none()).unwrap();
    emit(root, 0, spec, &children, &six, &off0, &site, &mut text, &mut order);
    let frames = b.frames + usize::from(rest_frame);
    text.push_str(&format!("MOTION\nFrames: {frames}\nFrame Time: {:.7}\n", b.frame_time));
    if rest_frame {
        let vals: Vec<String> = order
            .iter()
            .flat_map(|&k| {
                let mut v = Vec::new();
                if six[k] {
                    let o = if spec[k].parent.is_none() { [0.0; 3] } else { off0(k) };
                    v.extend(o.iter().map(|x| format!("{x:.6}")));
                }
                v.extend(["0", "0", "0"].map(String::from));
                v
            })
            .collect();
        text.push_str(&vals.join(" "));
        text.push('\n');
    }
    for f in 0..b.frames {
        let mut vals: Vec<String> = Vec::new();
        for &k in &order {
            let (wk, pk) = new_world(f, k);
            let (local, pos) = match spec[k].parent {
                None => (wk, pk),
                Some(par) => (new_world(f, par).0.inv().mul(wk), local_offset(f, k)),
            };
            if six[k] {
                vals.extend(pos.iter().map(|x| format!("{x:.6}")));
            }
            vals.extend(euler_zxy(local.normalized()).iter().map(|a| format!("{:.7}", a.to_degrees())));
        }
        text.push_str(&vals.join(" "));
        text.push('\n');
    }
    text
}

/// Builds specs from rows `(name, parent name, source joint, e, bind, End Site)`.
struct Builder<'a> {
    b: &'a Bvh,
    spec: Vec<Spec>,
}

impl<'a> Builder<'a> {
    fn idx(&self, bn: &str) -> usize {
        self.b.joint_index(bn).unwrap_or_else(|| panic!("no joint {bn} in the clip"))
    }
    /// The clip's rest offset of `child` (in its parent's frame), times `t`.
    fn part(&self, child: &str, t: f32) -> Vec3 {
        scale(self.b.joints[self.idx(child)].offset, t)
    }
    fn add(&mut self, name: &str, parent: &str, src: &str, e: Vec3, bind: Quat, site: Option<(&str, Vec3)>) {
        let parent = if parent.is_empty() {
            None
        } else {
            Some(self.spec.iter().position(|s| s.name == parent).unwrap_or_else(|| panic!("parent {parent}")))
        };
        let src = self.idx(src);
        let site = site.map(|(s, e)| (self.idx(s), e));
        self.spec.push(Spec { name: name.to_string(), parent, src, e, bind, site });
    }
}

const Z0: Vec3 = [0.0; 3];

fn rz(deg: f32) -> Quat {
    Quat::from_axis_angle([0.0, 0.0, 1.0], deg.to_radians())
}
fn rx(deg: f32) -> Quat {
    Quat::from_axis_angle([1.0, 0.0, 0.0], deg.to_radians())
}

/// Reallusion Character Creator 3/4 naming and structure, bone-local axes.
fn cc_rig(b: &Bvh) -> Vec<Spec> {
    let mut r = Builder { b, spec: Vec::new() };
    let i = Quat::IDENTITY;
    let legs_up = rz(180.0);
    r.add("CC_Base_BoneRoot", "", "joint_Root", Z0, i, None);
    r.add("CC_Base_Hip", "CC_Base_BoneRoot", "Hips", Z0, rx(90.0), None);
    r.add("CC_Base_Pelvis", "CC_Base_Hip", "Hips", Z0, legs_up, None);
    for (s, bs) in [("L", "L"), ("R", "R")] {
        let n = |x: &str| format!("CC_Base_{s}_{x}");
        let bn = |x: &str| format!("{x}_{bs}");
        r.add(&n("Thigh"), "CC_Base_Pelvis", &bn("UpperLeg"), Z0, legs_up, None);
        let half = r.part(&bn("LowerLeg"), 0.5);
        r.add(&n("ThighTwist01"), &n("Thigh"), &bn("UpperLeg"), half, legs_up, None);
        r.add(&n("Calf"), &n("Thigh"), &bn("LowerLeg"), Z0, legs_up, None);
        let half = r.part(&bn("Foot"), 0.5);
        r.add(&n("CalfTwist01"), &n("Calf"), &bn("LowerLeg"), half, legs_up, None);
        r.add(&n("KneeShareBone"), &n("Calf"), &bn("LowerLeg"), Z0, legs_up, None);
        r.add(&n("Foot"), &n("Calf"), &bn("Foot"), Z0, legs_up, None);
        let toe_tip = r.part(&bn("Toes"), 0.5);
        r.add(&n("ToeBase"), &n("Foot"), &bn("Toes"), Z0, legs_up, Some((&bn("Toes"), toe_tip)));
        r.add(&n("BigToe1"), &n("ToeBase"), &bn("Toes"), [0.0, 0.0, 2.0], legs_up, None);
    }
    r.add("CC_Base_Waist", "CC_Base_Hip", "Spine", Z0, rx(90.0), None);
    let half = r.part("Chest", 0.5);
    r.add("CC_Base_Spine01", "CC_Base_Waist", "Spine", half, rx(90.0), None);
    r.add("CC_Base_Spine02", "CC_Base_Spine01", "Chest", Z0, rx(90.0), None);
    r.add("CC_Base_NeckTwist01", "CC_Base_Spine02", "Neck", Z0, rx(90.0), None);
    let half = r.part("Head", 0.5);
    r.add("CC_Base_NeckTwist02", "CC_Base_NeckTwist01", "Neck", half, rx(90.0), None);
    r.add("CC_Base_Head", "CC_Base_NeckTwist02", "Head", Z0, rx(90.0), Some(("Head", [10.0, 0.0, 0.0])));
    r.add("CC_Base_FacialBone", "CC_Base_Head", "Head", [4.0, 0.0, 6.0], i, None);
    r.add("CC_Base_JawRoot", "CC_Base_FacialBone", "Head", [2.0, 0.0, 7.0], i, None);
    r.add("CC_Base_L_Eye", "CC_Base_FacialBone", "Head", [6.0, 3.0, 8.0], i, None);
    r.add("CC_Base_R_Eye", "CC_Base_FacialBone", "Head", [6.0, -3.0, 8.0], i, None);
    for (s, bs, bind) in [("L", "L", rx(-90.0)), ("R", "R", rx(90.0).mul(rz(180.0)))] {
        let n = |x: &str| format!("CC_Base_{s}_{x}");
        let bn = |x: &str| format!("{x}_{bs}");
        r.add(&n("RibsTwist"), "CC_Base_Spine02", "Chest", [2.0, if s == "L" { 8.0 } else { -8.0 }, 5.0], bind, None);
        r.add(&n("Breast"), "CC_Base_Spine02", "Chest", [3.0, if s == "L" { 9.0 } else { -9.0 }, 10.0], bind, None);
        r.add(&n("Clavicle"), "CC_Base_Spine02", &bn("Shoulder"), Z0, bind, None);
        r.add(&n("Upperarm"), &n("Clavicle"), &bn("UpperArm"), Z0, bind, None);
        let half = r.part(&bn("LowerArm"), 0.5);
        r.add(&n("UpperarmTwist01"), &n("Upperarm"), &bn("UpperArm"), half, bind, None);
        r.add(&n("Forearm"), &n("Upperarm"), &bn("LowerArm"), Z0, bind, None);
        let half = r.part(&bn("Hand"), 0.5);
        r.add(&n("ForearmTwist01"), &n("Forearm"), &bn("LowerArm"), half, bind, None);
        r.add(&n("ElbowShareBone"), &n("Forearm"), &bn("LowerArm"), Z0, bind, None);
        r.add(&n("Hand"), &n("Forearm"), &bn("Hand"), Z0, bind, None);
        let f = r.part(&bn("Hand"), 0.4);
        r.add(&n("Index1"), &n("Hand"), &bn("Hand"), f, bind, None);
        r.add(&n("Index2"), &n("Index1"), &bn("Hand"), scale(f, 1.4), bind, Some((&bn("Hand"), scale(f, 1.7))));
        r.add(&n("Thumb1"), &n("Hand"), &bn("Hand"), [2.0, 0.0, 2.0], bind, None);
    }
    r.spec
}

/// Daz Genesis 2 style: `hip` root, `pelvis` carrying the thighs, `abdomen`/`abdomen2`/`chest`,
/// `lShldr` upper arms, `lFoot` ending in an End Site where the toe is.
fn daz_rig(b: &Bvh) -> Vec<Spec> {
    let mut r = Builder { b, spec: Vec::new() };
    let i = Quat::IDENTITY;
    r.add("hip", "", "Hips", Z0, i, None);
    r.add("pelvis", "hip", "Hips", Z0, i, None);
    for (s, bs) in [("l", "L"), ("r", "R")] {
        let bn = |x: &str| format!("{x}_{bs}");
        r.add(&format!("{s}Thigh"), "pelvis", &bn("UpperLeg"), Z0, i, None);
        r.add(&format!("{s}Shin"), &format!("{s}Thigh"), &bn("LowerLeg"), Z0, i, None);
        r.add(&format!("{s}Foot"), &format!("{s}Shin"), &bn("Foot"), Z0, i, Some((&bn("Toes"), Z0)));
    }
    r.add("abdomen", "hip", "Spine", Z0, i, None);
    let half = r.part("Chest", 0.5);
    r.add("abdomen2", "abdomen", "Spine", half, i, None);
    r.add("chest", "abdomen2", "Chest", Z0, i, None);
    r.add("neck", "chest", "Neck", Z0, i, None);
    r.add("head", "neck", "Head", Z0, i, Some(("Head", [10.0, 0.0, 0.0])));
    for (s, bs) in [("l", "L"), ("r", "R")] {
        let bn = |x: &str| format!("{x}_{bs}");
        r.add(&format!("{s}Collar"), "chest", &bn("Shoulder"), Z0, i, None);
        r.add(&format!("{s}Shldr"), &format!("{s}Collar"), &bn("UpperArm"), Z0, i, None);
        r.add(&format!("{s}ForeArm"), &format!("{s}Shldr"), &bn("LowerArm"), Z0, i, None);
        let tip = r.part(&bn("Hand"), 0.8);
        r.add(&format!("{s}Hand"), &format!("{s}ForeArm"), &bn("Hand"), Z0, i, Some((&bn("Hand"), tip)));
    }
    r.spec
}

/// Classic Biovision: `Hips`, `Chest`, `LeftHip`/`LeftKnee`/`LeftAnkle`, `LeftCollar`,
/// `LeftShoulder` (upper arm), `LeftElbow`, `LeftWrist`; the ankle ends in an End Site at the toe
/// (`toe_sites`) or in nothing.
fn biovision_rig(b: &Bvh, toe_sites: bool) -> Vec<Spec> {
    let mut r = Builder { b, spec: Vec::new() };
    let i = Quat::IDENTITY;
    r.add("Hips", "", "Hips", Z0, i, None);
    for (s, bs) in [("Left", "L"), ("Right", "R")] {
        let bn = |x: &str| format!("{x}_{bs}");
        r.add(&format!("{s}Hip"), "Hips", &bn("UpperLeg"), Z0, i, None);
        r.add(&format!("{s}Knee"), &format!("{s}Hip"), &bn("LowerLeg"), Z0, i, None);
        let site = if toe_sites { Some((bn("Toes"), Z0)) } else { None };
        r.add(
            &format!("{s}Ankle"),
            &format!("{s}Knee"),
            &bn("Foot"),
            Z0,
            i,
            site.as_ref().map(|(a, e)| (a.as_str(), *e)),
        );
    }
    r.add("Chest", "Hips", "Chest", Z0, i, None);
    r.add("Neck", "Chest", "Neck", Z0, i, None);
    r.add("Head", "Neck", "Head", Z0, i, Some(("Head", [10.0, 0.0, 0.0])));
    for (s, bs) in [("Left", "L"), ("Right", "R")] {
        let bn = |x: &str| format!("{x}_{bs}");
        r.add(&format!("{s}Collar"), "Chest", &bn("Shoulder"), Z0, i, None);
        r.add(&format!("{s}Shoulder"), &format!("{s}Collar"), &bn("UpperArm"), Z0, i, None);
        r.add(&format!("{s}Elbow"), &format!("{s}Shoulder"), &bn("LowerArm"), Z0, i, None);
        let tip = r.part(&bn("Hand"), 0.8);
        r.add(&format!("{s}Wrist"), &format!("{s}Elbow"), &bn("Hand"), Z0, i, Some((&bn("Hand"), tip)));
    }
    r.spec
}

/// Largest joint distance per joint between two motions of equal length, metres.
fn per_joint_max(a: &JointMotion, b: &JointMotion) -> [f32; NUM_JOINTS] {
    assert_eq!(a.len(), b.len(), "frame counts differ");
    let mut m = [0.0f32; NUM_JOINTS];
    for (p, q) in a.poses.iter().zip(&b.poses) {
        for j in 0..NUM_JOINTS {
            m[j] = m[j].max(norm(sub(p[j], q[j])));
        }
    }
    m
}

/// [`per_joint_max`] over every `step`-th frame only.
fn per_joint_max_every(a: &JointMotion, b: &JointMotion, step: usize) -> [f32; NUM_JOINTS] {
    assert_eq!(a.len(), b.len(), "frame counts differ");
    let mut m = [0.0f32; NUM_JOINTS];
    for (p, q) in a.poses.iter().zip(&b.poses).step_by(step) {
        for j in 0..NUM_JOINTS {
            m[j] = m[j].max(norm(sub(p[j], q[j])));
        }
    }
    m
}

/// Saves a generated fixture where `motionlab inspect` can be pointed at it.
fn save(name: &str, text: &str) {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("rig-fixtures");
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join(name);
    if std::fs::write(&path, text).is_ok() {
        println!("fixture written: {}", path.display());
    }
}

const CLIPS: [&str; 3] =
    ["dataset-1_walk_normal_001.bvh", "dataset-1_kick_normal_001.bvh", "dataset-1_dance-short_normal_001.bvh"];

#[test]
fn character_creator_rigs_map_by_names_and_match_the_clip() {
    for name in CLIPS {
        let Some((text, b)) = clip(name) else {
            continue;
        };
        let (reference, _) = import_bvh_with_report(&text).unwrap();
        let spec = cc_rig(&b);
        for rest_frame in [false, true] {
            let fx = write_rig(&b, &spec, rest_frame);
            if name == CLIPS[0] {
                save(if rest_frame { "cc_rest_frame0.bvh" } else { "cc.bvh" }, &fx);
            }
            let parsed = parse_bvh(&fx).unwrap();
            // Bone-local rest axes: in the all-zero pose the legs point up.
            let zero = parsed.forward_kinematics(
                &vec![Quat::IDENTITY; parsed.joints.len()],
                &parsed.joints.iter().map(|j| j.offset).collect::<Vec<_>>(),
            );
            let (hip, foot) =
                (parsed.joint_index("CC_Base_Hip").unwrap(), parsed.joint_index("CC_Base_L_Foot").unwrap());
            assert!(zero[foot][1] > zero[hip][1] + 50.0, "{name}: the fixture's zero pose should have the legs up");
            let (m, map) = bvh_to_motion(&parsed).unwrap_or_else(|e| panic!("{name} (rest frame {rest_frame}): {e}"));
            let rep = map.report();
            let err = per_joint_max(&m, &reference);
            let worst = err.iter().cloned().fold(0.0, f32::max);
            println!(
                "CC from {name}, rest frame 0: {rest_frame}: {} frames, max joint error vs the clip {:.4} mm",
                m.len(),
                worst * 1000.0
            );
            assert!(worst < 1e-3, "{name}: {err:?}\n{rep}");
            let expect = [
                "CC_Base_Hip",
                "CC_Base_L_Thigh",
                "CC_Base_R_Thigh",
                "CC_Base_Waist",
                "CC_Base_L_Calf",
                "CC_Base_R_Calf",
                "CC_Base_Spine01",
                "CC_Base_L_Foot",
                "CC_Base_R_Foot",
                "CC_Base_Spine02",
                "CC_Base_L_ToeBase",
                "CC_Base_R_ToeBase",
                "CC_Base_NeckTwist01",
                "CC_Base_L_Clavicle",
                "CC_Base_R_Clavicle",
                "CC_Base_Head",
                "CC_Base_L_Upperarm",
                "CC_Base_R_Upperarm",
                "CC_Base_L_Forearm",
                "CC_Base_R_Forearm",
                "CC_Base_L_Hand",
                "CC_Base_R_Hand",
            ];
            for (j, row) in rep.joints.iter().enumerate() {
                assert_eq!(row.source, expect[j], "{name}: {}\n{rep}", JOINT_NAMES[j]);
                assert!(!row.rule.is_empty(), "{}", JOINT_NAMES[j]);
            }
            assert!(rep.joints[0].rule.contains("CC_Base_Pelvis carries only the legs"), "{}", rep.joints[0].rule);
            assert_eq!(rep.up_axis, motion::retarget::UpAxis::PosY);
            assert_eq!(rep.unit, motion::retarget::Unit::Centimetre);
            assert!(
                rep.ignored.iter().any(|n| n == "CC_Base_Pelvis")
                    && rep.ignored.iter().any(|n| n == "CC_Base_L_ThighTwist01")
            );
            assert!(rep.warnings.is_empty(), "{:?}", rep.warnings);
            if rest_frame {
                assert!(rep.skip_first_frame && rep.first_frame.starts_with("skipped: a reference frame"), "{rep}");
                assert_eq!(rep.geometry_frame, 1);
            } else {
                assert!(!rep.skip_first_frame && rep.first_frame.starts_with("kept"), "{rep}");
                assert_eq!(rep.geometry_frame, 0);
            }
            if name == CLIPS[0] && rest_frame {
                println!("{rep}");
            }
        }
    }
}

#[test]
fn the_zero_pose_of_a_bone_local_rig_does_not_decide_geometry() {
    let Some((_, b)) = clip(CLIPS[0]) else { return };
    let parsed = parse_bvh(&write_rig(&b, &cc_rig(&b), true)).unwrap();
    // Frame 0 kept on purpose: its all-zero pose (legs up) is no upright humanoid, so a real
    // frame decides the geometry, with a warning saying so.
    let (skel, sites) = parsed.source_skeleton_with_end_sites();
    let (f0, f5) = (parsed.positions_with_end_sites(0), parsed.positions_with_end_sites(5));
    let map = map_skeleton_frames(&skel, &sites, &[(0, &f0), (5, &f5)]).unwrap();
    let rep = map.report();
    assert_eq!(rep.geometry_frame, 5);
    assert!(
        rep.warnings[0].contains("frame 0 is not an upright humanoid pose") && rep.warnings[0].contains("from frame 5"),
        "{:?}",
        rep.warnings
    );
    assert_eq!(rep.up_axis, motion::retarget::UpAxis::PosY);
    // The zero pose alone is refused with a typed error.
    assert!(matches!(map_skeleton_frames(&skel, &sites, &[(0, &f0)]), Err(motion::MotionError::Mapping(_))));
    // Kept explicitly, frame 0 is imported as it is (the report says so).
    let (m, map) = bvh_to_motion_with(&parsed, FirstFrame::Keep).unwrap();
    assert_eq!(map.report().first_frame, "kept (asked for)");
    assert!(!m.is_empty());
}

#[test]
fn a_foot_end_site_is_the_toe() {
    for name in CLIPS {
        let Some((text, b)) = clip(name) else {
            continue;
        };
        let (reference, _) = import_bvh_with_report(&text).unwrap();
        for (label, spec) in [("Daz", daz_rig(&b)), ("Biovision", biovision_rig(&b, true))] {
            let fx = write_rig(&b, &spec, false);
            if name == CLIPS[0] {
                save(&format!("{}_foot_end_site.bvh", label.to_lowercase()), &fx);
            }
            let (m, rep) = import_bvh_with_report(&fx).unwrap_or_else(|e| panic!("{label} from {name}: {e}"));
            // Biovision's Chest hangs on Hips (the clip has Spine between): the 30 → 20 fps
            // resampling slerps local rotations, so frames between two source frames differ
            // slightly (up to ~1 mm); output frame 2k is source frame 3k exactly.
            let err = if label == "Biovision" {
                per_joint_max_every(&m, &reference, 2)
            } else {
                per_joint_max(&m, &reference)
            };
            // Biovision has one chest joint: its spine1/spine2 are interpolated, not the clip's.
            let compared: Vec<usize> = (0..NUM_JOINTS).filter(|&j| label == "Daz" || !matches!(j, 3 | 6)).collect();
            let worst = compared.iter().map(|&j| err[j]).fold(0.0, f32::max);
            println!(
                "{label} from {name}: {} frames, max joint error vs the clip {:.4} mm (toes {:.4} / {:.4} mm)",
                m.len(),
                worst * 1000.0,
                err[10] * 1000.0,
                err[11] * 1000.0
            );
            assert!(worst < 1e-3, "{label} / {name}: {err:?}\n{rep}");
            for j in [10, 11] {
                assert_eq!(rep.joints[j].decided, Decided::EndSite, "{rep}");
                assert!(rep.joints[j].rule.starts_with("End Site of"), "{}", rep.joints[j].rule);
            }
            assert!(rep.warnings.is_empty(), "{label}: {:?}", rep.warnings);
            // The toes are where the clip's toes are, not at the ankles.
            let gap = reference.poses.iter().map(|p| norm(sub(p[10], p[7]))).sum::<f32>() / reference.len() as f32;
            assert!(gap > 0.08, "{gap}");
            if name == CLIPS[0] && label == "Daz" {
                println!("{rep}");
            }
        }
    }
}

#[test]
fn without_toe_joint_or_end_site_the_toe_is_estimated_with_a_warning() {
    println!("{:<42} {:>8} {:>12} {:>12} {:>14}", "clip", "frames", "toe mean mm", "toe max mm", "ankle-toe cm");
    for name in CLIPS {
        let Some((text, b)) = clip(name) else {
            continue;
        };
        let (reference, _) = import_bvh_with_report(&text).unwrap();
        let fx = write_rig(&b, &biovision_rig(&b, false), false);
        if name == CLIPS[0] {
            save("biovision_no_toes.bvh", &fx);
        }
        let (m, rep) = import_bvh_with_report(&fx).unwrap();
        assert_eq!(m.len(), reference.len());
        for j in [10, 11] {
            assert_eq!(rep.joints[j].decided, Decided::Estimated, "{rep}");
        }
        assert!(
            rep.warnings.iter().filter(|w| w.contains("estimated ahead of the ankle")).count() == 2,
            "{:?}",
            rep.warnings
        );
        let errs: Vec<f32> = m
            .poses
            .iter()
            .zip(&reference.poses)
            .flat_map(|(p, q)| [norm(sub(p[10], q[10])), norm(sub(p[11], q[11]))])
            .collect();
        let mean = errs.iter().sum::<f32>() / errs.len() as f32;
        let max = errs.iter().cloned().fold(0.0, f32::max);
        let dist = m.poses.iter().map(|p| norm(sub(p[10], p[7]))).sum::<f32>() / m.len() as f32;
        println!("{name:<42} {:>8} {:>12.1} {:>12.1} {:>14.1}", m.len(), mean * 1000.0, max * 1000.0, dist * 100.0);
        // Ahead of the ankle and lower than it. The clip's "Toes" joint is shorter and steeper
        // (about 42° below the ankle's horizontal, against our skeleton's 22.5°) and the estimate
        // cannot follow the foot's pitch: centimetres off on average, never at the ankle.
        let p: &Pose = &m.poses[0];
        assert!(p[10][1] < p[7][1] && p[11][1] < p[8][1]);
        assert!(mean < 0.12, "{name}: mean toe error {mean} m");
        assert!(dist > 0.1, "{name}: toes {dist} m from the ankles");
        // Everything else is exact.
        let err = per_joint_max_every(&m, &reference, 2);
        assert!((0..NUM_JOINTS).filter(|j| !matches!(j, 3 | 6 | 10 | 11)).all(|j| err[j] < 1e-3), "{err:?}");
    }
}

/// The two small hand-made fixtures (a standing figure specified by world positions, written with
/// bone-local rest axes for CC): joints land where they were placed.
#[test]
fn hand_written_fixtures_map_where_the_joints_were_placed() {
    let cc = include_str!("fixtures/cc_mini.bvh");
    let (m, rep) = import_bvh_with_report(cc).unwrap();
    assert_eq!(m.len(), 3);
    assert_eq!(rep.joints[0].source, "CC_Base_Hip");
    assert_eq!(rep.joints[12].source, "CC_Base_NeckTwist01");
    assert!(rep.warnings.is_empty(), "{rep}");
    let close = |a: Vec3, b: Vec3| norm(sub(a, b)) < 1e-4;
    let p = m.poses[0];
    for (j, want) in [
        (0, [0.0, 0.95, 0.0]),
        (1, [0.09, 0.90, 0.0]),
        (2, [-0.09, 0.90, 0.0]),
        (7, [0.09, 0.09, -0.01]),
        (10, [0.09, 0.02, 0.12]),
        (16, [0.17, 1.45, 0.0]),
        (21, [-0.22, 0.93, 0.03]),
        (15, [0.0, 1.62, 0.02]),
    ] {
        assert!(close(p[j], want), "{}: {:?} vs {want:?}\n{rep}", JOINT_NAMES[j], p[j]);
    }
    assert!(close(m.poses[2][0], [0.0, 0.95, 0.02]), "the root moves 1 cm a frame");
    let bv = include_str!("fixtures/biovision_mini.bvh");
    let (m, rep) = import_bvh_with_report(bv).unwrap();
    assert_eq!((rep.joints[10].decided, rep.joints[11].decided), (Decided::EndSite, Decided::EndSite), "{rep}");
    assert!(close(m.poses[0][10], [0.09, 0.02, 0.12]) && close(m.poses[0][11], [-0.09, 0.02, 0.12]), "{rep}");
    // Rest-pose frames (every rotation zero) that continue into each other are all kept.
    assert_eq!(m.len(), 3);
    assert!(rep.first_frame.starts_with("kept: every rotation channel is zero"), "{}", rep.first_frame);
}

/// Export onto the user's rig (issue 16, item 3) for real rigs: Bandai-Namco clips and the CC,
/// Daz and Biovision rigs built from one. Import rig R, write the motion back on R at 20 and 60
/// fps (multiples of the motion's rate), import that file: the mapped joints come back within
/// 1 cm on every frame (toes the rig lacks, estimated on import, not counted; the figures printed
/// are far below). At R's own 30 fps, reading back at 20 fps interpolates a second time, so fast
/// limbs come back within 5 cm only. The file keeps R's joint names and channel layout.
#[test]
fn real_rigs_written_on_themselves_come_back_within_1cm() {
    use motion::io::bvh_rig::{export_on_rig, RigOptions};
    let mut rows: Vec<(String, String)> = Vec::new();
    for name in ["dataset-1_walk_happy_001.bvh", "dataset-1_kick_normal_001.bvh", "dataset-1_bow_normal_001.bvh"] {
        let (text, b) = clip(name).unwrap_or_else(|| panic!("{name}: the shared data is needed"));
        rows.push((name.to_string(), text));
        if name.contains("walk") {
            rows.push(("CC rig (rest frame 0)".into(), write_rig(&b, &cc_rig(&b), true)));
            rows.push(("Daz rig".into(), write_rig(&b, &daz_rig(&b), false)));
            rows.push(("Biovision rig, toe End Sites".into(), write_rig(&b, &biovision_rig(&b, true), false)));
            rows.push(("Biovision rig, no End Sites".into(), write_rig(&b, &biovision_rig(&b, false), false)));
        }
    }
    let mut failures = Vec::new();
    for (label, text) in &rows {
        let rig = parse_bvh(text).unwrap();
        let (m, rep) = import_bvh_with_report(text).unwrap();
        let estimated: Vec<usize> = (0..NUM_JOINTS).filter(|&j| rep.joints[j].source.starts_with("ahead of")).collect();
        for fps in [Some(20.0), Some(60.0), None] {
            let out = export_on_rig(&m, &rig, &RigOptions { fps }).unwrap_or_else(|e| panic!("{label}: {e}"));
            let again = parse_bvh(&out.text).unwrap();
            let names = |b: &Bvh| b.joints.iter().map(|j| (j.name.clone(), j.channels.clone())).collect::<Vec<_>>();
            assert_eq!(names(&again), names(&rig), "{label}: joint names or channels changed");
            let (back, _) = import_bvh_with_report(&out.text).unwrap();
            let per = per_joint_max(&m, &back);
            let worst = (0..NUM_JOINTS).filter(|j| !estimated.contains(j)).map(|j| per[j]).fold(0.0f32, f32::max);
            println!(
                "{label:<36} {:>6} fps: {} frames, {} driven, {} kept, back within {:.4} mm",
                out.report.fps,
                out.report.frames,
                out.report.driven.len(),
                out.report.kept,
                worst * 1e3
            );
            let tol = if fps.is_some() { 1e-2 } else { 5e-2 };
            if back.poses.len() != m.poses.len() || worst > tol {
                failures.push(format!(
                    "{label} at {:?}: {} of {} frames, {:.3} mm",
                    fps,
                    back.poses.len(),
                    m.poses.len(),
                    worst * 1e3
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Bad requests on the rig export get typed errors, never a panic.
#[test]
fn rig_export_refuses_what_it_cannot_write() {
    use motion::io::bvh_rig::{export_on_rig, RigOptions};
    use motion::MotionError;
    let Some((_, b)) = clip("dataset-1_walk_happy_001.bvh") else { return };
    let (m, _) = bvh_to_motion(&b).unwrap();
    let bad_fps = export_on_rig(&m, &b, &RigOptions { fps: Some(1000.0) });
    assert!(matches!(bad_fps, Err(MotionError::Invalid { .. })), "{bad_fps:?}");
    let empty = export_on_rig(&JointMotion::new(20.0, vec![]), &b, &RigOptions::default());
    assert!(matches!(empty, Err(MotionError::TooShort { .. })), "{empty:?}");
    let mut nan = m.clone();
    nan.poses[3][5][1] = f32::NAN;
    let e = export_on_rig(&nan, &b, &RigOptions::default()).unwrap_err();
    assert!(e.to_string().contains("frame 3"), "{e}");
    let arm = parse_bvh("HIERARCHY\nROOT Base\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n  JOINT Arm1\n  {\n    OFFSET 0 30 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    End Site\n    {\n      OFFSET 0 10 0\n    }\n  }\n}\nMOTION\nFrames: 1\nFrame Time: 0.0333333\n0 0 0 0 0 0 0 0 0\n").unwrap();
    let e = export_on_rig(&m, &arm, &RigOptions::default()).unwrap_err();
    assert!(matches!(e, MotionError::Mapping(_)), "{e}");
    let long = JointMotion::new(20.0, vec![m.poses[0]; 20_000]);
    let e = export_on_rig(&long, &b, &RigOptions { fps: Some(60.0) }).unwrap_err();
    assert!(matches!(e, MotionError::TooLong { .. }), "{e}");
    // Frames within the limit but too many values for a big rig (fps 1 keeps the file short,
    // the motion itself is what would not fit).
    let huge = JointMotion::new(20.0, vec![m.poses[0]; 400_000]);
    let e = export_on_rig(&huge, &b, &RigOptions { fps: Some(1.0) }).unwrap_err();
    assert!(e.to_string().contains("values"), "{e}");
}

/// A joint name the reader takes with a brace in it (`JOINT Chest { {` reads as "Chest {", found
/// by the fuzzer) is written so that the file reads back as the same hierarchy.
#[test]
fn a_rig_with_a_brace_in_a_name_is_written_readably() {
    use motion::io::bvh_rig::{export_on_rig, RigOptions};
    let (text, _) = clip("dataset-1_walk_happy_001.bvh").expect("the shared data is needed");
    let lines: Vec<&str> = text.lines().collect();
    let at = lines.iter().position(|l| l.trim() == "JOINT Chest").expect("a Chest joint");
    assert_eq!(lines[at + 1].trim(), "{");
    let mut odd: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    odd[at] = "JOINT Chest { {".into();
    odd.remove(at + 1);
    let rig = parse_bvh(&odd.join("\n")).unwrap();
    assert!(rig.joints.iter().any(|j| j.name == "Chest {"), "the reader keeps the brace in the name");
    let (m, _) = bvh_to_motion(&rig).unwrap();
    let out = export_on_rig(&m, &rig, &RigOptions { fps: Some(20.0) }).unwrap();
    let back = parse_bvh(&out.text).expect("the written file reads back");
    assert_eq!(back.joints.len(), rig.joints.len());
    assert!(back.joints.iter().any(|j| j.name == "Chest ("), "written as a parenthesis");
}
