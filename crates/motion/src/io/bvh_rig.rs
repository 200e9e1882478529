//! BVH export onto the user's own rig: a 22-joint motion written on the skeleton of a BVH file
//! the user brought (Mixamo, HumanIK, CMU, Biovision, Bandai-Namco, Reallusion, Daz...), with
//! that file's joint names, hierarchy, offsets, channel layout and order, unit and up axis, at a
//! frame rate of the user's choice. What the rig's importer maps (see [`crate::retarget`]) is
//! what the export drives; every other joint (fingers, twist and roll bones, props, face) keeps
//! its local rotation from the rig's reference frame.
//!
//! How one frame is solved (joints parent first, in the rig's own axes converted to ours):
//! 1. The rig's reference frame is the frame its importer decided the geometry from
//!    ([`crate::retarget::MappingReport::geometry_frame`], usually frame 0). Its 22-joint pose and
//!    the motion are fitted onto one rigid 22-joint skeleton together ([`crate::rigid::fit_rigid`]),
//!    which gives each of our joints a global rotation at the reference and at every frame.
//! 2. A driven rig joint (the source of one of our joints) first takes our joint's rotation
//!    change since the reference: `G = G_ours(t) · G_ours(ref)⁻¹ · G_rig(ref)`. That carries the
//!    twist about each bone, which positions alone cannot tell.
//! 3. Then it swings so that the rig's vectors to its next driven descendants (through any
//!    undriven joints between, at their reference pose) point where the motion's do: one
//!    descendant exactly; a pelvis or chest (a centre child and a left/right pair) with the centre
//!    child exactly and the left-minus-right line as close as it can. Bone lengths stay the rig's.
//!    An undriven joint below a driven one, off the root-to-pelvis chain, with one driven
//!    descendant (CMU's hip joints and lower back, which move the hips and spine independently of
//!    the pelvis; twist segments; CC's second neck bone) turns the least it must to point at where
//!    that descendant belongs relative to the driven joint above it.
//! 4. The root's translation puts the rig's pelvis at the motion's pelvis, scaled by the ratio of
//!    the rig's leg length to the motion's (1 for a motion that came from this rig), so the feet
//!    keep their contact on a rig of another size.
//!
//! So a motion imported from the rig, edited or not, comes back onto it joint for joint: re-
//! importing the written file gives the motion's joints where the motion has the rig's
//! proportions (within float rounding, see the tests), and the motion's bone directions where it
//! has others. A toe the rig lacks (estimated ahead of the ankle on import) is not driven.
//!
//! Frame rate: the solve runs at the motion's rate; other rates slerp the solved local rotations
//! and lerp the root translation ([`crate::resample::resample_times_covering`]: the file covers the
//! motion's whole duration, so reading it back never loses the last frame), as the importers do.
//! Limits, each a typed error: a rig file that does not map as a humanoid, a rig whose root chain
//! to the pelvis carries no position channels, a motion with non-finite positions or none, a
//! frame rate outside [`RIG_FPS_RANGE`], more than [`MAX_RIG_FRAMES`] written frames or [`MAX_RIG_VALUES`]
//! written channel values.

use std::fmt::Write;

use serde::Serialize;

use crate::error::{MotionError, Result};
use crate::io::bvh::{bvh_to_motion, Bvh, Channel};
use crate::io::bvh_export::{align, continuous_degrees, euler_from_mat, mat64, num};
use crate::quat::{add, lerp, norm, scale, sub, Quat, Vec3};
use crate::resample::resample_times_covering;
use crate::retarget::JointSource;
use crate::rigid::fit_rigid;
use crate::skeleton::{mirror_permutation, JOINT_NAMES, NUM_JOINTS, PARENTS};
use crate::{JointMotion, Pose};

const FORMAT: &str = "BVH rig export";

