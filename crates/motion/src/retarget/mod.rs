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
//!
//! Where the steps live: this file has the public types and the entry points (step 6 in
//! [`map_skeleton_frames`]); `names` classifies names (step 1); `tree` is the hierarchy with the
//! ignored joints contracted out; `find` finds the pelvis, legs, arms and head (steps 2, 3 and 5,
//! and a foot's toe joint); `assemble` decides the up axis, sides, spine, collars, toes (step 7)
//! and unit (step 4) and builds the [`RigMap`] with its report; `tests` tests the names.

use std::fmt;

use serde::Serialize;

use crate::error::{MotionError, Result};
use crate::quat::{add, cross, dot, lerp, norm, scale, sub, Vec3};
use crate::skeleton::{Pose, JOINT_NAMES, NUM_JOINTS};

mod assemble;
mod find;
mod names;
mod tree;

#[cfg(test)]
mod tests;

use assemble::assemble;
use find::{by_names, by_structure};
use tree::build_tree;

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

impl JointSource {
    /// Where the joint sits given the source joints' positions `get(i)`: in the source's axes and
    /// units (`axes: None`), or in axes where `up` is up and positions are `scale` times the
    /// source's (`Some((up, scale))`, which only an estimated toe needs to know).
    pub fn locate(&self, get: impl Fn(usize) -> Vec3, axes: Option<(Vec3, f32)>) -> Vec3 {
        match *self {
            JointSource::Joint(i) => get(i),
            JointSource::Lerp { a, b, t } => lerp(get(a), get(b), t),
            JointSource::Ahead { ankle, left_hip, right_hip, up, length } => {
                let (up, length) = axes.map_or((up, length), |(u, s)| (u, length * s));
                toe_estimate(get(ankle), get(left_hip), get(right_hip), up, length)
            }
        }
    }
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
            let p = self.sources[j].locate(get, None);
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

    /// The rotation from the source's axes to ours (Y up), row-major: a source position `p`
    /// becomes `metres_per_unit · R p`.
    pub fn source_to_y_up(&self) -> [[f32; 3]; 3] {
        self.rot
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
