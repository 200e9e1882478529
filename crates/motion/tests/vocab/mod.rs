//! Shared by the retarget tests: synthetic source skeletons, one per naming vocabulary, built
//! from the reference skeleton's poses, and the variants (unit, up axis, facing) they come in.
#![allow(dead_code)]

use motion::quat::{add, lerp, norm, sub, Quat, Vec3};
use motion::retarget::{SourceSkeleton, Unit, UpAxis};
use motion::skeleton::{forward_kinematics, target_offsets, JOINT_NAMES, NUM_JOINTS};
use motion::Pose;

/// Where a synthetic source joint sits, in terms of a reference pose (metres, Y up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum At {
    /// Our joint j.
    J(usize),
    /// (1 − t)·a + t·b.
    Lerp(usize, usize, f32),
    /// Our joint j plus a fixed offset (metres): fingers, ends, props.
    Off(usize, Vec3),
    /// Our joint j dropped to the floor (y = 0): dummy roots.
    Floor(usize),
    /// Expected only: a toe the rig lacks, estimated ahead of ankle j (`retarget::toe_estimate`
    /// with the reference toe length, Y up).
    Ahead(usize),
}

/// The importer's estimate of a missing toe for a reference-sized figure.
pub fn toe_ahead(ankle: Vec3, left_hip: Vec3, right_hip: Vec3, ankle_joint: usize) -> Vec3 {
    let toe = if ankle_joint == 7 { 10 } else { 11 };
    motion::retarget::toe_estimate(ankle, left_hip, right_hip, [0.0, 1.0, 0.0], motion::skeleton::TARGET_LENGTHS[toe])
}

pub fn at(pose: &Pose, a: At) -> Vec3 {
    match a {
        At::J(j) => pose[j],
        At::Lerp(a, b, t) => lerp(pose[a], pose[b], t),
        At::Off(j, o) => add(pose[j], o),
        At::Floor(j) => [pose[j][0], 0.0, pose[j][2]],
        At::Ahead(j) => toe_ahead(pose[j], pose[1], pose[2], j),
    }
}

