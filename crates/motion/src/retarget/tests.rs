use super::names::{classify, Role, Side};

fn info(n: &str) -> (Option<Side>, Role) {
    let i = classify(n);
    (i.side, i.role)
}

#[test]
fn names_normalise_across_vocabularies() {
    use Role::*;
    use Side::*;
    let cases: &[(&str, Option<Side>, Role)] = &[
        ("mixamorig:LeftUpLeg", Some(Left), Thigh),
        ("mixamorig1:RightForeArm", Some(Right), ForeArm),
        ("Bip01 L Thigh", Some(Left), Thigh),
        ("Bip01 R Calf", Some(Right), Shin),
        ("Bip01 Pelvis", None, Pelvis),
        ("Bip01", None, Unknown),
        ("Character1_LeftHand", Some(Left), Hand),
        ("joint_Root", None, Root),
        ("Shoulder_L", Some(Left), Shoulder),
        ("UpperArm_R", Some(Right), UpperArm),
        ("Toes_L", Some(Left), Toe),
        ("L_Hip", Some(Left), Thigh),
        ("R_Collar", Some(Right), Collar),
        ("Spine3", None, Spine),
        ("lfemur", Some(Left), Thigh),
        ("rhumerus", Some(Right), UpperArm),
        ("lowerback", None, Spine),
        ("upperneck", None, Neck),
        ("LHipJoint", Some(Left), Unknown),
        ("hand.L", Some(Left), Hand),
        ("DEF-forearm.R", Some(Right), ForeArm),
        ("upperarm_twist_01_l", None, Ignore),
        ("LeftHandIndex1", None, Ignore),
        ("lfingers", None, Ignore),
        ("HeadTop_End", None, Ignore),
        ("End Site", None, Ignore),
        ("left_shoulder", Some(Left), Shoulder),
        ("calf_r", Some(Right), Shin),
        ("LeftToeBase", Some(Left), Toe),
        ("RightAnkle", Some(Right), Ankle),
        ("l_wrist", Some(Left), Wrist),
        // Reallusion Character Creator.
        ("CC_Base_Hip", None, Pelvis),
        ("CC_Base_Pelvis", None, Pelvis),
        ("CC_Base_Waist", None, Spine),
        ("CC_Base_Spine02", None, Spine),
        ("CC_Base_NeckTwist01", None, Neck),
        ("CC_Base_L_Thigh", Some(Left), Thigh),
        ("CC_Base_R_Calf", Some(Right), Shin),
        ("CC_Base_L_ToeBase", Some(Left), Toe),
        ("CC_Base_L_Upperarm", Some(Left), UpperArm),
        ("CC_Base_R_Forearm", Some(Right), ForeArm),
        ("CC_Base_L_ThighTwist01", None, Ignore),
        ("CC_Base_L_KneeShareBone", None, Ignore),
        ("CC_Base_BoneRoot", None, Root),
        // Daz / Poser.
        ("lShldr", Some(Left), Shoulder),
        ("rFoot", Some(Right), Foot),
        ("abdomen2", None, Spine),
        ("End Site of lFoot", None, Ignore),
    ];
    for &(n, s, r) in cases {
        assert_eq!(info(n), (s, r), "{n}");
    }
}
