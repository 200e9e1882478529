//! Mapping of any humanoid source skeleton onto the 22 joints, with no per-rig table.
//!
//! A source skeleton is a list of joint names with parents, plus the global positions of its
//! joints in one frame (source units and axes). [`map_skeleton`] decides, for each of our 22
//! joints, which source joint (or which interpolation between two source joints) gives its
//! position, detects the length unit and the up axis, and returns a [`RigMap`] that turns every
//! later frame of global source positions into a [`Pose`] (metres, Y up).
//!
//! How the mapping is decided:
//! 1. Names: namespaces and tool prefixes are stripped (`mixamorig:`, `Bip01 `, `Character1_`,
//!    `joint_`...), names are split into lower-case words (separators, camelCase, digits), side
//!    markers are found in any position (`Left`, `L`, `_l`, `.L`, `l_`, fused `lfemur`), and the
//!    rest is matched against the common vocabularies (ours, Bandai-Namco, HumanIK/Mixamo,
//!    Biped/cgspeed, Biovision, SMPL, CMU ASF, UE/Blender). Fingers, twist/roll bones, end
//!    sites, face and prop joints are ignored (contracted out of the hierarchy).
//! 2. Anchors from names: pelvis, the two ankles, the two wrists and the head. The limbs follow
//!    from the hierarchy: knee = parent of the ankle, hip = parent of the knee, elbow = parent of
//!    the wrist, upper arm = parent of the elbow, collar = parent of the upper arm unless that
//!    joint is on the pelvis-to-head path (this resolves "Shoulder" meaning clavicle in
//!    HumanIK/Bandai-Namco but upper arm in Biped). The spine joints are the pelvis-to-head path;
//!    spine joints the source lacks are interpolated along it.
//! 3. Where names do not decide (missing anchors), the hierarchy and first-frame geometry do: the
//!    pelvis is the first joint where two unbranched leg chains and a branching spine meet, the
//!    arms are the two longest branches of the first branching joint up the spine, the remaining
//!    branch is the neck and head; left and right come from the side each chain sits on relative
//!    to the facing direction (from the feet).
//! 4. The unit comes from the figure's standing height estimated from pose-independent bone
//!    lengths (legs plus spine), the up axis from the feet-to-head direction (snapped to ±X/±Y/±Z).
//! 5. The pelvis is the deepest joint named as the pelvis above both legs *and* the head, else
//!    the joint where legs and spine meet: Reallusion CC (`CC_Base_Hip` → `CC_Base_Pelvis` →
//!    thighs beside `CC_Base_Hip` → `CC_Base_Waist` → spine) and Daz (`hip` → `pelvis`) map to
//!    the hip joint, the leg-only "pelvis" is listed as ignored.
//! 6. Geometry is decided by a real frame: [`map_skeleton_frames`] takes candidate frames and uses
//!    the first whose pose is an upright humanoid (the all-zero pose of a rig with bone-local rest
//!    axes has the legs pointing up and is passed over, with a warning).
//! 7. A foot without a toe joint takes its End Site as the toe (BVH End Sites travel as flagged
//!    pseudo-joints), unless that End Site turns back up along the shin or has an implausible
//!    length; without a usable one the toe is estimated ahead of the ankle ([`toe_estimate`]),
//!    with a warning. The report says, per joint, which rule placed it.
//!
//! This module knows nothing of file formats: the BVH and ASF/AMC readers build a
//! [`SourceSkeleton`] and global positions and call [`map_skeleton`].

use std::fmt;

use serde::Serialize;

use crate::error::{MotionError, Result};
use crate::quat::{add, cross, dot, lerp, norm, normalize, scale, sub, Vec3};
use crate::skeleton::{Pose, JOINT_NAMES, NUM_JOINTS, TARGET_LENGTHS};

/// A source skeleton: `names[i]` with `parents[i]` (`None` for a root), in any joint order.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceSkeleton {
    pub names: Vec<String>,
    pub parents: Vec<Option<usize>>,
}

/// Where one of our joints comes from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum JointSource {
    /// The position of source joint `i`.
    Joint(usize),
    /// `(1 - t)·P_a + t·P_b` of source joints `a`, `b`.
    Lerp { a: usize, b: usize, t: f32 },
    /// A toe the source lacks, estimated from the foot's geometry: [`toe_estimate`] of the ankle
    /// `ankle`, the hip line `left_hip` → `right_hip` and the source's up direction `up`, with a
    /// toe bone of `length` source units.
    Ahead { ankle: usize, left_hip: usize, right_hip: usize, up: Vec3, length: f32 },
}

/// Forward and downward parts of an estimated toe bone, as fractions of its length: the toe
/// points where the figure faces, tilted 22.5° down (a foot standing flat, ankle above the ball).
pub const TOE_AHEAD: (f32, f32) = (0.9239, 0.3827);

/// Where a toe sits when the rig has none (nor an End Site on the foot): `length` ahead of the
/// ankle, in the facing direction (perpendicular to the hip line, horizontal) and tilted down by
/// [`TOE_AHEAD`]. Any units; `up` is the unit up direction in the same axes.
pub fn toe_estimate(ankle: Vec3, left_hip: Vec3, right_hip: Vec3, up: Vec3, length: f32) -> Vec3 {
    let across = sub(left_hip, right_hip);
    let across = sub(across, scale(up, dot(across, up)));
    let fwd = cross(across, up);
    let n = norm(fwd);
    if n <= 0.0 || !n.is_finite() {
        return add(ankle, scale(up, -length));
    }
    let fwd = scale(fwd, 1.0 / n);
    add(ankle, add(scale(fwd, length * TOE_AHEAD.0), scale(up, -length * TOE_AHEAD.1)))
}

/// Detected length unit of the source.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Unit {
    Metre,
    Centimetre,
    Millimetre,
    Inch,
    /// No standard unit fits the figure's height: scaled so the figure has the reference size.
    Arbitrary,
}

impl Unit {
    pub fn name(self) -> &'static str {
        match self {
            Unit::Metre => "m",
            Unit::Centimetre => "cm",
            Unit::Millimetre => "mm",
            Unit::Inch => "in",
            Unit::Arbitrary => "arbitrary",
        }
    }
    /// Source units per metre for a standard unit.
    fn per_metre(self) -> Option<f32> {
        match self {
            Unit::Metre => Some(1.0),
            Unit::Centimetre => Some(100.0),
            Unit::Millimetre => Some(1000.0),
            Unit::Inch => Some(1.0 / 0.0254),
            Unit::Arbitrary => None,
        }
    }
}

/// The source's up axis (the world axis closest to the feet-to-head direction).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum UpAxis {
    PosX,
    NegX,
    PosY,
    NegY,
    PosZ,
    NegZ,
}