/// Frame rates a rig export accepts (frames per second, inclusive).
pub const RIG_FPS_RANGE: (f32, f32) = (1.0, 240.0);
/// Most frames one rig export writes (after resampling): 10 minutes at 60 fps.
pub const MAX_RIG_FRAMES: usize = 36_000;
/// Most channel values one rig export writes (frames × channels: about 160 MB of text), so that a
/// rig of hundreds of joints cannot make the file, or the memory behind it, unbounded.
pub const MAX_RIG_VALUES: usize = 20_000_000;

/// How to write the motion onto the rig.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RigOptions {
    /// Frames per second of the written file: `None` keeps the rig file's own rate.
    pub fps: Option<f32>,
}

/// What a rig export did, for the CLI and the page.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RigExportReport {
    /// `(our joint, rig joint)` for every rig joint the motion drives.
    pub driven: Vec<(String, String)>,
    /// Rig joints that keep their reference-frame rotation (not driven).
    pub kept: usize,
    /// The rig's reference frame (the one its importer decided the geometry from).
    pub reference_frame: usize,
    /// Rig leg length over the motion's: the factor on the root's path.
    pub root_scale: f32,
    pub fps: f32,
    pub frames: usize,
    pub warnings: Vec<String>,
}

/// The written file and its report.
#[derive(Clone, Debug)]
pub struct RigExport {
    pub text: String,
    pub report: RigExportReport,
}

/// One rig entry: a joint of the file or an End Site (after the joints, as the importer lists them).
struct Entry {
    parent: Option<usize>,
    /// Reference local rotation (our axes) and translation (metres, our axes).
    rot: Quat,
    trans: Vec3,
}

/// A driven rig joint's next driven descendants: `(our joint, vector in the rig joint's frame at
/// the reference pose)`.
type Descendants = Vec<(usize, Vec3)>;

