//! Step 1: what a joint's name says it is (side and role), across the common vocabularies.

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Side {
    Left,
    Right,
}

/// What a name says a joint is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Role {
    /// A name that says nothing we use (or nothing left after stripping a prefix).
    Unknown,
    /// Fingers, twist/roll bones, end sites, face, props: contracted out of the hierarchy.
    Ignore,
    /// "root": the pelvis in CMU ASF, a dummy above the hips in Bandai-Namco.
    Root,
    Pelvis,
    Spine,
    Neck,
    Head,
    Collar,
    /// "shoulder": clavicle in HumanIK/Bandai-Namco, upper arm in Biped/Biovision/SMPL.
    Shoulder,
    UpperArm,
    ForeArm,
    Wrist,
    Hand,
    Thigh,
    Shin,
    Ankle,
    Foot,
    Toe,
}

#[derive(Clone, Debug)]
pub(super) struct NameInfo {
    pub(super) side: Option<Side>,
    pub(super) role: Role,
}

const PREFIXES: &[&str] = &[
    "mixamorig",
    "bip",
    "biped",
    "character",
    "joint",
    "jnt",
    "jt",
    "def",
    "org",
    "mch",
    "sk",
    "skel",
    "skeleton",
    "bone",
    "bn",
    "b",
    "rig",
    "armature",
    "cc",
    "base",
    "npc",
    "valvebiped",
    "smpl",
];

const IGNORE_WORDS: &[&str] = &[
    "thumb",
    "index",
    "middle",
    "ring",
    "pinky",
    "pinkie",
    "little",
    "finger",
    "fingers",
    "fingerbase",
    "twist",
    "roll",
    "end",
    "nub",
    "site",
    "top",
    "tip",
    "eye",
    "eyes",
    "jaw",
    "tongue",
    "teeth",
    "prop",
    "weapon",
    "sword",
    "gun",
    "pole",
    "target",
    "ctrl",
    "control",
    "helper",
    "breast",
    "hair",
    "ponytail",
    "cloth",
    "skirt",
    "cape",
    "hat",
    "helmet",
    "attach",
    "socket",
    "ear",
    "nose",
    "lip",
    "brow",
    "cheek",
    "lid",
    "eyelid",
    "heel",
    "tail",
    "wing",
    "null",
    "dummy",
    "reference",
    "share",
    "bend",
    "hold",
    "ik",
    "fk",
    "ikfk",
    "handthumb",
    "handindex",
    "handmiddle",
    "handring",
    "handpinky",
];