impl UpAxis {
    pub fn name(self) -> &'static str {
        match self {
            UpAxis::PosX => "+X",
            UpAxis::NegX => "-X",
            UpAxis::PosY => "+Y",
            UpAxis::NegY => "-Y",
            UpAxis::PosZ => "+Z",
            UpAxis::NegZ => "-Z",
        }
    }
    fn from_dir(d: Vec3) -> UpAxis {
        let (mut best, mut axis) = (0usize, 0usize);
        let mut m = -1.0f32;
        for (i, v) in d.iter().enumerate() {
            if v.abs() > m {
                m = v.abs();
                axis = i;
                best = if *v >= 0.0 { 0 } else { 1 };
            }
        }
        match (axis, best) {
            (0, 0) => UpAxis::PosX,
            (0, _) => UpAxis::NegX,
            (1, 0) => UpAxis::PosY,
            (1, _) => UpAxis::NegY,
            (2, 0) => UpAxis::PosZ,
            _ => UpAxis::NegZ,
        }
    }
    fn unit(self) -> Vec3 {
        match self {
            UpAxis::PosX => [1.0, 0.0, 0.0],
            UpAxis::NegX => [-1.0, 0.0, 0.0],
            UpAxis::PosY => [0.0, 1.0, 0.0],
            UpAxis::NegY => [0.0, -1.0, 0.0],
            UpAxis::PosZ => [0.0, 0.0, 1.0],
            UpAxis::NegZ => [0.0, 0.0, -1.0],
        }
    }
    /// Proper rotation (row-major) taking this axis to +Y; Z-up `(x, y, z)` becomes `(x, z, −y)`.
    fn to_y_up(self) -> [[f32; 3]; 3] {
        match self {
            UpAxis::PosY => [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            UpAxis::NegY => [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]],
            UpAxis::PosZ => [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]],
            UpAxis::NegZ => [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
            UpAxis::PosX => [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            UpAxis::NegX => [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        }
    }
}

/// How one of our joints was decided.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Decided {
    /// By the joint's name.
    Name,
    /// By its place in the hierarchy relative to named joints (e.g. the parent of the ankle).
    Hierarchy,
    /// By hierarchy and first-frame geometry alone (names did not help).
    Geometry,
    /// Interpolated between two source joints.
    Interpolated,
    /// The End Site of the joint above (a toe taken from the foot's End Site).
    EndSite,
    /// Estimated from the geometry of nearby joints (a toe ahead of the ankle), with a warning.
    Estimated,
}

impl Decided {
    pub fn name(self) -> &'static str {
        match self {
            Decided::Name => "name",
            Decided::Hierarchy => "hierarchy",
            Decided::Geometry => "geometry",
            Decided::Interpolated => "interpolation",
            Decided::EndSite => "end site",
            Decided::Estimated => "estimate",
        }
    }
}

/// One row of the mapping report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JointReport {
    /// Our joint name (`JOINT_NAMES`).
    pub joint: String,
    /// The source joint name, or `interpolated (A, B, t)`.
    pub source: String,
    pub decided: Decided,
    /// The rule that placed the joint, in words ("parent of the ankle", "End Site of LeftAnkle
    /// (no toe joint)", "where the legs and the spine meet"...).
    pub rule: String,
}

/// What [`map_skeleton`] decided, for people (`Display`) and programs (`Serialize`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MappingReport {
    /// 22 rows, in our joint order.
    pub joints: Vec<JointReport>,
    pub unit: Unit,
    /// Source units per metre (100 for cm; for `Arbitrary` the fitted value).
    pub units_per_metre: f32,
    pub up_axis: UpAxis,
    /// Estimated standing height of the figure, metres after scaling.
    pub height_m: f32,
    /// The same, in source units.
    pub height_source_units: f32,
    /// Source joints not used (fingers, twist bones, props, end sites, dummies...).
    pub ignored: Vec<String>,
    /// From [`map_skeleton`] alone: frame 0 looks like a T-pose reference frame (arms
    /// horizontal). After a file import ([`crate::io::bvh::bvh_to_motion`]): whether the importer
    /// skipped frame 0 as a reference frame (see `first_frame`).
    pub skip_first_frame: bool,
    /// The source frame whose pose decided the geometry (up axis, facing, left/right, chest).
    pub geometry_frame: usize,
    /// What the importer did with frame 0 and why (empty from [`map_skeleton`] alone).
    pub first_frame: String,
    pub warnings: Vec<String>,
}

impl fmt::Display for MappingReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{:<16} {:<40} {:<14} rule", "joint", "source", "decided by")?;
        for r in &self.joints {
            writeln!(f, "{:<16} {:<40} {:<14} {}", r.joint, r.source, r.decided.name(), r.rule)?;
        }
        let unit = match self.unit {
            Unit::Arbitrary => format!("arbitrary ({:.4} source units per metre)", self.units_per_metre),
            u => format!("{} ({} per metre)", u.name(), self.units_per_metre),
        };
        writeln!(f, "unit: {unit}")?;
        writeln!(f, "up axis: {} (output: metres, +Y up)", self.up_axis.name())?;
        writeln!(f, "standing height: {:.3} m ({:.2} source units)", self.height_m, self.height_source_units)?;
        if !self.ignored.is_empty() {
            writeln!(f, "ignored source joints ({}): {}", self.ignored.len(), self.ignored.join(", "))?;
        }
        writeln!(f, "geometry (up axis, facing, left/right) from source frame {}", self.geometry_frame)?;
        if !self.first_frame.is_empty() {
            writeln!(f, "first frame: {}", self.first_frame)?;
        } else if self.skip_first_frame {
            writeln!(f, "first frame: looks like a T-pose reference frame (skip_first_frame suggested)")?;
        }
        if self.warnings.is_empty() {
            writeln!(f, "warnings: none")?;
        } else {
            for w in &self.warnings {
                writeln!(f, "warning: {w}")?;
            }
        }
        Ok(())
    }
}

/// The decided mapping: turns global source positions into our 22 joints (metres, Y up).
#[derive(Clone, Debug, PartialEq)]
pub struct RigMap {
    sources: [JointSource; NUM_JOINTS],
    decided: [Decided; NUM_JOINTS],
    rules: Vec<String>,
    names: Vec<String>,
    /// Source axes to Y up (row-major, proper rotation).
    rot: [[f32; 3]; 3],
    /// Metres per source unit.
    to_metres: f32,
    unit: Unit,
    up: UpAxis,
    height_units: f32,
    ignored: Vec<String>,
    skip_first_frame: bool,
    geometry_frame: usize,
    first_frame: String,
    warnings: Vec<String>,
}

impl RigMap {
    /// Our 22 joints for one frame of global source positions (`frame_global[i]` = joint `i` of
    /// the skeleton given to [`map_skeleton`], source units and axes). Positions are not
    /// re-centred: the root trajectory is kept. A frame shorter than the skeleton yields NaN for
    /// the joints it lacks; use [`RigMap::try_apply`] to get an error instead.
    pub fn apply(&self, frame_global: &[Vec3]) -> Pose {
        let get = |i: usize| frame_global.get(i).copied().unwrap_or([f32::NAN; 3]);
        std::array::from_fn(|j| {
            let p = match self.sources[j] {
                JointSource::Joint(i) => get(i),
                JointSource::Lerp { a, b, t } => lerp(get(a), get(b), t),
                JointSource::Ahead { ankle, left_hip, right_hip, up, length } => {
                    toe_estimate(get(ankle), get(left_hip), get(right_hip), up, length)
                }
            };
            let r = &self.rot;
            scale([dot(r[0], p), dot(r[1], p), dot(r[2], p)], self.to_metres)
        })
    }

    /// [`RigMap::apply`] with a check of the frame's length.
    pub fn try_apply(&self, frame_global: &[Vec3]) -> Result<Pose> {
        if frame_global.len() != self.names.len() {
            return Err(MotionError::Mapping(format!(
                "frame has {} joint positions, the skeleton has {} joints",
                frame_global.len(),
                self.names.len()
            )));
        }
        Ok(self.apply(frame_global))
    }

    /// Where each of our joints comes from (indices into the source skeleton).
    pub fn sources(&self) -> &[JointSource; NUM_JOINTS] {
        &self.sources
    }

    pub fn unit(&self) -> Unit {
        self.unit
    }