/// Writes `m` onto the skeleton of `rig` (see the module documentation).
pub fn export_on_rig(m: &JointMotion, rig: &Bvh, options: &RigOptions) -> Result<RigExport> {
    check_motion(m)?;
    let fps = match options.fps {
        None => crate::io::bvh::snapped_fps(rig.frame_time),
        Some(f) => f,
    };
    if !fps.is_finite() || fps < RIG_FPS_RANGE.0 || fps > RIG_FPS_RANGE.1 {
        return Err(MotionError::invalid(
            FORMAT,
            format!("frame rate {fps} fps: between {} and {} fps are written", RIG_FPS_RANGE.0, RIG_FPS_RANGE.1),
        ));
    }
    let plan = resample_times_covering(m.poses.len(), m.fps, fps);
    if plan.len() > MAX_RIG_FRAMES {
        return Err(MotionError::TooLong { frames: plan.len(), max: MAX_RIG_FRAMES });
    }
    let values = plan.len().saturating_mul(rig.num_channels()).max(m.poses.len().saturating_mul(rig.joints.len() * 3));
    if values > MAX_RIG_VALUES {
        return Err(MotionError::invalid(
            FORMAT,
            format!(
                "{} frames × {} channels ({} motion frames × {} joints) come to {values} values, more than the {MAX_RIG_VALUES} one export holds: write a shorter motion",
                plan.len(),
                rig.num_channels(),
                m.poses.len(),
                rig.joints.len()
            ),
        ));
    }

    let (_, map) = bvh_to_motion(rig)?;
    let report = map.report();
    let reference = report.geometry_frame;
    let u = Quat::from_mat3(map.source_to_y_up());
    let to_m = map.metres_per_unit();
    let sources = *map.sources();
    let n = rig.joints.len();

    // Rig entries at the reference frame, in our axes and metres.
    let (rots, trans) = rig.local_transforms(reference);
    let mut entries: Vec<Entry> = (0..n)
        .map(|i| Entry {
            parent: rig.joints[i].parent,
            rot: u.mul(rots[i]).mul(u.conj()).normalized(),
            trans: scale(u.rotate(trans[i]), to_m),
        })
        .collect();
    for (i, j) in rig.joints.iter().enumerate() {
        if let Some(site) = j.end_site {
            entries.push(Entry { parent: Some(i), rot: Quat::IDENTITY, trans: scale(u.rotate(site), to_m) });
        }
    }
    let (g_ref, p_ref) = forward(&entries);
    let ref_pose: Pose = std::array::from_fn(|j| source_position(&sources[j], &p_ref, to_m));

    // Which rig joint each of our joints drives (the first of ours wins a shared source).
    let mut driven_by: Vec<Option<usize>> = vec![None; entries.len()];
    for (j, s) in sources.iter().enumerate() {
        if let JointSource::Joint(i) = *s {
            if driven_by[i].is_none() {
                driven_by[i] = Some(j);
            }
        }
    }
    let mut warnings = Vec::new();
    for (i, joint) in rig.joints.iter().enumerate() {
        if let Some(j) = driven_by[i] {
            if rotation_order(&joint.channels).is_none() {
                warnings.push(format!(
                    "{} (our {}) has no three rotation channels: kept at the reference pose",
                    joint.name, JOINT_NAMES[j]
                ));
                driven_by[i] = None;
            }
        }
    }
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); entries.len()];
    for (c, e) in entries.iter().enumerate() {
        if let Some(p) = e.parent {
            children[p].push(c);
        }
    }
    let descendants: Vec<Descendants> = (0..entries.len())
        .map(|i| {
            if i >= n {
                return Vec::new();
            }
            let mut out = Vec::new();
            let mut stack = children[i].clone();
            while let Some(c) = stack.pop() {
                let k = match (c < n, driven_by[c], sources.iter().position(|s| *s == JointSource::Joint(c))) {
                    (true, Some(k), _) => Some(k),
                    (false, _, Some(k)) => Some(k), // an End Site taken as a toe
                    _ => None,
                };
                match k {
                    Some(k) => out.push((k, g_ref[i].inv().rotate(sub(p_ref[c], p_ref[i])))),
                    None => stack.extend(children[c].iter().copied()),
                }
            }
            out.sort_by_key(|d| d.0);
            out
        })
        .collect();

    // The translation holder: the first joint from the pelvis's root down to it with position channels.
    let pelvis_entry = match sources[0] {
        JointSource::Joint(i) => i,
        JointSource::Lerp { a, .. } => a,
        JointSource::Ahead { ankle, .. } => ankle,
    };
    let mut chain = vec![pelvis_entry];
    while let Some(p) = entries[*chain.last().unwrap()].parent {
        chain.push(p);
    }
    chain.reverse();
    let holder = chain.iter().copied().find(|&i| i < n && rig.joints[i].channels.iter().any(|c| !c.is_rotation()));
    let Some(holder) = holder else {
        return Err(MotionError::invalid(
            FORMAT,
            format!(
                "the rig has no position channels on the way from its root {} to the pelvis {}: it cannot move",
                rig.joints[chain[0].min(n - 1)].name,
                rig.joints[pelvis_entry.min(n - 1)].name
            ),
        ));
    };

    // Undriven joints with one driven descendant aim at it (step 3 of the module documentation),
    // relative to their nearest driven ancestor (the joint whose swing placed them).
    let mut driven_ancestor: Vec<Option<usize>> = vec![None; n];
    for i in 0..n {
        driven_ancestor[i] =
            entries[i].parent.and_then(|p| if driven_by[p].is_some() { Some(p) } else { driven_ancestor[p] });
    }
    let aims: Vec<bool> = (0..n)
        .map(|i| {
            driven_ancestor[i].is_some()
                && !chain.contains(&i)
                && driven_by[i].is_none()
                && descendants[i].len() == 1
                && rotation_order(&rig.joints[i].channels).is_some()
        })
        .collect();

    // Our skeleton's global rotations: the reference pose first, then the motion.
    let mut poses = Vec::with_capacity(m.poses.len() + 1);
    poses.push(ref_pose);
    poses.extend_from_slice(&m.poses);
    let fit = fit_rigid(&JointMotion::new(m.fps, poses));
    let globals: Vec<[Quat; NUM_JOINTS]> = fit.local_rotations.iter().map(chain_globals).collect();
    // Targets are the motion's own positions: the fit (our rigid 22-joint skeleton) only lends
    // its rotations, since a rig may hang a joint elsewhere (3ds Max Biped's thighs on the spine).
    let target = &m.poses;
    let leg = |p: &Pose| {
        (norm(sub(p[1], p[4])) + norm(sub(p[4], p[7])) + norm(sub(p[2], p[5])) + norm(sub(p[5], p[8]))) / 2.0
    };
    let motion_leg = target.iter().map(leg).sum::<f32>() / m.poses.len() as f32;
    let rig_leg = leg(&ref_pose);
    let root_scale = if motion_leg > 1e-6 && rig_leg.is_finite() { rig_leg / motion_leg } else { 1.0 };

    // Solve every motion frame (our axes): local rotations of the rig's joints and the holder's translation.
    let mirror = mirror_permutation();
    let mut frames: Vec<(Vec<Quat>, Vec3)> = Vec::with_capacity(m.poses.len());
    for t in 0..m.poses.len() {
        let ours = &globals[t + 1];
        let pose = &target[t];
        let mut g = vec![Quat::IDENTITY; n];
        let mut local = vec![Quat::IDENTITY; n];
        let mut at = vec![[0.0f32; 3]; n]; // positions, the holder at its reference translation
        for i in 0..n {
            let gp = entries[i].parent.map_or(Quat::IDENTITY, |p| g[p]);
            at[i] = match entries[i].parent {
                None => entries[i].trans,
                Some(p) => add(at[p], g[p].rotate(entries[i].trans)),
            };
            g[i] = match driven_by[i] {
                None if aims[i] => {
                    let held = gp.mul(entries[i].rot);
                    let (k, v) = descendants[i][0];
                    let a = driven_ancestor[i].expect("aims only below a driven joint");
                    let ja = driven_by[a].expect("a driven joint");
                    let want = sub(sub(pose[k], pose[ja]), sub(at[i], at[a]));
                    Quat::between(held.rotate(v), want).mul(held).normalized()
                }
                None => gp.mul(entries[i].rot),
                Some(j) => {
                    let d = ours[j].mul(globals[0][j].inv()).mul(g_ref[i]).normalized();
                    swing(d, &descendants[i], j, pose, &mirror).mul(d).normalized()
                }
            };
            local[i] = gp.inv().mul(g[i]).normalized();
        }
        // `at` has the holder at its reference translation; the shift puts the pelvis in place (the
        // holder's parent frame is fixed: only undriven joints lie above it). The pelvis comes
        // from joints, never from an End Site, so `at` covers it.
        let pelvis_now = source_position(&sources[0], &at, to_m);
        let shift = sub(scale(pose[0], root_scale), pelvis_now);
        let holder_parent = entries[holder].parent.map_or(Quat::IDENTITY, |p| g[p]);
        let t_holder = add(entries[holder].trans, holder_parent.inv().rotate(shift));
        frames.push((local, t_holder));
    }

    // Resample, back to the file's axes and unit, and write.
    let uc = u.conj();
    let written: Vec<(Vec<Quat>, Vec3)> = plan
        .iter()
        .map(|&(i0, i1, w)| {
            let (a, ta) = &frames[i0];
            let (b, tb) = &frames[i1];
            let rot = a.iter().zip(b).map(|(x, y)| uc.mul(x.slerp(*y, w)).mul(u).normalized()).collect();
            (rot, scale(uc.rotate(lerp(*ta, *tb, w)), 1.0 / to_m))
        })
        .collect();
    let text = write_file(rig, &written, holder, reference, fps);
    let driven = (0..n).filter_map(|i| driven_by[i].map(|j| (JOINT_NAMES[j].to_string(), rig.joints[i].name.clone())));
    let driven: Vec<(String, String)> = driven.collect();
    let report = RigExportReport {
        kept: n - driven.len(),
        driven,
        reference_frame: reference,
        root_scale,
        fps,
        frames: written.len(),
        warnings,
    };
    Ok(RigExport { text, report })
}