/// Split a name into lower-case words: separators, camelCase boundaries and letter/digit changes.
fn words(name: &str) -> Vec<String> {
    let local = name.rsplit([':', '|', '/']).next().unwrap_or(name);
    let chars: Vec<char> = local.chars().collect();
    let mut out: Vec<String> = Vec::new();
    let mut cur = String::new();
    for (i, &c) in chars.iter().enumerate() {
        if !c.is_alphanumeric() {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            continue;
        }
        if let Some(&prev) = cur.chars().last().as_ref() {
            let next = chars.get(i + 1).copied();
            let boundary = (prev.is_lowercase() && c.is_uppercase())
                || (prev.is_alphabetic() != c.is_alphabetic())
                || (prev.is_uppercase() && c.is_uppercase() && next.is_some_and(|n| n.is_lowercase()));
            if boundary {
                out.push(std::mem::take(&mut cur));
            }
        }
        cur.push(c);
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out.into_iter().map(|w| w.to_lowercase()).collect()
}

fn side_word(w: &str) -> Option<Side> {
    match w {
        "left" | "l" | "lt" | "lft" => Some(Side::Left),
        "right" | "r" | "rt" | "rgt" => Some(Side::Right),
        _ => None,
    }
}

/// Role of a base (words joined, digits removed). `sided` tells whether a side marker was found.
fn role_of(base: &str, sided: bool) -> Role {
    match base {
        "" => Role::Unknown,
        "root" => Role::Root,
        "hips" | "pelvis" | "hipcenter" | "hipscenter" | "cog" => Role::Pelvis,
        "hip" => {
            if sided {
                Role::Thigh
            } else {
                Role::Pelvis
            }
        }
        "spine" | "chest" | "upperchest" | "lowerback" | "upperback" | "thorax" | "abdomen" | "abdomenupper"
        | "abdomenlower" | "abdomen2" | "torso" | "waist" | "back" | "lowerneck" | "spinelower" | "spineupper"
        | "spinemid" | "midspine" => Role::Spine,
        "neck" | "upperneck" | "neckupper" => Role::Neck,
        "head" => Role::Head,
        "collar" | "clavicle" | "collarbone" | "clav" | "shoulderblade" | "scapula" => Role::Collar,
        // "Shldr": Daz/Poser's upper arm (under "lCollar").
        "shoulder" | "shldr" => Role::Shoulder,
        "upperarm" | "arm" | "humerus" | "uparm" | "bicep" | "armupper" => Role::UpperArm,
        "forearm" | "lowerarm" | "elbow" | "radius" | "ulna" | "lowarm" | "armlower" | "fore" => Role::ForeArm,
        "wrist" => Role::Wrist,
        "hand" | "palm" => Role::Hand,
        "upleg" | "upperleg" | "thigh" | "femur" | "legupper" | "uprleg" => Role::Thigh,
        "leg" | "lowerleg" | "knee" | "calf" | "shin" | "tibia" | "crus" | "lowleg" | "leglower" => Role::Shin,
        "ankle" => Role::Ankle,
        "foot" => Role::Foot,
        "toe" | "toes" | "toebase" | "ball" | "football" | "forefoot" => Role::Toe,
        _ => Role::Unknown,
    }
}

/// Normalise a joint name: strip namespaces and prefixes, find the side, classify the rest.
pub(super) fn classify(name: &str) -> NameInfo {
    let mut ws = words(name);
    // Tool prefixes (with their digits: "Bip01", "Character1_", "mixamorig1:"), while something follows.
    loop {
        if ws.len() >= 2 && PREFIXES.contains(&ws[0].as_str()) {
            ws.remove(0);
            while ws.len() >= 2 && ws[0].chars().all(|c| c.is_ascii_digit()) {
                ws.remove(0);
            }
            continue;
        }
        if ws.len() == 1 && PREFIXES.contains(&ws[0].as_str()) {
            // "Bip01" alone: the tool's dummy root.
            return NameInfo { side: None, role: Role::Unknown };
        }
        if ws.len() == 2 && PREFIXES.contains(&ws[0].as_str()) && ws[1].chars().all(|c| c.is_ascii_digit()) {
            return NameInfo { side: None, role: Role::Unknown };
        }
        break;
    }
    // Reallusion CC's neck bones are "CC_Base_NeckTwist01" and "CC_Base_NeckTwist02": a twist
    // word on the neck is still the neck (limb twist bones stay ignored).
    if ws.iter().any(|w| w == "neck") && ws.iter().any(|w| w == "twist") && !ws.iter().any(|w| w == "site") {
        return NameInfo { side: None, role: Role::Neck };
    }
    if ws.iter().any(|w| w == "site" || IGNORE_WORDS.contains(&w.as_str())) {
        return NameInfo { side: None, role: Role::Ignore };
    }
    let mut side = None;
    let mut rest: Vec<String> = Vec::new();
    for w in ws {
        match side_word(&w) {
            Some(s) if side.is_none() => side = Some(s),
            _ => rest.push(w),
        }
    }
    let base: String = rest.iter().filter(|w| !w.chars().all(|c| c.is_ascii_digit())).cloned().collect();
    let mut role = role_of(&base, side.is_some());
    if side.is_none() && role == Role::Unknown {
        // Fused side markers: "lfemur", "rhumerus", "leftupleg", "RHipJoint" (already split).
        for (pre, s) in [("left", Side::Left), ("right", Side::Right), ("l", Side::Left), ("r", Side::Right)] {
            if let Some(tail) = base.strip_prefix(pre) {
                let r = role_of(tail, true);
                if r != Role::Unknown {
                    side = Some(s);
                    role = r;
                    break;
                }
                if tail == "hipjoint" {
                    return NameInfo { side: Some(s), role: Role::Unknown };
                }
            }
        }
        // Fused finger names ("lfingers", "rthumb").
        for pre in ["l", "r", "left", "right"] {
            if let Some(tail) = base.strip_prefix(pre) {
                if IGNORE_WORDS.contains(&tail) {
                    return NameInfo { side: None, role: Role::Ignore };
                }
            }
        }
    }
    if base.starts_with("hand") && base.len() > 4 && IGNORE_WORDS.contains(&&base[4..]) {
        role = Role::Ignore;
    }
    // Blender (Rigify) splits a limb bone into segments "upper_arm.L", "upper_arm.L.001": the
    // numbered segments are twist bones inside the chain.
    if matches!(role, Role::UpperArm | Role::ForeArm | Role::Thigh | Role::Shin) && blender_segment(name) {
        role = Role::Ignore;
    }
    NameInfo { side, role }
}

/// Whether a name ends in Blender's duplicate suffix ".001" … ".999" (not ".000").
fn blender_segment(name: &str) -> bool {
    let b = name.as_bytes();
    b.len() > 4
        && b[b.len() - 4] == b'.'
        && b[b.len() - 3..].iter().all(u8::is_ascii_digit)
        && &b[b.len() - 3..] != b"000"
}

/// A role in words, for the mapping report.
pub(super) fn role_words(r: Role) -> &'static str {
    match r {
        Role::Unknown => "unknown",
        Role::Ignore => "ignored",
        Role::Root => "root",
        Role::Pelvis => "pelvis",
        Role::Spine => "spine",
        Role::Neck => "neck",
        Role::Head => "head",
        Role::Collar => "collar",
        Role::Shoulder => "shoulder",
        Role::UpperArm => "upper arm",
        Role::ForeArm => "forearm",
        Role::Wrist => "wrist",
        Role::Hand => "hand",
        Role::Thigh => "thigh",
        Role::Shin => "shin",
        Role::Ankle => "ankle",
        Role::Foot => "foot",
        Role::Toe => "toe",
    }
}
