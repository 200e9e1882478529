//! From the joints found to the [`RigMap`], step by step: the up axis and the upright check
//! (step 4), left and right, the spine and spine3, every joint's source and rule (spine and neck
//! interpolation, collars, toes: step 7), the unit (step 4), the T-pose test and the unused joints.

use super::find::{Found, Leg};
use super::names::{role_words, Role};
use super::tree::Tree;
use super::{Decided, JointSource, RigMap, Unit, UpAxis};
use crate::error::{MotionError, Result};
use crate::quat::{add, cross, dot, norm, normalize, scale, sub, Vec3};
use crate::skeleton::{JOINT_NAMES, NUM_JOINTS, TARGET_LENGTHS};

/// Reference spine fractions along pelvis → spine3: spine1, spine2.
fn ref_spine_fracs() -> (f32, f32) {
    let (a, b, c) = (TARGET_LENGTHS[3], TARGET_LENGTHS[6], TARGET_LENGTHS[9]);
    (a / (a + b + c), (a + b) / (a + b + c))
}

const NOMINAL_HEIGHT_M: f32 = 1.70;

/// The decided mapping from the joints found (`f`), with the warnings so far.
pub(super) fn assemble(t: &Tree, mut f: Found, mut warnings: Vec<String>) -> Result<RigMap> {
    let (up, up_vec) = up_axis(t, &f, &mut warnings)?;
    let upu = up.unit();
    check_upright(t, &f, up_vec, upu)?;
    decide_sides(t, &mut f, upu, &mut warnings);
    let spine = spine_and_chest(t, &f, &mut warnings)?;
    let mut placed = Placement::new(t, f.pelvis);
    placed.found_joints(&f, spine.chest);
    placed.spine_joints(&f, &spine);
    placed.neck(&f, &spine, &mut warnings);
    placed.collars(&f, spine.chest, &mut warnings);
    placed.toes(&f, upu, &mut warnings);
    let (unit, height_units, to_metres) = unit_from_height(spine.height_ref, &mut warnings)?;
    let tpose = t_pose_frame(t, &f, upu, &mut warnings);
    let ignored = unused_joints(t, &placed.sources);
    Ok(RigMap {
        sources: placed.sources,
        decided: placed.decided,
        rules: placed.rules,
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

/// The up axis from the feet-to-head direction (returned too), with a warning where it is far off.
fn up_axis(t: &Tree, f: &Found, warnings: &mut Vec<String>) -> Result<(UpAxis, Vec3)> {
    let p = |i: usize| t.pos[i];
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
    Ok((up, up_vec))
}

/// Refuses a figure that is not upright: the trunk along the feet-to-head direction, the legs
/// continuing it downwards.
fn check_upright(t: &Tree, f: &Found, up_vec: Vec3, upu: Vec3) -> Result<()> {
    let p = |i: usize| t.pos[i];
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
    Ok(())
}

/// Left and right from the facing direction (from the toes): checks named sides, orders unnamed ones.
fn decide_sides(t: &Tree, f: &mut Found, upu: Vec3, warnings: &mut Vec<String>) {
    let p = |i: usize| t.pos[i];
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
}

/// The trunk as decided: spine3 and the source joints below and above it on the pelvis-to-head path.
struct Spine {
    /// Spine3: the path joint the arms hang from.
    chest: usize,
    /// Spine joints strictly between pelvis and chest (not at the pelvis position).
    mids: Vec<usize>,
    /// Joints strictly between chest and head.
    neck: Vec<usize>,
    /// Legs plus spine, source units: the figure's size for tolerances and the unit.
    height_ref: f32,
}

/// The pelvis-to-head path, spine3 on it (where the arms hang) and the joints between.
fn spine_and_chest(t: &Tree, f: &Found, warnings: &mut Vec<String>) -> Result<Spine> {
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
    let neck: Vec<usize> = path[chest_idx + 1..path.len() - 1].to_vec();
    Ok(Spine { chest, mids, neck, height_ref })
}

/// Our 22 joints as they are placed: the source of each, how it was decided, the rule in words.
struct Placement<'t, 'a> {
    t: &'t Tree<'a>,
    sources: [JointSource; NUM_JOINTS],
    decided: [Decided; NUM_JOINTS],
    rules: Vec<String>,
}

impl<'t, 'a> Placement<'t, 'a> {
    /// Nothing placed yet (every joint at the pelvis, no rule).
    fn new(t: &'t Tree<'a>, pelvis: usize) -> Self {
        Placement {
            t,
            sources: [JointSource::Joint(pelvis); NUM_JOINTS],
            decided: [Decided::Name; NUM_JOINTS],
            rules: vec![String::new(); NUM_JOINTS],
        }
    }

    /// How source joint `j` was decided: by geometry if its limb or trunk was, else by its name
    /// where it has a role, else by the hierarchy.
    fn how_of(&self, j: usize, fallback: Decided) -> Decided {
        if fallback == Decided::Geometry {
            Decided::Geometry
        } else if self.t.info[j].role != Role::Unknown {
            Decided::Name
        } else {
            Decided::Hierarchy
        }
    }

    /// `rule`, followed by what the name of `j` says ("named as ...") where it says something.
    fn with_name(&self, j: usize, rule: &str) -> String {
        let n = match self.t.info[j].role {
            Role::Unknown | Role::Ignore => String::new(),
            r => format!("named as {}", role_words(r)),
        };
        if n.is_empty() {
            rule.to_string()
        } else if rule.is_empty() {
            n
        } else {
            format!("{rule} ({n})")
        }
    }

    /// Our joint `k` from source joint `j`.
    fn set(&mut self, k: usize, j: usize, how: Decided, rule: String) {
        self.sources[k] = JointSource::Joint(j);
        self.decided[k] = self.how_of(j, how);
        self.rules[k] = rule;
    }

    /// Our joint `k` from `source`, decided `how`.
    fn put(&mut self, k: usize, source: JointSource, how: Decided, rule: String) {
        self.sources[k] = source;
        self.decided[k] = how;
        self.rules[k] = rule;
    }

    /// The joints found directly: pelvis, head, spine3, and the legs and arms but collars and toes.
    fn found_joints(&mut self, f: &Found, chest: usize) {
        let trunk_how = f.how_trunk;
        let geo = trunk_how == Decided::Geometry;
        self.set(0, f.pelvis, trunk_how, f.pelvis_rule.clone());
        self.set(
            15,
            f.head,
            trunk_how,
            if geo { "end of the third branch at the top of the spine".into() } else { self.with_name(f.head, "") },
        );
        self.set(
            9,
            chest,
            if geo { Decided::Geometry } else { Decided::Hierarchy },
            self.with_name(chest, "spine joint the arms hang from"),
        );
        for (k, leg) in f.legs.iter().enumerate() {
            let g = leg.how == Decided::Geometry;
            self.set(
                1 + k,
                leg.hip,
                leg.how,
                if g {
                    "first joint of a leg chain below the pelvis".into()
                } else {
                    self.with_name(leg.hip, "parent of the knee")
                },
            );
            self.set(
                4 + k,
                leg.knee,
                leg.how,
                if g {
                    "second joint of the leg chain".into()
                } else {
                    self.with_name(leg.knee, "parent of the ankle")
                },
            );
            self.set(
                7 + k,
                leg.ankle,
                if g { Decided::Geometry } else { Decided::Name },
                if g { "third joint of the leg chain".into() } else { self.with_name(leg.ankle, "") },
            );
        }
        for (k, arm) in f.arms.iter().enumerate() {
            let g = arm.how == Decided::Geometry;
            self.set(
                16 + k,
                arm.shoulder,
                arm.how,
                if g {
                    "arm chain from the top of the spine".into()
                } else {
                    self.with_name(arm.shoulder, "parent of the elbow")
                },
            );
            self.set(
                18 + k,
                arm.elbow,
                arm.how,
                if g {
                    "arm chain from the top of the spine".into()
                } else {
                    self.with_name(arm.elbow, "parent of the wrist")
                },
            );
            self.set(
                20 + k,
                arm.wrist,
                if g { Decided::Geometry } else { Decided::Name },
                if g { "arm chain from the top of the spine".into() } else { self.with_name(arm.wrist, "") },
            );
        }
    }

    /// Spine1 and spine2: source joints between pelvis and spine3 where there are, else
    /// interpolated at the reference fractions.
    fn spine_joints(&mut self, f: &Found, spine: &Spine) {
        let (chest, mids) = (spine.chest, &spine.mids);
        let trunk_how = f.how_trunk;
        let (fr1, fr2) = ref_spine_fracs();
        match mids.len() {
            0 => {
                let rule = "no spine joint between pelvis and chest: reference fraction of pelvis → spine3";
                self.put(3, lerp_src(f.pelvis, chest, fr1), Decided::Interpolated, rule.into());
                self.put(6, lerp_src(f.pelvis, chest, fr2), Decided::Interpolated, rule.into());
            }
            1 => {
                self.set(3, mids[0], trunk_how, self.with_name(mids[0], "first spine joint above the pelvis"));
                let rule = "one spine joint between pelvis and chest: midpoint of spine1 → spine3";
                self.put(6, lerp_src(mids[0], chest, 0.5), Decided::Interpolated, rule.into());
            }
            n => {
                self.set(3, mids[0], trunk_how, self.with_name(mids[0], "first spine joint above the pelvis"));
                // spine2: the intermediate joint whose arc position (spine1 → chest) is nearest the reference.
                let target = (fr2 - fr1) / (1.0 - fr1);
                let mut arc = vec![0.0f32];
                let seq: Vec<usize> = mids.iter().copied().chain(std::iter::once(chest)).collect();
                for w in seq.windows(2) {
                    let last = *arc.last().unwrap();
                    arc.push(last + self.t.dist(w[0], w[1]));
                }
                let total = arc.last().copied().unwrap_or(0.0).max(1e-12);
                let best = (1..n)
                    .min_by(|&a, &b| (arc[a] / total - target).abs().total_cmp(&(arc[b] / total - target).abs()))
                    .unwrap();
                let rule = self.with_name(mids[best], "spine joint nearest the reference spine2 height");
                self.set(6, mids[best], trunk_how, rule);
            }
        }
    }

    /// The neck: the first joint above spine3 towards the head, else interpolated (with a warning).
    fn neck(&mut self, f: &Found, spine: &Spine, warnings: &mut Vec<String>) {
        match spine.neck.first() {
            Some(&nk) => self.set(12, nk, f.how_trunk, self.with_name(nk, "first joint above spine3 towards the head")),
            None => {
                let (a, b) = (TARGET_LENGTHS[12], TARGET_LENGTHS[15]);
                let rule = "no neck joint: reference fraction of spine3 → head";
                self.put(12, lerp_src(spine.chest, f.head, a / (a + b)), Decided::Interpolated, rule.into());
                warnings.push("no neck joint: neck interpolated between spine3 and head".into());
            }
        }
    }

    /// The collars: the collar joint, its clavicle's midpoint where it sits at the spine, else the
    /// midpoint of spine3 → upper arm (with a warning).
    fn collars(&mut self, f: &Found, chest: usize, warnings: &mut Vec<String>) {
        let t = self.t;
        for (k, arm) in f.arms.iter().enumerate() {
            let ch = chest;
            match arm.collar {
                Some(c) if t.dist(c, ch) >= 0.25 * t.dist(arm.shoulder, ch) => {
                    let rule = if arm.how == Decided::Geometry {
                        "first joint of the arm chain".into()
                    } else {
                        self.with_name(c, "parent of the upper arm")
                    };
                    self.set(13 + k, c, arm.how, rule);
                }
                Some(c) => {
                    // Collar joint at the spine (ASF clavicle start): the midpoint of the clavicle.
                    let rule = "collar joint sits at the spine: midpoint of the clavicle";
                    self.put(13 + k, lerp_src(c, arm.shoulder, 0.5), Decided::Interpolated, rule.into());
                }
                None => {
                    let rule = "no collar joint: midpoint of spine3 → upper arm";
                    self.put(13 + k, lerp_src(ch, arm.shoulder, 0.5), Decided::Interpolated, rule.into());
                    warnings.push(format!(
                        "no {} collar joint: interpolated between spine3 and the upper arm",
                        ["left", "right"][k]
                    ));
                }
            }
        }
    }

    /// The toes: the toe joint, else the ankle's End Site where it can be a toe, else an estimate
    /// ahead of the ankle (with a warning).
    fn toes(&mut self, f: &Found, upu: Vec3, warnings: &mut Vec<String>) {
        let t = self.t;
        for (k, leg) in f.legs.iter().enumerate() {
            let side = ["left", "right"][k];
            if let Some(toe) = leg.toe {
                let rule = if leg.how == Decided::Geometry {
                    "last joint of the leg chain".into()
                } else {
                    self.with_name(toe, "child of the ankle")
                };
                self.set(10 + k, toe, leg.how, rule);
                continue;
            }
            // No toe joint: the ankle's End Site, where it lies where a toe can (ahead of the ankle,
            // not pointing up, a plausible length); else an estimate ahead of the ankle.
            let leg_len = t.dist(leg.hip, leg.knee) + t.dist(leg.knee, leg.ankle);
            let rejected = match end_site_toe(t, leg, leg_len) {
                Ok(c) => {
                    let rule = format!("End Site of {} (no toe joint)", t.name(leg.ankle));
                    self.put(10 + k, JointSource::Joint(c), Decided::EndSite, rule);
                    continue;
                }
                Err(rejected) => rejected,
            };
            let (hl, hr) = (f.legs[0].hip, f.legs[1].hip);
            let ref_leg = TARGET_LENGTHS[4 + k] + TARGET_LENGTHS[7 + k];
            let length = TARGET_LENGTHS[10 + k] * leg_len / ref_leg;
            let why = match &rejected {
                Some(r) => format!("no toe joint under {} and {r}", t.name(leg.ankle)),
                None => format!("no toe joint or End Site under {}", t.name(leg.ankle)),
            };
            let source = JointSource::Ahead { ankle: leg.ankle, left_hip: hl, right_hip: hr, up: upu, length };
            let rule = format!("{why}: {length:.3} units ahead of the ankle, facing from the hip line, 22.5° down");
            self.put(10 + k, source, Decided::Estimated, rule);
            warnings.push(format!("{side} foot: {why}; {} estimated ahead of the ankle", JOINT_NAMES[10 + k]));
        }
    }
}

/// `(1 - t)·P_a + t·P_b` of source joints `a`, `b`.
fn lerp_src(a: usize, b: usize, t: f32) -> JointSource {
    JointSource::Lerp { a, b, t }
}

/// The first End Site under the ankle of `leg` that can be its toe; else why the last one cannot
/// (`None`: no End Site). `leg_len`: hip → knee → ankle.
fn end_site_toe(t: &Tree, leg: &Leg, leg_len: f32) -> std::result::Result<usize, Option<String>> {
    let p = |i: usize| t.pos[i];
    let shin = t.dist(leg.knee, leg.ankle);
    let sites: Vec<usize> = (0..t.n).filter(|&c| t.end_site[c] && t.parents[c] == Some(leg.ankle)).collect();
    let mut rejected = None;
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
            return Ok(c);
        }
        rejected = Some(if len < 0.1 * shin {
            format!("its End Site is {len:.3} units from it, too close for a toe")
        } else if len > 0.6 * leg_len {
            format!("its End Site is {len:.3} units from it, too far for a toe")
        } else {
            format!("its End Site makes {bend:.0}° with the shin, not where a toe is")
        });
    }
    Err(rejected)
}

/// The unit from the figure's standing height (legs plus spine, pose-independent bone lengths):
/// `(unit, height in source units, metres per source unit)`.
fn unit_from_height(height_ref: f32, warnings: &mut Vec<String>) -> Result<(Unit, f32, f32)> {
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
    Ok((unit, height_units, 1.0 / units_per_metre))
}

/// Whether the frame is a T-pose reference frame (both arms horizontal, pointing outwards), with a warning.
fn t_pose_frame(t: &Tree, f: &Found, upu: Vec3, warnings: &mut Vec<String>) -> bool {
    let p = |i: usize| t.pos[i];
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
    tpose
}

/// Names of the source joints no joint of ours comes from (End Sites aside).
fn unused_joints(t: &Tree, sources: &[JointSource; NUM_JOINTS]) -> Vec<String> {
    let used: Vec<usize> = sources
        .iter()
        .flat_map(|s| match *s {
            JointSource::Joint(i) => vec![i],
            JointSource::Lerp { a, b, .. } => vec![a, b],
            JointSource::Ahead { ankle, .. } => vec![ankle],
        })
        .collect();
    (0..t.n).filter(|&i| !used.contains(&i) && !t.end_site[i]).map(|i| t.names[i].clone()).collect()
}