fn check_motion(m: &JointMotion) -> Result<()> {
    if m.poses.is_empty() {
        return Err(MotionError::TooShort { frames: 0, min: 1 });
    }
    if !m.fps.is_finite() || m.fps <= 0.0 {
        return Err(MotionError::invalid(FORMAT, format!("motion frame rate {} fps", m.fps)));
    }
    if let Some(k) = m.poses.iter().position(|p| p.iter().flatten().any(|v| !v.is_finite())) {
        return Err(MotionError::invalid(FORMAT, format!("frame {k} has non-finite joint positions")));
    }
    Ok(())
}

/// Global rotations and positions of the rig entries at their reference pose (parents come
/// before children).
fn forward(entries: &[Entry]) -> (Vec<Quat>, Vec<Vec3>) {
    let mut g: Vec<Quat> = Vec::with_capacity(entries.len());
    let mut p: Vec<Vec3> = Vec::with_capacity(entries.len());
    for e in entries {
        match e.parent {
            None => {
                g.push(e.rot);
                p.push(e.trans);
            }
            Some(q) => {
                let pos = add(p[q], g[q].rotate(e.trans));
                g.push(g[q].mul(e.rot).normalized());
                p.push(pos);
            }
        }
    }
    (g, p)
}

/// Where one of our joints sits, given the rig entries' positions (our axes, metres; `to_m`
/// metres per source unit for an estimated toe's length).
fn source_position(s: &JointSource, p: &[Vec3], to_m: f32) -> Vec3 {
    s.locate(|i| p[i], Some(([0.0, 1.0, 0.0], to_m)))
}