    pub fn up_axis(&self) -> UpAxis {
        self.up
    }

    /// Metres per source unit.
    pub fn metres_per_unit(&self) -> f32 {
        self.to_metres
    }

    pub fn report(&self) -> MappingReport {
        let joints = (0..NUM_JOINTS)
            .map(|j| JointReport {
                joint: JOINT_NAMES[j].to_string(),
                source: match self.sources[j] {
                    JointSource::Joint(i) => self.names[i].clone(),
                    JointSource::Lerp { a, b, t } => {
                        format!("interpolated ({}, {}, {:.3})", self.names[a], self.names[b], t)
                    }
                    JointSource::Ahead { ankle, .. } => format!("ahead of {}", self.names[ankle]),
                },
                decided: self.decided[j],
                rule: self.rules[j].clone(),
            })
            .collect();
        MappingReport {
            joints,
            unit: self.unit,
            units_per_metre: 1.0 / self.to_metres,
            up_axis: self.up,
            height_m: self.height_units * self.to_metres,
            height_source_units: self.height_units,
            ignored: self.ignored.clone(),
            skip_first_frame: self.skip_first_frame,
            geometry_frame: self.geometry_frame,
            first_frame: self.first_frame.clone(),
            warnings: self.warnings.clone(),
        }
    }

    /// Records what an importer did with frame 0 (`skipped`, and why in `note`).
    pub fn set_first_frame(&mut self, skipped: bool, note: impl Into<String>) {
        self.skip_first_frame = skipped;
        self.first_frame = note.into();
    }

    /// Adds a warning to the report.
    pub fn warn(&mut self, w: impl Into<String>) {
        self.warnings.push(w.into());
    }
}

// ---------------------------------------------------------------------------------------------
// Names

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