/// A vocabulary: source joints `(name, parent name, where)` and the expected value of every one
/// of our joints (usually `At::J(j)`, interpolations where the source lacks the joint).
pub struct Vocab {
    pub name: &'static str,
    pub joints: Vec<(String, Option<String>, At)>,
    pub expected: [At; NUM_JOINTS],
    /// Source names expected for some of our joints (checked in the report).
    pub names: Vec<(usize, &'static str)>,
}

pub fn ident() -> [At; NUM_JOINTS] {
    std::array::from_fn(At::J)
}

/// Build a vocabulary from `(name, parent, where)` rows, sided rows expanded: `{S}` is replaced by
/// the side word pair given and `{j}` offsets pick the left (`l`) or right (`r`) joint.
fn rows(list: &[(&str, &str, At)]) -> Vec<(String, Option<String>, At)> {
    list.iter().map(|(n, p, a)| (n.to_string(), if p.is_empty() { None } else { Some(p.to_string()) }, *a)).collect()
}

/// Left/right pair of rows from a template where `%` is the side marker and `J(l)`/`J(r)`
/// come from the left and right joint index.
fn sided(tpl: &[(&str, &str, usize, usize)], l: &str, r: &str) -> Vec<(String, Option<String>, At)> {
    let mut v = Vec::new();
    for (side, joint_of) in [(l, 0usize), (r, 1usize)] {
        for (n, p, jl, jr) in tpl {
            let j = if joint_of == 0 { *jl } else { *jr };
            let parent = if p.is_empty() { None } else { Some(p.replace('%', side)) };
            v.push((n.replace('%', side), parent, At::J(j)));
        }
    }
    v
}

fn finger_rows(
    hand_l: &str,
    hand_r: &str,
    fingers: &[&str],
    wl: usize,
    wr: usize,
) -> Vec<(String, Option<String>, At)> {
    let mut v = Vec::new();
    for (hand, w, sx) in [(hand_l, wl, 1.0f32), (hand_r, wr, -1.0f32)] {
        for (k, f) in fingers.iter().enumerate() {
            let name = f.replace('%', if sx > 0.0 { "Left" } else { "Right" });
            let name = name.replace('#', if sx > 0.0 { "L" } else { "R" });
            let name = name.replace('@', if sx > 0.0 { "l" } else { "r" });
            let parent = if k == 0 || !f.ends_with('2') && !f.ends_with('3') {
                hand.to_string()
            } else {
                v.last().map(|x: &(String, Option<String>, At)| x.0.clone()).unwrap()
            };
            v.push((name, Some(parent), At::Off(w, [sx * 0.02 * (k as f32 + 1.0), -0.08, 0.01 * k as f32])));
        }
    }
    v
}

pub fn vocabularies() -> Vec<Vocab> {
    let mut out = Vec::new();

    // Ours: the 22 names and hierarchy.
    {
        let joints = (0..NUM_JOINTS)
            .map(|j| {
                let p = motion::skeleton::PARENTS[j];
                (
                    JOINT_NAMES[j].to_string(),
                    if p == usize::MAX { None } else { Some(JOINT_NAMES[p].to_string()) },
                    At::J(j),
                )
            })
            .collect();
        out.push(Vocab {
            name: "ours (22 joints)",
            joints,
            expected: ident(),
            names: vec![(16, "left_shoulder"), (13, "left_collar")],
        });
    }

    // Bandai-Namco: dummy root, two spine joints (spine2 = midpoint(Spine, Chest)).
    {
        let mut joints = rows(&[
            ("joint_Root", "", At::Floor(0)),
            ("Hips", "joint_Root", At::J(0)),
            ("Spine", "Hips", At::J(3)),
            ("Chest", "Spine", At::J(9)),
            ("Neck", "Chest", At::J(12)),
            ("Head", "Neck", At::J(15)),
        ]);
        joints.extend(sided(
            &[
                ("Shoulder_%", "Chest", 13, 14),
                ("UpperArm_%", "Shoulder_%", 16, 17),
                ("LowerArm_%", "UpperArm_%", 18, 19),
                ("Hand_%", "LowerArm_%", 20, 21),
                ("UpperLeg_%", "Hips", 1, 2),
                ("LowerLeg_%", "UpperLeg_%", 4, 5),
                ("Foot_%", "LowerLeg_%", 7, 8),
                ("Toes_%", "Foot_%", 10, 11),
            ],
            "L",
            "R",
        ));
        let mut expected = ident();
        expected[6] = At::Lerp(3, 9, 0.5);
        out.push(Vocab {
            name: "Bandai-Namco",
            joints,
            expected,
            names: vec![(13, "Shoulder_L"), (16, "UpperArm_L"), (9, "Chest"), (10, "Toes_L")],
        });
    }

    // Mixamo / HumanIK with namespace, fingers, in-chain twist and sibling roll bones, end joints.
    {
        let mut joints = rows(&[
            ("mixamorig:Hips", "", At::J(0)),
            ("mixamorig:Spine", "mixamorig:Hips", At::J(3)),
            ("mixamorig:Spine1", "mixamorig:Spine", At::J(6)),
            ("mixamorig:Spine2", "mixamorig:Spine1", At::J(9)),
            ("mixamorig:Neck", "mixamorig:Spine2", At::J(12)),
            ("mixamorig:Head", "mixamorig:Neck", At::J(15)),
            ("mixamorig:HeadTop_End", "mixamorig:Head", At::Off(15, [0.0, 0.12, 0.0])),
        ]);
        let tpl: Vec<(&str, &str, usize, usize)> = vec![
            ("mixamorig:%Shoulder", "mixamorig:Spine2", 13, 14),
            ("mixamorig:%Arm", "mixamorig:%Shoulder", 16, 17),
            ("mixamorig:%ForeArm", "mixamorig:%Arm", 18, 19),
            ("mixamorig:%Hand", "mixamorig:%ForeArm", 20, 21),
            ("mixamorig:%UpLeg", "mixamorig:Hips", 1, 2),
            ("mixamorig:%Leg", "mixamorig:%UpLeg", 4, 5),
            ("mixamorig:%Foot", "mixamorig:%Leg", 7, 8),
            ("mixamorig:%ToeBase", "mixamorig:%Foot", 10, 11),
        ];
        let mut s = sided(&tpl, "Left", "Right");
        // In-chain twist: Arm -> ArmTwist -> ForeArm; sibling roll on the forearm.
        for (side, sh, el, wr) in [("Left", 16, 18, 20), ("Right", 17, 19, 21)] {
            for r in s.iter_mut() {
                if r.0 == format!("mixamorig:{side}ForeArm") {
                    r.1 = Some(format!("mixamorig:{side}ArmTwist"));
                }
            }
            s.push((format!("mixamorig:{side}ArmTwist"), Some(format!("mixamorig:{side}Arm")), At::Lerp(sh, el, 0.5)));
            s.push((
                format!("mixamorig:{side}ForeArmRoll"),
                Some(format!("mixamorig:{side}ForeArm")),
                At::Lerp(el, wr, 0.5),
            ));
            s.push((
                format!("mixamorig:{side}Toe_End"),
                Some(format!("mixamorig:{side}ToeBase")),
                At::Off(if side == "Left" { 10 } else { 11 }, [0.0, 0.0, 0.05]),
            ));
        }
        joints.extend(s);
        joints.extend(finger_rows(
            "mixamorig:LeftHand",
            "mixamorig:RightHand",
            &[
                "mixamorig:%HandThumb1",
                "mixamorig:%HandThumb2",
                "mixamorig:%HandIndex1",
                "mixamorig:%HandIndex2",
                "mixamorig:%HandIndex3",
            ],
            20,
            21,
        ));
        out.push(Vocab {
            name: "Mixamo/HumanIK",
            joints,
            expected: ident(),
            names: vec![(13, "mixamorig:LeftShoulder"), (16, "mixamorig:LeftArm"), (6, "mixamorig:Spine1")],
        });
    }

    // cgspeed CMU conversion: hip joints and LowerBack at the root, LeftShoulder = collar.
    {
        let mut joints = rows(&[
            ("Hips", "", At::J(0)),
            ("LowerBack", "Hips", At::J(0)),
            ("Spine", "LowerBack", At::J(3)),
            ("Spine1", "Spine", At::J(9)),
            ("Neck", "Spine1", At::J(12)),
            ("Neck1", "Neck", At::Lerp(12, 15, 0.5)),
            ("Head", "Neck1", At::J(15)),
        ]);
        let mut s = sided(
            &[
                ("%Shoulder", "Spine1", 13, 14),
                ("%Arm", "%Shoulder", 16, 17),
                ("%ForeArm", "%Arm", 18, 19),
                ("%Hand", "%ForeArm", 20, 21),
                ("%UpLeg", "#HipJoint", 1, 2),
                ("%Leg", "%UpLeg", 4, 5),
                ("%Foot", "%Leg", 7, 8),
                ("%ToeBase", "%Foot", 10, 11),
            ],
            "Left",
            "Right",
        );
        for r in s.iter_mut() {
            if let Some(p) = r.1.as_mut() {
                if p == "#HipJoint" {
                    *p = if r.0.starts_with("Left") { "LHipJoint".into() } else { "RHipJoint".into() };
                }
            }
        }
        joints.extend(rows(&[("LHipJoint", "Hips", At::J(0)), ("RHipJoint", "Hips", At::J(0))]));
        joints.extend(s);
        joints.extend(finger_rows("LeftHand", "RightHand", &["%FingerBase", "%HandIndex1", "#Thumb"], 20, 21));
        let mut expected = ident();
        expected[6] = At::Lerp(3, 9, 0.5);
        out.push(Vocab {
            name: "cgspeed (CMU BVH)",
            joints,
            expected,
            names: vec![(13, "LeftShoulder"), (16, "LeftArm"), (1, "LeftUpLeg"), (12, "Neck")],
        });
    }

    // Blender Rigify deform bones: the whole trunk is "spine" .. "spine.006" (neck and head
    // included), limbs split into numbered twist segments, side bones ".L"/".R", pelvis and breast
    // helpers beside the chain.
    {
        let mut joints = rows(&[
            ("DEF-spine", "", At::J(0)),
            ("DEF-spine.001", "DEF-spine", At::J(3)),
            ("DEF-spine.002", "DEF-spine.001", At::J(6)),
            ("DEF-spine.003", "DEF-spine.002", At::J(9)),
            ("DEF-spine.004", "DEF-spine.003", At::J(12)),
            ("DEF-spine.005", "DEF-spine.004", At::Lerp(12, 15, 0.5)),
            ("DEF-spine.006", "DEF-spine.005", At::J(15)),
        ]);
        for (side, sx, j) in [("L", 1.0f32, 0usize), ("R", -1.0f32, 1usize)] {
            let (collar, sh, el, wr, hip, knee, ank, toe) =
                if j == 0 { (13, 16, 18, 20, 1, 4, 7, 10) } else { (14, 17, 19, 21, 2, 5, 8, 11) };
            let n = |b: &str| format!("DEF-{b}.{side}");
            let n1 = |b: &str| format!("DEF-{b}.{side}.001");
            joints.push((n("pelvis"), Some("DEF-spine".into()), At::Off(0, [sx * 0.08, 0.0, 0.04])));
            joints.push((n("breast"), Some("DEF-spine.003".into()), At::Off(9, [sx * 0.1, -0.05, 0.1])));
            joints.push((n("shoulder"), Some("DEF-spine.003".into()), At::J(collar)));
            joints.push((n("upper_arm"), Some(n("shoulder")), At::J(sh)));
            joints.push((n1("upper_arm"), Some(n("upper_arm")), At::Lerp(sh, el, 0.5)));
            joints.push((n("forearm"), Some(n1("upper_arm")), At::J(el)));
            joints.push((n1("forearm"), Some(n("forearm")), At::Lerp(el, wr, 0.5)));
            joints.push((n("hand"), Some(n1("forearm")), At::J(wr)));
            joints.push((n("thigh"), Some("DEF-spine".into()), At::J(hip)));
            joints.push((n1("thigh"), Some(n("thigh")), At::Lerp(hip, knee, 0.5)));
            joints.push((n("shin"), Some(n1("thigh")), At::J(knee)));
            joints.push((n1("shin"), Some(n("shin")), At::Lerp(knee, ank, 0.5)));
            joints.push((n("foot"), Some(n1("shin")), At::J(ank)));
            joints.push((n("toe"), Some(n("foot")), At::J(toe)));
        }
        joints.extend(finger_rows("DEF-hand.L", "DEF-hand.R", &["DEF-thumb.01.#", "DEF-f_index.01.#"], 20, 21));
        out.push(Vocab {
            name: "Blender Rigify (DEF bones)",
            joints,
            expected: ident(),
            names: vec![
                (15, "DEF-spine.006"),
                (12, "DEF-spine.004"),
                (16, "DEF-upper_arm.L"),
                (18, "DEF-forearm.L"),
                (4, "DEF-shin.L"),
            ],
        });
    }

    // Biovision/Biped-style: LeftHip, LeftKnee, LeftAnkle, Chest/Chest2, LeftCollar, LeftShoulder = upper arm.
    {
        let mut joints = rows(&[
            ("Hips", "", At::J(0)),
            ("Chest", "Hips", At::J(3)),
            ("Chest2", "Chest", At::J(9)),
            ("Neck", "Chest2", At::J(12)),
            ("Head", "Neck", At::J(15)),
        ]);
        joints.extend(sided(
            &[
                ("%Collar", "Chest2", 13, 14),
                ("%Shoulder", "%Collar", 16, 17),
                ("%Elbow", "%Shoulder", 18, 19),
                ("%Wrist", "%Elbow", 20, 21),
                ("%Hip", "Hips", 1, 2),
                ("%Knee", "%Hip", 4, 5),
                ("%Ankle", "%Knee", 7, 8),
                ("%Toe", "%Ankle", 10, 11),
            ],
            "Left",
            "Right",
        ));
        let mut expected = ident();
        expected[6] = At::Lerp(3, 9, 0.5);
        out.push(Vocab {
            name: "Biped/Biovision (Collar, Shoulder=upper arm)",
            joints,
            expected,
            names: vec![(13, "LeftCollar"), (16, "LeftShoulder"), (1, "LeftHip")],
        });
    }

    // Classic Biovision: one Chest, UpArm/LowArm/UpLeg/LowLeg, no toes.
    {
        let mut joints = rows(&[
            ("Hips", "", At::J(0)),
            ("Chest", "Hips", At::J(9)),
            ("Neck", "Chest", At::J(12)),
            ("Head", "Neck", At::J(15)),
        ]);
        joints.extend(sided(
            &[
                ("%Collar", "Chest", 13, 14),
                ("%UpArm", "%Collar", 16, 17),
                ("%LowArm", "%UpArm", 18, 19),
                ("%Hand", "%LowArm", 20, 21),
                ("%UpLeg", "Hips", 1, 2),
                ("%LowLeg", "%UpLeg", 4, 5),
                ("%Foot", "%LowLeg", 7, 8),
            ],
            "Left",
            "Right",
        ));
        let (a, b, c) = (
            motion::skeleton::TARGET_LENGTHS[3],
            motion::skeleton::TARGET_LENGTHS[6],
            motion::skeleton::TARGET_LENGTHS[9],
        );
        let mut expected = ident();
        expected[3] = At::Lerp(0, 9, a / (a + b + c));
        expected[6] = At::Lerp(0, 9, (a + b) / (a + b + c));
        // No toe joints (and no End Sites in these fixtures that could be toes): estimated ahead.
        expected[10] = At::Ahead(7);
        expected[11] = At::Ahead(8);
        out.push(Vocab {
            name: "Biovision (no toes, one chest)",
            joints,
            expected,
            names: vec![(16, "LeftUpArm"), (7, "LeftFoot")],
        });
    }

    // 3ds Max Biped: Bip01 dummy, thighs on the Spine, clavicles on the Neck, twist and nub joints.
    {
        let mut joints = rows(&[
            ("Bip01", "", At::Floor(0)),
            ("Bip01 Pelvis", "Bip01", At::J(0)),
            ("Bip01 Spine", "Bip01 Pelvis", At::J(3)),
            ("Bip01 Spine1", "Bip01 Spine", At::J(6)),
            ("Bip01 Spine2", "Bip01 Spine1", At::J(9)),
            ("Bip01 Neck", "Bip01 Spine2", At::J(12)),
            ("Bip01 Head", "Bip01 Neck", At::J(15)),
            ("Bip01 HeadNub", "Bip01 Head", At::Off(15, [0.0, 0.15, 0.0])),
        ]);
        joints.extend(sided(
            &[
                ("Bip01 % Clavicle", "Bip01 Neck", 13, 14),
                ("Bip01 % UpperArm", "Bip01 % Clavicle", 16, 17),
                ("Bip01 % Forearm", "Bip01 % UpperArm", 18, 19),
                ("Bip01 % Hand", "Bip01 % Forearm", 20, 21),
                ("Bip01 % Thigh", "Bip01 Spine", 1, 2),
                ("Bip01 % Calf", "Bip01 % Thigh", 4, 5),
                ("Bip01 % Foot", "Bip01 % Calf", 7, 8),
                ("Bip01 % Toe0", "Bip01 % Foot", 10, 11),
            ],
            "L",
            "R",
        ));
        for (s, el, w) in [("L", 18, 20), ("R", 19, 21)] {
            joints.push((format!("Bip01 {s} ForeTwist"), Some(format!("Bip01 {s} Forearm")), At::Lerp(el, w, 0.4)));
            joints.push((
                format!("Bip01 {s} Finger0"),
                Some(format!("Bip01 {s} Hand")),
                At::Off(w, [0.0, -0.05, 0.02]),
            ));
        }
        out.push(Vocab {
            name: "3ds Max Biped (Bip01)",
            joints,
            expected: ident(),
            names: vec![(0, "Bip01 Pelvis"), (9, "Bip01 Spine2"), (12, "Bip01 Neck"), (13, "Bip01 L Clavicle")],
        });
    }

    // SMPL: L_Ankle then L_Foot (= toe), L_Wrist then L_Hand.
    {
        let mut joints = rows(&[
            ("Pelvis", "", At::J(0)),
            ("Spine1", "Pelvis", At::J(3)),
            ("Spine2", "Spine1", At::J(6)),
            ("Spine3", "Spine2", At::J(9)),
            ("Neck", "Spine3", At::J(12)),
            ("Head", "Neck", At::J(15)),
        ]);
        joints.extend(sided(
            &[
                ("%_Hip", "Pelvis", 1, 2),
                ("%_Knee", "%_Hip", 4, 5),
                ("%_Ankle", "%_Knee", 7, 8),
                ("%_Foot", "%_Ankle", 10, 11),
                ("%_Collar", "Spine3", 13, 14),
                ("%_Shoulder", "%_Collar", 16, 17),
                ("%_Elbow", "%_Shoulder", 18, 19),
                ("%_Wrist", "%_Elbow", 20, 21),
            ],
            "L",
            "R",
        ));
        joints.push(("L_Hand".into(), Some("L_Wrist".into()), At::Off(20, [0.0, -0.08, 0.0])));
        joints.push(("R_Hand".into(), Some("R_Wrist".into()), At::Off(21, [0.0, -0.08, 0.0])));
        out.push(Vocab {
            name: "SMPL",
            joints,
            expected: ident(),
            names: vec![(7, "L_Ankle"), (10, "L_Foot"), (20, "L_Wrist"), (16, "L_Shoulder")],
        });
    }

    // CMU ASF bone names (joints at bone start points): clavicle starts where lowerneck starts.
    {
        let mut joints = rows(&[
            ("root", "", At::J(0)),
            ("lowerback", "root", At::J(0)),
            ("upperback", "lowerback", At::J(3)),
            ("thorax", "upperback", At::J(6)),
            ("lowerneck", "thorax", At::J(9)),
            ("upperneck", "lowerneck", At::J(12)),
            ("head", "upperneck", At::J(15)),
            ("lhipjoint", "root", At::J(0)),
            ("rhipjoint", "root", At::J(0)),
        ]);
        joints.extend(sided(
            &[
                ("%femur", "%hipjoint", 1, 2),
                ("%tibia", "%femur", 4, 5),
                ("%foot", "%tibia", 7, 8),
                ("%toes", "%foot", 10, 11),
                ("%humerus", "%clavicle", 16, 17),
                ("%radius", "%humerus", 18, 19),
                ("%wrist", "%radius", 20, 21),
            ],
            "l",
            "r",
        ));
        for (s, w) in [("l", 20), ("r", 21)] {
            joints.push((format!("{s}clavicle"), Some("thorax".into()), At::J(9)));
            joints.push((format!("{s}hand"), Some(format!("{s}wrist")), At::Off(w, [0.0, -0.04, 0.0])));
            joints.push((format!("{s}fingers"), Some(format!("{s}hand")), At::Off(w, [0.0, -0.09, 0.0])));
            joints.push((format!("{s}thumb"), Some(format!("{s}hand")), At::Off(w, [0.0, -0.05, 0.03])));
        }
        let mut expected = ident();
        expected[13] = At::Lerp(9, 16, 0.5);
        expected[14] = At::Lerp(9, 17, 0.5);
        out.push(Vocab {
            name: "CMU ASF names",
            joints,
            expected,
            names: vec![(9, "lowerneck"), (12, "upperneck"), (16, "lhumerus"), (3, "upperback")],
        });
    }

    // Unreal-style: root at the floor, spine_01..03, clavicle_l, upperarm_l, twist bones, ball_l, IK props.
    {
        let mut joints = rows(&[
            ("root", "", At::Floor(0)),
            ("pelvis", "root", At::J(0)),
            ("spine_01", "pelvis", At::J(3)),
            ("spine_02", "spine_01", At::J(6)),
            ("spine_03", "spine_02", At::J(9)),
            ("neck_01", "spine_03", At::J(12)),
            ("head", "neck_01", At::J(15)),
            ("ik_foot_root", "root", At::Floor(0)),
            ("ik_foot_l", "ik_foot_root", At::J(7)),
            ("ik_foot_r", "ik_foot_root", At::J(8)),
        ]);
        joints.extend(sided(
            &[
                ("clavicle_%", "spine_03", 13, 14),
                ("upperarm_%", "clavicle_%", 16, 17),
                ("lowerarm_%", "upperarm_%", 18, 19),
                ("hand_%", "lowerarm_%", 20, 21),
                ("thigh_%", "pelvis", 1, 2),
                ("calf_%", "thigh_%", 4, 5),
                ("foot_%", "calf_%", 7, 8),
                ("ball_%", "foot_%", 10, 11),
            ],
            "l",
            "r",
        ));
        for (s, a, b) in [("l", 16, 18), ("r", 17, 19)] {
            joints.push((format!("upperarm_twist_01_{s}"), Some(format!("upperarm_{s}")), At::Lerp(a, b, 0.3)));
        }
        joints.extend(finger_rows("hand_l", "hand_r", &["index_01_@", "index_02_@", "thumb_01_@"], 20, 21));
        out.push(Vocab {
            name: "Unreal (thigh_l, calf_l, ball_l)",
            joints,
            expected: ident(),
            names: vec![(0, "pelvis"), (10, "ball_l"), (13, "clavicle_l")],
        });
    }

    // Blender-style with .L/.R and Character1_ prefix variants.
    {
        let mut joints = rows(&[
            ("Character1_Hips", "", At::J(0)),
            ("Character1_Spine", "Character1_Hips", At::J(3)),
            ("Character1_Spine1", "Character1_Spine", At::J(6)),
            ("Character1_Spine2", "Character1_Spine1", At::J(9)),
            ("Character1_Neck", "Character1_Spine2", At::J(12)),
            ("Character1_Head", "Character1_Neck", At::J(15)),
        ]);
        joints.extend(sided(
            &[
                ("shoulder.%", "Character1_Spine2", 13, 14),
                ("upper_arm.%", "shoulder.%", 16, 17),
                ("forearm.%", "upper_arm.%", 18, 19),
                ("hand.%", "forearm.%", 20, 21),
                ("thigh.%", "Character1_Hips", 1, 2),
                ("shin.%", "thigh.%", 4, 5),
                ("foot.%", "shin.%", 7, 8),
                ("toe.%", "foot.%", 10, 11),
            ],
            "L",
            "R",
        ));
        out.push(Vocab {
            name: "Blender .L/.R + Character1_",
            joints,
            expected: ident(),
            names: vec![(13, "shoulder.L"), (16, "upper_arm.L")],
        });
    }

    // No usable names at all: hierarchy and geometry only, right side listed first.
    {
        let order = [0usize, 2, 5, 8, 11, 1, 4, 7, 10, 3, 6, 9, 12, 15, 14, 17, 19, 21, 13, 16, 18, 20];
        let nm = |j: usize| format!("Bone{:03}", order.iter().position(|&x| x == j).unwrap());
        let mut joints = vec![("Bone_root".to_string(), None, At::Floor(0))];
        for &j in &order {
            let p = motion::skeleton::PARENTS[j];
            let parent = if p == usize::MAX { "Bone_root".to_string() } else { nm(p) };
            joints.push((nm(j), Some(parent), At::J(j)));
        }
        out.push(Vocab { name: "unnamed (Bone000...)", joints, expected: ident(), names: vec![] });
    }
    out
}

/// Reference poses: frame 0 either the zero pose or a T-pose; frame 1 a moved pose.
pub fn zero_pose() -> Pose {
    forward_kinematics(&[Quat::IDENTITY; NUM_JOINTS], [0.0, 0.93, 0.0], &target_offsets())
}

pub fn t_pose() -> Pose {
    let mut local = [Quat::IDENTITY; NUM_JOINTS];
    local[16] = Quat::from_axis_angle([0.0, 0.0, 1.0], std::f32::consts::FRAC_PI_2);
    local[17] = Quat::from_axis_angle([0.0, 0.0, 1.0], -std::f32::consts::FRAC_PI_2);
    forward_kinematics(&local, [0.0, 0.93, 0.0], &target_offsets())
}

pub fn moved_pose() -> Pose {
    let mut local = [Quat::IDENTITY; NUM_JOINTS];
    let ax = |x: f32, y: f32, z: f32, a: f32| Quat::from_axis_angle(motion::quat::normalize([x, y, z]), a);
    local[0] = ax(0.0, 1.0, 0.0, 0.4);
    local[4] = ax(1.0, 0.0, 0.0, -0.6);
    local[7] = ax(1.0, 0.0, 0.0, 0.9);
    local[5] = ax(1.0, 0.2, 0.0, 0.3);
    local[6] = ax(1.0, 0.0, 0.3, 0.2);
    local[9] = ax(0.0, 1.0, 0.0, 0.3);
    local[16] = ax(0.2, 0.0, 1.0, 1.2);
    local[18] = ax(1.0, 0.0, 0.0, -0.8);
    local[17] = ax(0.0, 0.3, 1.0, -0.5);
    local[15] = ax(1.0, 0.0, 0.0, 0.3);
    forward_kinematics(&local, [0.3, 0.88, -0.2], &target_offsets())
}

/// A variant: source units per metre, up axis, world yaw and offset, frame 0 pose.
#[derive(Clone, Copy)]
pub struct Variant {
    pub label: &'static str,
    pub per_metre: f32,
    pub unit: Unit,
    pub up: UpAxis,
    pub yaw: f32,
    pub offset: Vec3,
    pub tpose_first: bool,
}

/// Reference (metres, Y up) → world variant (metres, Y up) → source coordinates.
pub fn world(v: &Variant, p: Vec3) -> Vec3 {
    add(Quat::yaw(v.yaw).rotate(p), v.offset)
}

pub fn to_source(v: &Variant, p: Vec3) -> Vec3 {
    let s = [p[0] * v.per_metre, p[1] * v.per_metre, p[2] * v.per_metre];
    match v.up {
        UpAxis::PosY => s,
        UpAxis::PosZ => [s[0], -s[2], s[1]],
        UpAxis::PosX => [s[1], -s[0], s[2]],
        UpAxis::NegY => [-s[0], -s[1], s[2]],
        UpAxis::NegZ => [s[0], s[2], -s[1]],
        other => panic!("variant up axis {other:?} not built by this test"),
    }
}

pub fn variants() -> Vec<Variant> {
    let v = |label, per_metre, unit, up, yaw, offset, tpose_first| Variant {
        label,
        per_metre,
        unit,
        up,
        yaw,
        offset,
        tpose_first,
    };
    vec![
        v("m, Y up", 1.0, Unit::Metre, UpAxis::PosY, 0.0, [0.0, 0.0, 0.0], false),
        v("cm, Y up, yaw 130°, offset", 100.0, Unit::Centimetre, UpAxis::PosY, 2.27, [1.5, 0.0, -4.0], false),
        v("inches, Z up", 1.0 / 0.0254, Unit::Inch, UpAxis::PosZ, 0.0, [0.0, 0.0, 0.0], false),
        v("mm, Z up, yaw -60°", 1000.0, Unit::Millimetre, UpAxis::PosZ, -1.05, [0.2, 0.0, 0.7], false),
        v("cm, Z up, T-pose frame 0", 100.0, Unit::Centimetre, UpAxis::PosZ, 0.5, [0.0, 0.0, 0.0], true),
        v("arbitrary ×7.3, Y up", 7.3, Unit::Arbitrary, UpAxis::PosY, 0.0, [0.0, 0.0, 0.0], false),
        v("m, X up", 1.0, Unit::Metre, UpAxis::PosX, 0.0, [0.0, 0.0, 0.0], false),
        v("cm, -Y up (upside down)", 100.0, Unit::Centimetre, UpAxis::NegY, 0.4, [0.0, 0.0, 0.0], false),
        v("m, -Z up", 1.0, Unit::Metre, UpAxis::NegZ, -0.8, [0.3, 0.0, 0.1], false),
    ]
}

pub fn skeleton_of(voc: &Vocab) -> SourceSkeleton {
    let names: Vec<String> = voc.joints.iter().map(|j| j.0.clone()).collect();
    let parents = voc
        .joints
        .iter()
        .map(|j| {
            j.1.as_ref().map(|p| {
                names.iter().position(|n| n == p).unwrap_or_else(|| panic!("{}: parent {p} missing", voc.name))
            })
        })
        .collect();
    SourceSkeleton { names, parents }
}

pub fn frame(voc: &Vocab, v: &Variant, pose: &Pose) -> Vec<Vec3> {
    voc.joints.iter().map(|j| to_source(v, world(v, at(pose, j.2)))).collect()
}

pub fn expected(voc: &Vocab, v: &Variant, pose: &Pose) -> Pose {
    std::array::from_fn(|j| world(v, at(pose, voc.expected[j])))
}

pub fn max_err(a: &Pose, b: &Pose) -> f32 {
    (0..NUM_JOINTS).map(|j| norm(sub(a[j], b[j]))).fold(0.0, f32::max)
}