/// Global rotations of our 22 joints from the fit's local ones.
fn chain_globals(local: &[Quat; NUM_JOINTS]) -> [Quat; NUM_JOINTS] {
    let mut g = [Quat::IDENTITY; NUM_JOINTS];
    for j in 0..NUM_JOINTS {
        g[j] = if j == 0 { local[0] } else { g[PARENTS[j]].mul(local[j]).normalized() };
    }
    g
}

/// The swing that points the driven joint's descendant vectors (at global rotation `d`) where the
/// motion's are: step 3 of the module documentation.
fn swing(d: Quat, desc: &Descendants, j: usize, pose: &Pose, mirror: &[usize; NUM_JOINTS]) -> Quat {
    let now = |v: Vec3| d.rotate(v);
    let want = |k: usize| sub(pose[k], pose[j]);
    match desc.len() {
        0 => Quat::IDENTITY,
        1 => Quat::between(now(desc[0].1), want(desc[0].0)),
        _ => {
            let centre = desc.iter().find(|(k, _)| mirror[*k] == *k).or_else(|| desc.first()).unwrap();
            let pair = desc.iter().find(|(k, _)| mirror[*k] != *k && desc.iter().any(|(o, _)| *o == mirror[*k]));
            match pair {
                Some(&(a, va)) => {
                    let b = mirror[a];
                    let vb = desc.iter().find(|(k, _)| *k == b).unwrap().1;
                    let (left, vl, vr) = if a < b { (a, va, vb) } else { (b, vb, va) };
                    let right = mirror[left];
                    align(now(centre.1), want(centre.0), now(sub(vl, vr)), sub(pose[left], pose[right]))
                }
                None => Quat::between(now(centre.1), want(centre.0)),
            }
        }
    }
}

