//! Step 4 and the rest: up axis, sides, spine, unit, interpolated and estimated joints, and
//! the report, from the joints found.

use super::find::Found;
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

pub(super) fn assemble(t: &Tree, mut f: Found, mut warnings: Vec<String>) -> Result<RigMap> {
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