/// What a name says a joint is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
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
struct NameInfo {
    side: Option<Side>,
    role: Role,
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
fn classify(name: &str) -> NameInfo {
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

// ---------------------------------------------------------------------------------------------
// Hierarchy helpers

struct Tree<'a> {
    n: usize,
    info: Vec<NameInfo>,
    /// Parent after contracting ignored joints.
    eparent: Vec<Option<usize>>,
    echildren: Vec<Vec<usize>>,
    depth: Vec<usize>,
    pos: &'a [Vec3],
    names: &'a [String],
    /// Raw parents (before contraction).
    parents: &'a [Option<usize>],
    /// Pseudo-joints that are End Sites (never mapped, except a foot's as its toe).
    end_site: Vec<bool>,
}

impl<'a> Tree<'a> {
    fn ignored(&self, i: usize) -> bool {
        self.info[i].role == Role::Ignore
    }
    fn is_ancestor(&self, a: usize, mut j: usize) -> bool {
        // a is a (contracted) ancestor of j, or j itself
        loop {
            if j == a {
                return true;
            }
            match self.eparent[j] {
                Some(p) => j = p,
                None => return false,
            }
        }
    }
    fn path_up(&self, from: usize, to: usize) -> Option<Vec<usize>> {
        // from (inclusive) up to `to` (inclusive), or None if `to` is not an ancestor
        let mut v = vec![from];
        let mut j = from;
        while j != to {
            j = self.eparent[j]?;
            v.push(j);
        }
        Some(v)
    }
    fn dist(&self, a: usize, b: usize) -> f32 {
        norm(sub(self.pos[a], self.pos[b]))
    }
    fn name(&self, i: usize) -> &str {
        &self.names[i]
    }
    fn lca(&self, a: usize, b: usize) -> Option<usize> {
        let mut x = a;
        loop {
            if self.is_ancestor(x, b) {
                return Some(x);
            }
            x = self.eparent[x]?;
        }
    }
    fn subtree_size(&self, j: usize) -> usize {
        1 + self.echildren[j].iter().map(|&c| self.subtree_size(c)).sum::<usize>()
    }
}

fn build_tree<'a>(skel: &'a SourceSkeleton, pos: &'a [Vec3], end_sites: &[bool]) -> Result<Tree<'a>> {
    let n = skel.names.len();
    if !end_sites.is_empty() && end_sites.len() != n {
        return Err(MotionError::Mapping(format!("{n} joint names but {} End Site flags", end_sites.len())));
    }
    let end_site: Vec<bool> = (0..n).map(|i| end_sites.get(i).copied().unwrap_or(false)).collect();
    if skel.parents.len() != n {
        return Err(MotionError::Mapping(format!("{} joint names but {} parents", n, skel.parents.len())));
    }
    if pos.len() != n {
        return Err(MotionError::Mapping(format!(
            "skeleton has {} joints but the first frame has {} positions",
            n,
            pos.len()
        )));
    }
    for (i, p) in skel.parents.iter().enumerate() {
        if let Some(p) = *p {
            if p >= n || p == i {
                return Err(MotionError::Mapping(format!(
                    "joint {} ({}) has invalid parent index {p}",
                    i, skel.names[i]
                )));
            }
        }
        if pos[i].iter().any(|v| !v.is_finite()) {
            return Err(MotionError::Mapping(format!(
                "joint {} ({}) has a non-finite position in the first frame",
                i, skel.names[i]
            )));
        }
    }
    // Depths; reject cycles.
    let mut depth = vec![usize::MAX; n];
    for i in 0..n {
        let mut chain = vec![];
        let mut j = i;
        while depth[j] == usize::MAX {
            chain.push(j);
            if chain.len() > n {
                return Err(MotionError::Mapping(format!("the hierarchy has a cycle through joint {}", skel.names[i])));
            }
            match skel.parents[j] {
                Some(p) => j = p,
                None => break,
            }
        }
        let mut d = if depth[j] == usize::MAX { 0 } else { depth[j] + 1 };
        if depth[j] == usize::MAX {
            // j is a root still in chain (last element)
            d = 0;
        }
        for &c in chain.iter().rev() {
            if depth[c] == usize::MAX {
                depth[c] = d;
                d += 1;
            }
        }
    }
    let info: Vec<NameInfo> = skel
        .names
        .iter()
        .zip(&end_site)
        .map(|(s, &e)| if e { NameInfo { side: None, role: Role::Ignore } } else { classify(s) })
        .collect();
    let eparent: Vec<Option<usize>> = (0..n)
        .map(|i| {
            let mut p = skel.parents[i];
            while let Some(q) = p {
                if info[q].role != Role::Ignore {
                    break;
                }
                p = skel.parents[q];
            }
            p
        })
        .collect();
    let mut echildren = vec![Vec::new(); n];
    for i in 0..n {
        if info[i].role == Role::Ignore {
            continue;
        }
        if let Some(p) = eparent[i] {
            echildren[p].push(i);
        }
    }
    Ok(Tree { n, info, eparent, echildren, depth, pos, names: &skel.names, parents: &skel.parents, end_site })
}

// ---------------------------------------------------------------------------------------------
// The mapping

/// A limb as found: source joints and how they were decided.
#[derive(Clone, Debug)]
struct Leg {
    hip: usize,
    knee: usize,
    ankle: usize,
    toe: Option<usize>,
    how: Decided,
}

#[derive(Clone, Debug)]
struct Arm {
    /// `None`: the upper arm hangs directly on the spine.
    collar: Option<usize>,
    shoulder: usize,
    elbow: usize,
    wrist: usize,
    how: Decided,
}

struct Found {
    pelvis: usize,
    legs: [Leg; 2],
    arms: [Arm; 2],
    head: usize,
    /// Whether the two legs/arms are already known to be [left, right] (from names).
    sided: bool,
    how_trunk: Decided,
    /// Which rule chose the pelvis, in words.
    pelvis_rule: String,
}

/// Map a source skeleton onto the 22 joints from its names, hierarchy and first frame
/// (`first_frame_global[i]` = global position of joint `i`, source units and axes).
pub fn map_skeleton(skel: &SourceSkeleton, first_frame_global: &[Vec3]) -> Result<RigMap> {
    map_skeleton_frames(skel, &[], &[(0, first_frame_global)])
}

/// [`map_skeleton`] with what a file format knows beyond names and parents:
/// - `end_sites[i]`: joint `i` is an End Site pseudo-joint (a BVH leaf marker), never mapped
///   itself but taken as the toe of a foot that has no toe joint (empty: none);
/// - `frames`: candidate frames `(source frame number, global positions)`, in order of
///   preference. The first whose pose is an upright humanoid decides the geometry (up axis,
///   facing, left/right, chest); a frame that is not (the all-zero pose of a rig with bone-local
///   rest axes has the legs pointing up) is passed over with a warning. Names and hierarchy do not
///   depend on the frame.
pub fn map_skeleton_frames(skel: &SourceSkeleton, end_sites: &[bool], frames: &[(usize, &[Vec3])]) -> Result<RigMap> {
    if frames.is_empty() {
        return Err(MotionError::Mapping("no frame to decide the geometry from".into()));
    }
    let mut passed: Vec<String> = Vec::new();
    let mut first_err = None;
    for &(k, pos) in frames {
        match map_one_frame(skel, pos, end_sites) {
            Ok(mut m) => {
                m.geometry_frame = k;
                if !passed.is_empty() {
                    let w =
                        format!("{}; geometry (up axis, facing, left/right) decided from frame {k}", passed.join("; "));
                    m.warnings.insert(0, w);
                }
                return Ok(m);
            }
            Err(e) => {
                // Structural problems (cycles, bad indices, missing names) do not depend on the
                // frame: only geometric refusals are worth another frame.
                let msg = e.to_string();
                let geometric = msg.contains("upright")
                    || msg.contains("does not go down")
                    || msg.contains("coincide")
                    || msg.contains("below the pelvis")
                    || msg.contains("zero length");
                passed.push(format!(
                    "frame {k} is not an upright humanoid pose ({})",
                    msg.trim_start_matches("cannot map skeleton: ")
                ));
                if first_err.is_none() {
                    first_err = Some(e);
                }
                if !geometric {
                    break;
                }
            }
        }
    }
    let e = first_err.expect("at least one frame was tried");
    if frames.len() > 1 && passed.len() > 1 {
        let tried: Vec<String> = frames.iter().take(passed.len()).map(|f| f.0.to_string()).collect();
        return Err(MotionError::Mapping(format!(
            "{} (frames tried: {})",
            e.to_string().trim_start_matches("cannot map skeleton: "),
            tried.join(", ")
        )));
    }
    Err(e)
}

fn map_one_frame(skel: &SourceSkeleton, first_frame_global: &[Vec3], end_sites: &[bool]) -> Result<RigMap> {
    let tree = build_tree(skel, first_frame_global, end_sites)?;
    if tree.n == 0 {
        return Err(MotionError::Mapping("the skeleton has no joints".into()));
    }
    let mut warnings = Vec::new();
    let found = match by_names(&tree, &mut warnings) {
        Ok(f) => f,
        Err(name_problem) => match by_structure(&tree) {
            Ok(f) => {
                warnings.push(format!("names did not decide ({name_problem}); mapped by hierarchy and geometry"));
                f
            }
            Err(struct_problem) => {
                return Err(MotionError::Mapping(format!(
                    "not a humanoid: by names, {name_problem}; by hierarchy and geometry, {struct_problem}"
                )))
            }
        },
    };
    assemble(&tree, found, warnings)
}

/// Non-ignored joints with one of `roles` and side `side`, shallowest first.
fn candidates(t: &Tree, roles: &[Role], side: Option<Side>) -> Vec<usize> {
    let mut v: Vec<usize> = (0..t.n).filter(|&i| roles.contains(&t.info[i].role) && t.info[i].side == side).collect();
    v.sort_by_key(|&i| (roles.iter().position(|r| *r == t.info[i].role), t.depth[i], i));
    v
}

fn by_names(t: &Tree, warnings: &mut Vec<String>) -> std::result::Result<Found, String> {
    let mut missing = Vec::new();
    let mut heads = {
        let mut h = candidates(t, &[Role::Head], None);
        h.extend(candidates(t, &[Role::Head], Some(Side::Left)));
        h.extend(candidates(t, &[Role::Head], Some(Side::Right)));
        h
    };
    if heads.is_empty() {
        // Rigify names the whole trunk "spine", "spine.001" … "spine.006": the top of a chain of
        // at least five spine-named joints is the head.
        let spines: Vec<usize> =
            (0..t.n).filter(|&i| t.info[i].role == Role::Spine && t.info[i].side.is_none()).collect();
        let chain_len = |top: usize| {
            let mut n = 1;
            let mut j = t.eparent[top];
            while let Some(q) = j {
                if t.info[q].role != Role::Spine {
                    break;
                }
                n += 1;
                j = t.eparent[q];
            }
            n
        };
        let tops: Vec<usize> = spines
            .iter()
            .copied()
            .filter(|&i| !t.echildren[i].iter().any(|&c| t.info[c].role == Role::Spine))
            .collect();
        if let Some(&top) = tops.iter().filter(|&&i| chain_len(i) >= 5).max_by_key(|&&i| (chain_len(i), t.depth[i])) {
            warnings.push(format!(
                "no joint is named as the head: the top of the spine-named chain ({}) is taken as the head",
                t.name(top)
            ));
            heads.push(top);
        }
    }
    let sides = [(Side::Left, "left"), (Side::Right, "right")];
    let ankles: Vec<Vec<usize>> =
        sides.iter().map(|&(s, _)| candidates(t, &[Role::Ankle, Role::Foot], Some(s))).collect();
    let wrists: Vec<Vec<usize>> =
        sides.iter().map(|&(s, _)| candidates(t, &[Role::Wrist, Role::Hand], Some(s))).collect();
    for (k, &(_, side)) in sides.iter().enumerate() {
        if ankles[k].is_empty() {
            missing.push(format!("{side} ankle/foot"));
        }
    }
    for (k, &(_, side)) in sides.iter().enumerate() {
        if wrists[k].is_empty() {
            missing.push(format!("{side} wrist/hand"));
        }
    }
    if heads.is_empty() {
        missing.push("head".into());
    }
    if !missing.is_empty() {
        return Err(format!("no joint named as {}", missing.join(", ")));
    }
    // Legs: the shallowest named ankle whose parent and grandparent make a leg.
    let mut legs = Vec::new();
    for (k, &(_, side)) in sides.iter().enumerate() {
        let mut first_err = None;
        let mut got = None;
        for &a in &ankles[k] {
            match leg_from_ankle(t, a, side) {
                Ok(l) => {
                    got = Some(l);
                    break;
                }
                Err(e) => {
                    first_err.get_or_insert(e);
                }
            }
        }
        legs.push(got.ok_or_else(|| first_err.unwrap_or_default())?);
    }
    let (leg_l, leg_r) = (legs[0].clone(), legs[1].clone());
    // Pelvis: the deepest joint named as pelvis above both hips and the head; else the common
    // ancestor of the hips and the head. Reallusion CC and Daz rigs hang the legs on a "pelvis"
    // beside the spine ("CC_Base_Hip" → "CC_Base_Pelvis" → thighs, "CC_Base_Hip" → "CC_Base_Waist"
    // → spine): our pelvis is where the two meet.
    let lca = t.lca(leg_l.hip, leg_r.hip).ok_or("the two legs are in separate hierarchies")?;
    let above_head = |i: usize| heads.iter().any(|&h| h != i && t.is_ancestor(i, h));
    let named_legs: Vec<usize> =
        (0..t.n).filter(|&i| t.info[i].role == Role::Pelvis && t.is_ancestor(i, lca)).collect();
    let named: Vec<usize> = named_legs.iter().copied().filter(|&i| above_head(i)).collect();
    let legs_pelvis = named_legs.iter().copied().max_by_key(|&i| t.depth[i]);
    let (pelvis, pelvis_rule) = match named.iter().max_by_key(|&&i| t.depth[i]) {
        Some(&p) if legs_pelvis == Some(p) => (p, "named as the pelvis, above both legs and the spine".to_string()),
        Some(&p) => {
            let lp = legs_pelvis.unwrap();
            (p, format!("named as the pelvis; {} carries only the legs, beside the spine", t.name(lp)))
        }
        None => {
            let meet = heads.iter().find_map(|&h| t.lca(lca, h).filter(|&m| m != h));
            match meet {
                Some(m) if m == lca => (m, "common ancestor of the two hips".to_string()),
                Some(m) => (m, format!("where the legs ({}) and the spine meet", t.name(lca))),
                None => (lca, "common ancestor of the two hips".to_string()),
            }
        }
    };
    let head = *heads
        .iter()
        .find(|&&h| h != pelvis && t.is_ancestor(pelvis, h))
        .ok_or_else(|| format!("no joint named as the head is below the pelvis ({})", t.name(pelvis)))?;
    let spine_path = t.path_up(head, pelvis).ok_or("no path from the head to the pelvis")?;
    let mut arms = Vec::new();
    for (k, &(_, side)) in sides.iter().enumerate() {
        let mut first_err = None;
        let mut got = None;
        for &w in &wrists[k] {
            match arm_from_wrist(t, w, &spine_path, side) {
                Ok(a) => {
                    got = Some(a);
                    break;
                }
                Err(e) => {
                    first_err.get_or_insert(e);
                }
            }
        }
        arms.push(got.ok_or_else(|| first_err.unwrap_or_default())?);
    }
    let (arm_l, arm_r) = (arms[0].clone(), arms[1].clone());
    if leg_l.hip == leg_r.hip || arm_l.wrist == arm_r.wrist {
        return Err("left and right limbs share joints".into());
    }
    Ok(Found {
        pelvis,
        legs: [leg_l, leg_r],
        arms: [arm_l, arm_r],
        head,
        sided: true,
        how_trunk: Decided::Name,
        pelvis_rule,
    })
}

fn leg_from_ankle(t: &Tree, ankle: usize, side: &str) -> std::result::Result<Leg, String> {
    let knee = t.eparent[ankle].ok_or(format!("the {side} ankle ({}) has no parent", t.name(ankle)))?;
    let hip = t.eparent[knee].ok_or(format!("the {side} knee ({}) has no parent", t.name(knee)))?;
    for (j, what) in [(knee, "knee"), (hip, "hip")] {
        if matches!(t.info[j].role, Role::Pelvis | Role::Root | Role::Spine | Role::Ankle | Role::Foot) {
            return Err(format!("the {side} {what} would be {}, which is not a leg joint", t.name(j)));
        }
    }
    let toe = pick_toe(t, ankle);
    Ok(Leg { hip, knee, ankle, toe, how: Decided::Hierarchy })
}

fn pick_toe(t: &Tree, ankle: usize) -> Option<usize> {
    let kids = &t.echildren[ankle];
    if let Some(&c) = kids.iter().find(|&&c| matches!(t.info[c].role, Role::Toe | Role::Foot)) {
        return Some(c);
    }
    if kids.len() == 1 {
        return Some(kids[0]);
    }
    // Farthest child, if any.
    kids.iter().copied().max_by(|&a, &b| t.dist(a, ankle).total_cmp(&t.dist(b, ankle)))
}

fn arm_from_wrist(t: &Tree, wrist: usize, spine: &[usize], side: &str) -> std::result::Result<Arm, String> {
    let elbow = t.eparent[wrist].ok_or(format!("the {side} wrist ({}) has no parent", t.name(wrist)))?;
    let shoulder = t.eparent[elbow].ok_or(format!("the {side} elbow ({}) has no parent", t.name(elbow)))?;
    for (j, what) in [(elbow, "elbow"), (shoulder, "upper arm")] {
        if spine.contains(&j)
            || matches!(t.info[j].role, Role::Pelvis | Role::Root | Role::Spine | Role::Neck | Role::Head)
        {
            return Err(format!("the {side} {what} would be {}, which is not an arm joint", t.name(j)));
        }
    }
    let c = t.eparent[shoulder].ok_or(format!("the {side} upper arm ({}) has no parent", t.name(shoulder)))?;
    let collar = if spine.contains(&c) { None } else { Some(c) };
    Ok(Arm { collar, shoulder, elbow, wrist, how: Decided::Hierarchy })
}

/// Unbranched chain starting at `j` (following single children), including `j`.
fn chain_from(t: &Tree, j: usize) -> (Vec<usize>, bool) {
    let mut v = vec![j];
    let mut k = j;
    loop {
        match t.echildren[k].len() {
            0 => return (v, false),
            1 => {
                k = t.echildren[k][0];
                v.push(k);
            }
            _ => return (v, true),
        }
    }
}

fn by_structure(t: &Tree) -> std::result::Result<Found, String> {
    // Hub: the shallowest joint with ≥ 3 branches, two of them unbranched chains of ≥ 3 joints.
    let mut order: Vec<usize> = (0..t.n).filter(|&i| !t.ignored(i)).collect();
    order.sort_by_key(|&i| (t.depth[i], i));
    for &hub in &order {
        let kids = &t.echildren[hub];
        if kids.len() < 3 {
            continue;
        }
        let mut legs = Vec::new();
        let mut trunks = Vec::new();
        for &c in kids {
            let (ch, branched) = chain_from(t, c);
            if !branched && ch.len() >= 3 {
                legs.push(ch);
            } else if branched {
                trunks.push(c);
            }
        }
        if legs.len() < 2 || trunks.is_empty() {
            continue;
        }
        // The spine: the largest branching subtree.
        let spine_root = *trunks.iter().max_by_key(|&&c| t.subtree_size(c)).unwrap();
        // Chest: first joint with ≥ 3 branches going up from spine_root.
        let mut chest = spine_root;
        loop {
            let k = &t.echildren[chest];
            if k.len() >= 3 {
                break;
            }
            if k.len() != 1 {
                return Err(format!(
                    "the spine above {} forks into {} branches, not neck and two arms",
                    t.name(hub),
                    k.len()
                ));
            }
            chest = k[0];
        }
        // Branch reach: longest path length to a leaf.
        fn reach(t: &Tree, j: usize) -> f32 {
            t.echildren[j].iter().map(|&c| t.dist(j, c) + reach(t, c)).fold(0.0, f32::max)
        }
        let mut br: Vec<(usize, f32)> =
            t.echildren[chest].iter().map(|&c| (c, t.dist(chest, c) + reach(t, c))).collect();
        br.sort_by(|a, b| b.1.total_cmp(&a.1));
        let arm_of = |c: usize| -> std::result::Result<Arm, String> {
            let (ch, _) = chain_from(t, c);
            match ch.len() {
                0..=2 => Err(format!("the branch {} of {} is too short for an arm", t.name(c), t.name(chest))),
                3 => Ok(Arm { collar: None, shoulder: ch[0], elbow: ch[1], wrist: ch[2], how: Decided::Geometry }),
                _ => {
                    Ok(Arm { collar: Some(ch[0]), shoulder: ch[1], elbow: ch[2], wrist: ch[3], how: Decided::Geometry })
                }
            }
        };
        if br.len() < 3 {
            return Err("no neck and two arms at the top of the spine".into());
        }
        let a0 = arm_of(br[0].0)?;
        let a1 = arm_of(br[1].0)?;
        let (hc, _) = chain_from(t, br[2].0);
        let head = if hc.len() >= 2 { hc[1] } else { hc[0] };
        let leg_of = |ch: &Vec<usize>| {
            let n = ch.len();
            if n == 3 {
                Leg { hip: ch[0], knee: ch[1], ankle: ch[2], toe: None, how: Decided::Geometry }
            } else {
                Leg { hip: ch[n - 4], knee: ch[n - 3], ankle: ch[n - 2], toe: Some(ch[n - 1]), how: Decided::Geometry }
            }
        };
        // If more than two chains hang from the hub, keep the two reaching farthest from the chest.
        legs.sort_by(|a, b| t.dist(*b.last().unwrap(), chest).total_cmp(&t.dist(*a.last().unwrap(), chest)));
        let l0 = leg_of(&legs[0]);
        let l1 = leg_of(&legs[1]);
        let _ = spine_root;
        let pelvis_rule = "the joint where two unbranched leg chains and the branching spine meet".to_string();
        return Ok(Found {
            pelvis: hub,
            legs: [l0, l1],
            arms: [a0, a1],
            head,
            sided: false,
            how_trunk: Decided::Geometry,
            pelvis_rule,
        });
    }
    Err("no joint where two leg chains (3 or more joints, unbranched) and a branching spine meet".into())
}

/// A role in words, for the mapping report.
fn role_words(r: Role) -> &'static str {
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

/// Reference spine fractions along pelvis → spine3: spine1, spine2.
fn ref_spine_fracs() -> (f32, f32) {
    let (a, b, c) = (TARGET_LENGTHS[3], TARGET_LENGTHS[6], TARGET_LENGTHS[9]);
    (a / (a + b + c), (a + b) / (a + b + c))
}

const NOMINAL_HEIGHT_M: f32 = 1.70;

fn assemble(t: &Tree, mut f: Found, mut warnings: Vec<String>) -> Result<RigMap> {
    let p = |i: usize| t.pos[i];
    // --- Up axis from feet to head.
    let feet_mid = scale(add(p(f.legs[0].ankle), p(f.legs[1].ankle)), 0.5);
    let up_vec = sub(p(f.head), feet_mid);
    if norm(up_vec) <= 0.0 {
        return Err(MotionError::Mapping("the head and the feet coincide in the first frame".into()));
    }
    let up = UpAxis::from_dir(up_vec);
    let upu = up.unit();
    let tilt = dot(normalize(up_vec), upu).clamp(-1.0, 1.0).acos().to_degrees();
    if tilt > 30.0 {
        warnings.push(format!(
            "first frame: feet-to-head direction is {tilt:.0}° from {}; up axis may be wrong",
            up.name()
        ));
    }
    // --- Upright check: the trunk must point roughly along the feet-to-head direction.
    let trunk = sub(p(f.head), p(f.pelvis));
    let trunk_angle = dot(normalize(trunk), normalize(up_vec)).clamp(-1.0, 1.0).acos().to_degrees();
    if trunk_angle > 60.0 {
        return Err(MotionError::Mapping(format!(
            "not an upright humanoid: the trunk ({} to {}) is {trunk_angle:.0}° away from the feet-to-head direction (a quadruped or lying figure?)",
            t.name(f.pelvis),
            t.name(f.head)
        )));
    }
    // Legs continue the trunk downwards in a humanoid (standing, walking, even sitting); in a
    // quadruped they hang at a right angle to it.
    let legs_dir = f.legs.iter().fold([0.0f32; 3], |acc, l| add(acc, normalize(sub(p(l.ankle), p(l.hip)))));
    let leg_trunk = dot(normalize(legs_dir), normalize(trunk)).clamp(-1.0, 1.0).acos().to_degrees();
    if leg_trunk < 115.0 {
        return Err(MotionError::Mapping(format!(
            "not an upright humanoid: the legs are {leg_trunk:.0}° from the trunk ({} to {}), not continuing it downwards (a quadruped?)",
            t.name(f.pelvis),
            t.name(f.head)
        )));
    }
    for leg in &f.legs {
        let down = dot(sub(p(leg.hip), p(leg.ankle)), upu);
        if down <= 0.0 {
            return Err(MotionError::Mapping(format!(
                "not a humanoid: the leg ending at {} does not go down from {}",
                t.name(leg.ankle),
                t.name(leg.hip)
            )));
        }
    }
    // --- Facing and sides.
    let horiz = |v: Vec3| sub(v, scale(upu, dot(v, upu)));
    let mut fwd = [0.0f32; 3];
    for leg in &f.legs {
        if let Some(toe) = leg.toe {
            fwd = add(fwd, horiz(sub(p(toe), p(leg.ankle))));
        }
    }
    let left_dir = if norm(fwd) > 1e-6 { Some(normalize(cross(upu, normalize(fwd)))) } else { None };
    let lateral = |a: Vec3, b: Vec3| left_dir.map(|l| dot(sub(a, b), l));
    let leg_side = lateral(p(f.legs[0].hip), p(f.legs[1].hip));
    let arm_side = lateral(p(f.arms[0].shoulder), p(f.arms[1].shoulder));
    if f.sided {
        if leg_side.is_some_and(|s| s < 0.0) || arm_side.is_some_and(|s| s < 0.0) {
            warnings.push("joint names and geometry disagree on left/right (mirrored rig?); the names are kept".into());
        }
    } else {
        match (leg_side, arm_side) {
            (Some(ls), Some(as_)) => {
                if ls < 0.0 {
                    f.legs.swap(0, 1);
                }
                if as_ < 0.0 {
                    f.arms.swap(0, 1);
                }
            }
            _ => warnings.push("no toes to tell the facing direction: left/right taken from the joint order".into()),
        }
    }
    // --- Spine path and chest.
    let up_path =
        t.path_up(f.head, f.pelvis).ok_or_else(|| MotionError::Mapping("the head is not below the pelvis".into()))?;
    let path: Vec<usize> = up_path.into_iter().rev().collect(); // pelvis ... head
    let on_path = |j: usize| path.iter().position(|&x| x == j);
    let mut chest_idx = 0usize;
    let mut attach = [0usize; 2];
    for (k, arm) in f.arms.iter().enumerate() {
        let start = arm.collar.unwrap_or(arm.shoulder);
        let mut j = t.eparent[start];
        let mut idx = None;
        while let Some(q) = j {
            if let Some(i) = on_path(q) {
                idx = Some(i);
                break;
            }
            j = t.eparent[q];
        }
        let i = idx.ok_or_else(|| {
            MotionError::Mapping(format!("the arm at {} does not hang from the spine", t.name(start)))
        })?;
        attach[k] = i;
        chest_idx = chest_idx.max(i);
    }
    if attach[0] != attach[1] {
        warnings.push(format!(
            "the arms hang from different spine joints ({}, {}); spine3 = {}",
            t.name(path[attach[0]]),
            t.name(path[attach[1]]),
            t.name(path[chest_idx])
        ));
    }
    let height_ref = {
        let legs: f32 = f.legs.iter().map(|l| t.dist(l.hip, l.knee) + t.dist(l.knee, l.ankle)).sum::<f32>() * 0.5;
        let spine: f32 = path.windows(2).map(|w| t.dist(w[0], w[1])).sum();
        legs + spine
    };
    let eps = 0.02 * height_ref;
    // A collar that sits where the next path joint starts (ASF bones): that joint is spine3.
    if chest_idx + 1 < path.len() - 1 {
        let next = path[chest_idx + 1];
        let coincide = f.arms.iter().all(|a| a.collar.is_some_and(|c| t.dist(c, next) < eps));
        if coincide && t.dist(path[chest_idx], next) > eps {
            chest_idx += 1;
        }
    }
    // Clavicles hanging from a joint named as the neck (3ds Max Biped): the spine joint below
    // it is spine3 and the named neck stays the neck.
    while chest_idx >= 2 && t.info[path[chest_idx]].role == Role::Neck {
        chest_idx -= 1;
    }
    if chest_idx == 0 {
        return Err(MotionError::Mapping(format!(
            "the arms hang from the pelvis ({}), not from a spine",
            t.name(f.pelvis)
        )));
    }
    if chest_idx >= path.len() - 1 {
        return Err(MotionError::Mapping(format!(
            "the arms hang from the head ({}), not from a spine",
            t.name(f.head)
        )));
    }
    let chest = path[chest_idx];
    // Spine joints strictly between pelvis and chest, dropping those at the pelvis position.
    let mids: Vec<usize> = path[1..chest_idx].iter().copied().filter(|&j| t.dist(j, f.pelvis) > eps).collect();
    let neck_list: Vec<usize> = path[chest_idx + 1..path.len() - 1].to_vec();

    let mut sources = [JointSource::Joint(f.pelvis); NUM_JOINTS];
    let mut decided = [Decided::Name; NUM_JOINTS];
    let mut rules: Vec<String> = vec![String::new(); NUM_JOINTS];
    let how_of = |j: usize, fallback: Decided| -> Decided {
        if fallback == Decided::Geometry {
            Decided::Geometry
        } else if t.info[j].role != Role::Unknown {
            Decided::Name
        } else {
            Decided::Hierarchy
        }
    };
    let named = |j: usize| -> String {
        match t.info[j].role {
            Role::Unknown | Role::Ignore => String::new(),
            r => format!("named as {}", role_words(r)),
        }
    };
    let with_name = |j: usize, rule: &str| -> String {
        let n = named(j);
        if n.is_empty() {
            rule.to_string()
        } else if rule.is_empty() {
            n
        } else {
            format!("{rule} ({n})")
        }
    };
    let trunk_how = f.how_trunk;
    let geo = trunk_how == Decided::Geometry;
    let mut set = |k: usize, j: usize, how: Decided, rule: String| {
        sources[k] = JointSource::Joint(j);
        decided[k] = how_of(j, how);
        rules[k] = rule;
    };
    set(0, f.pelvis, trunk_how, f.pelvis_rule.clone());
    set(
        15,
        f.head,
        trunk_how,
        if geo { "end of the third branch at the top of the spine".into() } else { with_name(f.head, "") },
    );
    set(
        9,
        chest,
        if geo { Decided::Geometry } else { Decided::Hierarchy },
        with_name(chest, "spine joint the arms hang from"),
    );
    for (k, leg) in f.legs.iter().enumerate() {
        let g = leg.how == Decided::Geometry;
        set(
            1 + k,
            leg.hip,
            leg.how,
            if g {
                "first joint of a leg chain below the pelvis".into()
            } else {
                with_name(leg.hip, "parent of the knee")
            },
        );
        set(
            4 + k,
            leg.knee,
            leg.how,
            if g { "second joint of the leg chain".into() } else { with_name(leg.knee, "parent of the ankle") },
        );
        set(
            7 + k,
            leg.ankle,
            if g { Decided::Geometry } else { Decided::Name },
            if g { "third joint of the leg chain".into() } else { with_name(leg.ankle, "") },
        );
    }
    for (k, arm) in f.arms.iter().enumerate() {
        let g = arm.how == Decided::Geometry;
        set(
            16 + k,
            arm.shoulder,
            arm.how,
            if g {
                "arm chain from the top of the spine".into()
            } else {
                with_name(arm.shoulder, "parent of the elbow")
            },
        );
        set(
            18 + k,
            arm.elbow,
            arm.how,
            if g { "arm chain from the top of the spine".into() } else { with_name(arm.elbow, "parent of the wrist") },
        );
        set(
            20 + k,
            arm.wrist,
            if g { Decided::Geometry } else { Decided::Name },
            if g { "arm chain from the top of the spine".into() } else { with_name(arm.wrist, "") },
        );
    }
    let (fr1, fr2) = ref_spine_fracs();
    let lerp_src = |a: usize, b: usize, t_: f32| JointSource::Lerp { a, b, t: t_ };
    match mids.len() {
        0 => {
            sources[3] = lerp_src(f.pelvis, chest, fr1);
            sources[6] = lerp_src(f.pelvis, chest, fr2);
            decided[3] = Decided::Interpolated;
            decided[6] = Decided::Interpolated;
            rules[3] = "no spine joint between pelvis and chest: reference fraction of pelvis → spine3".into();
            rules[6] = rules[3].clone();
        }
        1 => {
            sources[3] = JointSource::Joint(mids[0]);
            decided[3] = how_of(mids[0], trunk_how);
            rules[3] = with_name(mids[0], "first spine joint above the pelvis");
            sources[6] = lerp_src(mids[0], chest, 0.5);
            decided[6] = Decided::Interpolated;
            rules[6] = "one spine joint between pelvis and chest: midpoint of spine1 → spine3".into();
        }
        n => {
            sources[3] = JointSource::Joint(mids[0]);
            decided[3] = how_of(mids[0], trunk_how);
            rules[3] = with_name(mids[0], "first spine joint above the pelvis");
            // spine2: the intermediate joint whose arc position (spine1 → chest) is nearest the reference.
            let target = (fr2 - fr1) / (1.0 - fr1);
            let mut arc = vec![0.0f32];
            let seq: Vec<usize> = mids.iter().copied().chain(std::iter::once(chest)).collect();
            for w in seq.windows(2) {
                let last = *arc.last().unwrap();
                arc.push(last + t.dist(w[0], w[1]));
            }
            let total = arc.last().copied().unwrap_or(0.0).max(1e-12);
            let best = (1..n)
                .min_by(|&a, &b| (arc[a] / total - target).abs().total_cmp(&(arc[b] / total - target).abs()))
                .unwrap();
            sources[6] = JointSource::Joint(mids[best]);
            decided[6] = how_of(mids[best], trunk_how);
            rules[6] = with_name(mids[best], "spine joint nearest the reference spine2 height");
        }
    }
    match neck_list.first() {
        Some(&nk) => {
            sources[12] = JointSource::Joint(nk);
            decided[12] = how_of(nk, trunk_how);
            rules[12] = with_name(nk, "first joint above spine3 towards the head");
        }
        None => {
            let (a, b) = (TARGET_LENGTHS[12], TARGET_LENGTHS[15]);
            sources[12] = lerp_src(chest, f.head, a / (a + b));
            decided[12] = Decided::Interpolated;
            rules[12] = "no neck joint: reference fraction of spine3 → head".into();
            warnings.push("no neck joint: neck interpolated between spine3 and head".into());
        }
    }
    for (k, arm) in f.arms.iter().enumerate() {
        let ch = chest;
        match arm.collar {
            Some(c) if t.dist(c, ch) >= 0.25 * t.dist(arm.shoulder, ch) => {
                sources[13 + k] = JointSource::Joint(c);
                decided[13 + k] = how_of(c, arm.how);
                rules[13 + k] = if arm.how == Decided::Geometry {
                    "first joint of the arm chain".into()
                } else {
                    with_name(c, "parent of the upper arm")
                };
            }
            Some(c) => {
                // Collar joint at the spine (ASF clavicle start): the midpoint of the clavicle.
                sources[13 + k] = lerp_src(c, arm.shoulder, 0.5);
                decided[13 + k] = Decided::Interpolated;
                rules[13 + k] = "collar joint sits at the spine: midpoint of the clavicle".into();
            }
            None => {
                sources[13 + k] = lerp_src(ch, arm.shoulder, 0.5);
                decided[13 + k] = Decided::Interpolated;
                rules[13 + k] = "no collar joint: midpoint of spine3 → upper arm".into();
                warnings.push(format!(
                    "no {} collar joint: interpolated between spine3 and the upper arm",
                    ["left", "right"][k]
                ));
            }
        }
    }
    let upu_toes = upu;
    let _ = &upu_toes;
    for (k, leg) in f.legs.iter().enumerate() {
        let side = ["left", "right"][k];
        if let Some(toe) = leg.toe {
            sources[10 + k] = JointSource::Joint(toe);
            decided[10 + k] = how_of(toe, leg.how);
            rules[10 + k] = if leg.how == Decided::Geometry {
                "last joint of the leg chain".into()
            } else {
                with_name(toe, "child of the ankle")
            };
            continue;
        }
        // No toe joint: the ankle's End Site, where it lies where a toe can (ahead of the ankle,
        // not pointing up, a plausible length); else an estimate ahead of the ankle.
        let leg_len = t.dist(leg.hip, leg.knee) + t.dist(leg.knee, leg.ankle);
        let shin = t.dist(leg.knee, leg.ankle);
        let sites: Vec<usize> = (0..t.n).filter(|&c| t.end_site[c] && t.parents[c] == Some(leg.ankle)).collect();
        let mut rejected = None;
        let mut placed = false;
        // The angle between the shin (knee → ankle) and the End Site's direction: about 90° for a
        // flat foot, down to a few degrees fully pointed (dance, toe-off), up to ~120° flexed; an
        // End Site that turns back up along the shin is no toe.
        let shin_dir = sub(p(leg.ankle), p(leg.knee));
        for &c in &sites {
            let v = sub(p(c), p(leg.ankle));
            let len = norm(v);
            let bend = if len > 0.0 && norm(shin_dir) > 0.0 {
                (dot(v, shin_dir) / (len * norm(shin_dir))).clamp(-1.0, 1.0).acos().to_degrees()
            } else {
                0.0
            };
            if len >= 0.1 * shin && len <= 0.6 * leg_len && bend <= 150.0 {
                sources[10 + k] = JointSource::Joint(c);
                decided[10 + k] = Decided::EndSite;
                rules[10 + k] = format!("End Site of {} (no toe joint)", t.name(leg.ankle));
                placed = true;
                break;
            }
            rejected = Some(if len < 0.1 * shin {
                format!("its End Site is {len:.3} units from it, too close for a toe")
            } else if len > 0.6 * leg_len {
                format!("its End Site is {len:.3} units from it, too far for a toe")
            } else {
                format!("its End Site makes {bend:.0}° with the shin, not where a toe is")
            });
        }
        if placed {
            continue;
        }
        let (hl, hr) = (f.legs[0].hip, f.legs[1].hip);
        let ref_leg = TARGET_LENGTHS[4 + k] + TARGET_LENGTHS[7 + k];
        let length = TARGET_LENGTHS[10 + k] * leg_len / ref_leg;
        sources[10 + k] = JointSource::Ahead { ankle: leg.ankle, left_hip: hl, right_hip: hr, up: upu_toes, length };
        decided[10 + k] = Decided::Estimated;
        let why = match &rejected {
            Some(r) => format!("no toe joint under {} and {r}", t.name(leg.ankle)),
            None => format!("no toe joint or End Site under {}", t.name(leg.ankle)),
        };
        rules[10 + k] = format!("{why}: {length:.3} units ahead of the ankle, facing from the hip line, 22.5° down");
        warnings.push(format!("{side} foot: {why}; {} estimated ahead of the ankle", JOINT_NAMES[10 + k]));
    }
    // --- Units from standing height (legs + spine, pose-independent bone lengths).
    let ref_chain = 0.5 * (TARGET_LENGTHS[4] + TARGET_LENGTHS[7] + TARGET_LENGTHS[5] + TARGET_LENGTHS[8])
        + TARGET_LENGTHS[3]
        + TARGET_LENGTHS[6]
        + TARGET_LENGTHS[9]
        + TARGET_LENGTHS[12]
        + TARGET_LENGTHS[15];
    if height_ref <= 0.0 || !height_ref.is_finite() {
        return Err(MotionError::Mapping("legs and spine have zero length in the first frame".into()));
    }
    let height_units = height_ref * NOMINAL_HEIGHT_M / ref_chain;
    let mut unit = Unit::Arbitrary;
    for u in [Unit::Metre, Unit::Centimetre, Unit::Millimetre, Unit::Inch] {
        let h = height_units / u.per_metre().unwrap();
        if (1.2..=2.3).contains(&h) {
            unit = u;
        }
    }
    let units_per_metre = match unit.per_metre() {
        Some(v) => v,
        None => {
            warnings.push(format!(
                "no standard unit gives a plausible height ({height_units:.3} units): scaled to the reference figure"
            ));
            height_ref / ref_chain
        }
    };
    let to_metres = 1.0 / units_per_metre;
    // --- T-pose first frame: both arms horizontal and pointing outwards.
    let tpose = f.arms.iter().all(|a| {
        let d = normalize(sub(p(a.wrist), p(a.shoulder)));
        dot(d, upu).abs() < 0.26 // within 15° of horizontal
    }) && {
        let spread = t.dist(f.arms[0].wrist, f.arms[1].wrist);
        let reach = f.arms.iter().map(|a| t.dist(a.shoulder, a.elbow) + t.dist(a.elbow, a.wrist)).sum::<f32>();
        spread > 0.9 * reach
    };
    if tpose {
        warnings
            .push("frame 0 looks like a T-pose reference frame (arms horizontal): skip_first_frame suggested".into());
    }
    // --- Unused joints.
    let used: Vec<usize> = sources
        .iter()
        .flat_map(|s| match *s {
            JointSource::Joint(i) => vec![i],
            JointSource::Lerp { a, b, .. } => vec![a, b],
            JointSource::Ahead { ankle, .. } => vec![ankle],
        })
        .collect();
    let ignored: Vec<String> =
        (0..t.n).filter(|&i| !used.contains(&i) && !t.end_site[i]).map(|i| t.names[i].clone()).collect();
    Ok(RigMap {
        sources,
        decided,
        rules,
        names: t.names.to_vec(),
        rot: up.to_y_up(),
        to_metres,
        unit,
        up,
        height_units,
        ignored,
        skip_first_frame: tpose,
        geometry_frame: 0,
        first_frame: String::new(),
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