/// The axes of a joint's rotation channels in file order, when there are exactly three distinct ones.
fn rotation_order(channels: &[Channel]) -> Option<[usize; 3]> {
    let axes: Vec<usize> = channels.iter().filter(|c| c.is_rotation()).map(|c| c.axis()).collect();
    match axes[..] {
        [a, b, c] if a != b && b != c && a != c => Some([a, b, c]),
        _ => None,
    }
}

/// The rig's hierarchy as the file had it, then one line of channel values per written frame:
/// rotations from the solve, the holder's position channels from its translation, every other
/// channel at its reference-frame value.
fn write_file(rig: &Bvh, frames: &[(Vec<Quat>, Vec3)], holder: usize, reference: usize, fps: f32) -> String {
    let n = rig.joints.len();
    let mut out = String::with_capacity(4096 + frames.len() * rig.num_channels() * 10);
    out.push_str("HIERARCHY\n");
    let depth = |mut i: usize| {
        let mut d = 0;
        while let Some(p) = rig.joints[i].parent {
            i = p;
            d += 1;
        }
        d
    };
    let mut open: Vec<usize> = Vec::new();
    for (i, j) in rig.joints.iter().enumerate() {
        while let Some(&top) = open.last() {
            if j.parent == Some(top) {
                break;
            }
            open.pop();
            let _ = writeln!(out, "{}}}", "  ".repeat(depth(top)));
        }
        let ind = "  ".repeat(depth(i));
        let kw = if j.parent.is_none() { "ROOT" } else { "JOINT" };
        // A name the reader took with a brace in it ("spine {" from "JOINT spine { {") would read
        // back as another hierarchy: braces in names are written as parentheses.
        let name = j.name.replace('{', "(").replace('}', ")");
        let _ = writeln!(out, "{ind}{kw} {name}\n{ind}{{");
        write_vec(&mut out, &format!("{ind}  OFFSET"), j.offset);
        let names: Vec<&str> = j.channels.iter().map(|c| c.name()).collect();
        let _ = writeln!(out, "{ind}  CHANNELS {} {}", names.len(), names.join(" "));
        if let Some(site) = j.end_site {
            let _ = writeln!(out, "{ind}  End Site\n{ind}  {{");
            write_vec(&mut out, &format!("{ind}    OFFSET"), site);
            let _ = writeln!(out, "{ind}  }}");
        }
        open.push(i);
    }
    while let Some(top) = open.pop() {
        let _ = writeln!(out, "{}}}", "  ".repeat(depth(top)));
    }
    let _ = writeln!(out, "MOTION\nFrames: {}", frames.len());
    out.push_str("Frame Time: ");
    num(&mut out, 1.0 / fps as f64, 7);
    out.push('\n');

    let reference_values = rig.frame(reference);
    let orders: Vec<Option<[usize; 3]>> = rig.joints.iter().map(|j| rotation_order(&j.channels)).collect();
    let mut prev: Vec<Option<[f64; 3]>> = vec![None; n];
    for (rot, t) in frames {
        let mut k = 0;
        let mut first = true;
        for (i, j) in rig.joints.iter().enumerate() {
            let angles = orders[i].map(|o| {
                let e = continuous_degrees(euler_from_mat(&mat64(rot[i]), o), prev[i]);
                prev[i] = Some(e);
                e
            });
            let mut r = 0;
            for c in &j.channels {
                let v = if c.is_rotation() {
                    let v = angles.map_or(reference_values[k] as f64, |a| a[r]);
                    r += 1;
                    v
                } else if i == holder {
                    t[c.axis()] as f64
                } else {
                    reference_values[k] as f64
                };
                if !first {
                    out.push(' ');
                }
                first = false;
                num(&mut out, v, 5);
                k += 1;
            }
        }
        out.push('\n');
    }
    out
}

fn write_vec(out: &mut String, head: &str, v: Vec3) {
    out.push_str(head);
    for x in v {
        out.push(' ');
        num(out, x as f64, 6);
    }
    out.push('\n');
}
