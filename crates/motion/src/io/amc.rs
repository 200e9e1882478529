//! Acclaim ASF (skeleton) + AMC (motion) reading, as used by the CMU motion capture database,
//! and import onto the 22 joints at 20 fps.
//!
//! Conventions (those of the CMU player and the Acclaim format):
//! - lengths and root translation are in ASF length units; one unit is `0.0254 / length` metres
//!   (`:units length 0.45` gives 0.056444 m); angles follow `:units angle` (`deg`/`rad`), AMC
//!   values follow its `:DEGREES`/`:RADIANS` header (degrees when absent);
//! - rotations listed in an order (`axis ... XYZ`, `dof rx ry rz`, root `order`) are applied in
//!   that order: `XYZ` means `R = Rz·Ry·Rx`;
//! - a bone's global rotation is `G = G_parent ⊗ C ⊗ M ⊗ C⁻¹` (C from `axis`, M from the AMC
//!   values), its start point is its parent's end point (the root position for the root's
//!   children), its end point is `start + length · G ⊗ direction`.
//!
//! AMC frames must be numbered contiguously (the CMU files start at 1); every bone with DOFs
//! must appear exactly once per frame. The frame rate is not stored in AMC files: CMU captures
//! at 120 fps ([`CMU_FPS`]).

use crate::error::{MotionError, Result};
use crate::quat::{add, lerp, normalize, scale, Quat, Vec3};
use crate::skeleton::NUM_JOINTS;
use crate::{JointMotion, Pose, FPS};

const ASF: &str = "ASF";
const AMC: &str = "AMC";

/// Most bones accepted in one ASF file.
pub const MAX_BONES: usize = 512;
/// Largest accepted number of AMC frames.
pub const MAX_FRAMES: usize = 1_000_000;
/// Frame rate of CMU AMC files.
pub const CMU_FPS: usize = 120;

/// One degree of freedom of a bone (or the root).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dof {
    Tx,
    Ty,
    Tz,
    Rx,
    Ry,
    Rz,
}

impl Dof {
    fn parse(s: &str) -> Option<Dof> {
        match s.to_ascii_lowercase().as_str() {
            "tx" => Some(Dof::Tx),
            "ty" => Some(Dof::Ty),
            "tz" => Some(Dof::Tz),
            "rx" => Some(Dof::Rx),
            "ry" => Some(Dof::Ry),
            "rz" => Some(Dof::Rz),
            _ => None,
        }
    }
    fn axis(self) -> usize {
        match self {
            Dof::Tx | Dof::Rx => 0,
            Dof::Ty | Dof::Ry => 1,
            Dof::Tz | Dof::Rz => 2,
        }
    }
    fn is_rotation(self) -> bool {
        matches!(self, Dof::Rx | Dof::Ry | Dof::Rz)
    }
}

/// One bone of an ASF skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct AsfBone {
    pub name: String,
    /// `None`: attached to the root.
    pub parent: Option<usize>,
    /// Unit direction of the bone in the global rest frame.
    pub direction: Vec3,
    /// Length in ASF units.
    pub length: f32,
    /// Local frame angles (ASF angle unit) and the axis letters' order (`XYZ` = `[0, 1, 2]`).
    pub axis: Vec3,
    pub axis_order: [usize; 3],
    /// Rotation DOFs in the order their values appear in the AMC file.
    pub dof: Vec<Dof>,
}

/// A parsed ASF skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct Asf {
    pub name: String,
    /// `:units length` (1.0 = inches).
    pub length_unit: f32,
    /// `:units angle` is degrees (else radians).
    pub angle_degrees: bool,
    /// Root DOFs in AMC order (CMU: TX TY TZ RX RY RZ).
    pub root_order: Vec<Dof>,
    pub root_axis_order: [usize; 3],
    pub root_position: Vec3,
    pub root_orientation: Vec3,
    /// Bones in file order; parents always come before children after parsing.
    pub bones: Vec<AsfBone>,
}

/// A parsed AMC motion for a given skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct Amc {
    pub frames: usize,
    /// Number of the first frame (1 in the CMU files).
    pub first_frame_number: usize,
    /// AMC angles are degrees (`:DEGREES`, the default) or radians (`:RADIANS`).
    pub degrees: bool,
    /// `frames × stride` values: the root's DOFs, then each bone's DOFs in bone order.
    pub data: Vec<f32>,
    pub stride: usize,
}

use crate::error::shown;

fn number(format: &'static str, tok: Option<&str>, line: usize, what: &str) -> Result<f32> {
    let tok = tok.ok_or_else(|| MotionError::parse(format, line, format!("number ({what})"), "end of line"))?;
    match tok.parse::<f32>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(MotionError::parse(format, line, format!("finite number ({what})"), shown(tok))),
        Err(_) => Err(MotionError::parse(format, line, format!("number ({what})"), shown(tok))),
    }
}

fn vec3<'a>(format: &'static str, toks: &mut impl Iterator<Item = &'a str>, line: usize, what: &str) -> Result<Vec3> {
    Ok([
        number(format, toks.next(), line, what)?,
        number(format, toks.next(), line, what)?,
        number(format, toks.next(), line, what)?,
    ])
}

fn axis_order(tok: Option<&str>, line: usize) -> Result<[usize; 3]> {
    let bad = |found: &str| MotionError::parse(ASF, line, "axis order (a permutation of XYZ)", shown(found));
    let tok = tok.ok_or_else(|| bad("end of line"))?;
    let mut order = [0usize; 3];
    let chars: Vec<char> = tok.chars().collect();
    if chars.len() != 3 {
        return Err(bad(tok));
    }
    for (i, c) in chars.iter().enumerate() {
        order[i] = match c.to_ascii_uppercase() {
            'X' => 0,
            'Y' => 1,
            'Z' => 2,
            _ => return Err(bad(tok)),
        };
    }
    if order[0] == order[1] || order[1] == order[2] || order[0] == order[2] {
        return Err(bad(tok));
    }
    Ok(order)
}

/// Rotation from Euler angles (radians, indexed by axis) applied in `order` (first applied first).
fn euler(angles: Vec3, order: [usize; 3]) -> Quat {
    apply_in_order(angles, &order)
}

struct BoneDraft {
    line: usize,
    name: Option<String>,
    direction: Option<Vec3>,
    length: Option<f32>,
    axis: Option<(Vec3, [usize; 3])>,
    dof: Vec<Dof>,
}

/// Parses an ASF skeleton. Every malformation is a [`MotionError::Parse`] with its line.
pub fn parse_asf(text: &str) -> Result<Asf> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut asf = Asf {
        name: String::new(),
        length_unit: 1.0,
        angle_degrees: true,
        root_order: Vec::new(),
        root_axis_order: [0, 1, 2],
        root_position: [0.0; 3],
        root_orientation: [0.0; 3],
        bones: Vec::new(),
    };
    #[derive(PartialEq, Clone, Copy)]
    enum Section {
        None,
        Skip,
        Units,
        Root,
        BoneData,
        Hierarchy,
    }
    let mut section = Section::None;
    let mut seen_any = false;
    let mut have_root = false;
    let mut have_bonedata = false;
    let mut draft: Option<BoneDraft> = None;
    let mut in_hierarchy_block = false;
    let mut hierarchy: Vec<(usize, String, Vec<String>)> = Vec::new();
    let mut last_line = 1;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let mut toks = raw.split_whitespace();
        let Some(first) = toks.next() else { continue };
        last_line = line;
        if first.starts_with('#') {
            continue;
        }
        if let Some(key) = first.strip_prefix(':') {
            if draft.is_some() {
                return Err(MotionError::parse(ASF, line, "'end' of the bone block", shown(first)));
            }
            seen_any = true;
            section = match key.to_ascii_lowercase().as_str() {
                "version" | "documentation" => Section::Skip,
                "name" => {
                    asf.name = toks.collect::<Vec<_>>().join(" ");
                    Section::Skip
                }
                "units" => Section::Units,
                "root" => {
                    have_root = true;
                    Section::Root
                }
                "bonedata" => {
                    have_bonedata = true;
                    Section::BoneData
                }
                "hierarchy" => Section::Hierarchy,
                _ => Section::Skip,
            };
            continue;
        }
        if !seen_any {
            return Err(MotionError::parse(
                ASF,
                line,
                "an ASF section such as ':version' (not an ASF file?)",
                shown(first),
            ));
        }
        let key = first.to_ascii_lowercase();
        match section {
            Section::None | Section::Skip => {}
            Section::Units => match key.as_str() {
                "length" => {
                    let v = number(ASF, toks.next(), line, "length unit")?;
                    if v <= 0.0 {
                        return Err(MotionError::parse(ASF, line, "a positive length unit", v.to_string()));
                    }
                    asf.length_unit = v;
                }
                "angle" => match toks.next().map(|t| t.to_ascii_lowercase()) {
                    Some(t) if t.starts_with("deg") => asf.angle_degrees = true,
                    Some(t) if t.starts_with("rad") => asf.angle_degrees = false,
                    other => {
                        return Err(MotionError::parse(
                            ASF,
                            line,
                            "'deg' or 'rad'",
                            other.unwrap_or_else(|| "end of line".into()),
                        ))
                    }
                },
                _ => {}
            },
            Section::Root => match key.as_str() {
                "order" => {
                    asf.root_order.clear();
                    for t in toks {
                        let d = Dof::parse(t)
                            .ok_or_else(|| MotionError::parse(ASF, line, "root DOF (TX TY TZ RX RY RZ)", shown(t)))?;
                        if asf.root_order.contains(&d) || asf.root_order.len() >= 6 {
                            return Err(MotionError::parse(ASF, line, "each root DOF once", shown(t)));
                        }
                        asf.root_order.push(d);
                    }
                }
                "axis" => asf.root_axis_order = axis_order(toks.next(), line)?,
                "position" => asf.root_position = vec3(ASF, &mut toks, line, "root position")?,
                "orientation" => asf.root_orientation = vec3(ASF, &mut toks, line, "root orientation")?,
                _ => return Err(MotionError::parse(ASF, line, "order, axis, position or orientation", shown(first))),
            },
            Section::BoneData => {
                if key == "begin" {
                    if draft.is_some() {
                        return Err(MotionError::parse(ASF, line, "'end' of the bone block", "begin"));
                    }
                    if asf.bones.len() >= MAX_BONES {
                        return Err(MotionError::parse(
                            ASF,
                            line,
                            format!("at most {MAX_BONES} bones"),
                            "another bone",
                        ));
                    }
                    draft = Some(BoneDraft {
                        line,
                        name: None,
                        direction: None,
                        length: None,
                        axis: None,
                        dof: Vec::new(),
                    });
                    continue;
                }
                let Some(d) = draft.as_mut() else {
                    return Err(MotionError::parse(ASF, line, "'begin' of a bone block", shown(first)));
                };
                match key.as_str() {
                    "id" | "bodymass" | "cofmass" | "limits" => {}
                    _ if first.starts_with('(') => {} // continuation of limits
                    "name" => {
                        let n = toks.next().ok_or_else(|| MotionError::parse(ASF, line, "bone name", "end of line"))?;
                        if n.eq_ignore_ascii_case("root") || asf.bones.iter().any(|b| b.name == n) {
                            return Err(MotionError::parse(ASF, line, "a new bone name", shown(n)));
                        }
                        d.name = Some(n.to_string());
                    }
                    "direction" => d.direction = Some(vec3(ASF, &mut toks, line, "bone direction")?),
                    "length" => {
                        let v = number(ASF, toks.next(), line, "bone length")?;
                        if v < 0.0 {
                            return Err(MotionError::parse(ASF, line, "a bone length ≥ 0", v.to_string()));
                        }
                        d.length = Some(v);
                    }
                    "axis" => {
                        let a = vec3(ASF, &mut toks, line, "bone axis angle")?;
                        d.axis = Some((a, axis_order(toks.next(), line)?));
                    }
                    "dof" => {
                        d.dof.clear();
                        for t in toks {
                            match Dof::parse(t) {
                                Some(x) if x.is_rotation() && !d.dof.contains(&x) => d.dof.push(x),
                                _ => {
                                    return Err(MotionError::parse(
                                        ASF,
                                        line,
                                        "bone DOFs rx, ry, rz (each once)",
                                        shown(t),
                                    ))
                                }
                            }
                        }
                    }
                    "end" => {
                        let d = draft.take().expect("draft present");
                        let missing = |what: &str| {
                            MotionError::parse(
                                ASF,
                                line,
                                format!("'{what}' in the bone block opened on line {}", d.line),
                                "end",
                            )
                        };
                        let name = d.name.clone().ok_or_else(|| missing("name"))?;
                        let direction = d.direction.ok_or_else(|| missing("direction"))?;
                        let length = d.length.ok_or_else(|| missing("length"))?;
                        let (axis, axis_order) = d.axis.ok_or_else(|| missing("axis"))?;
                        asf.bones.push(AsfBone {
                            name,
                            parent: None,
                            direction: normalize(direction),
                            length,
                            axis,
                            axis_order,
                            dof: d.dof,
                        });
                    }
                    _ => {} // other per-bone fields are not used
                }
            }
            Section::Hierarchy => {
                if key == "begin" {
                    in_hierarchy_block = true;
                } else if key == "end" {
                    in_hierarchy_block = false;
                } else if !in_hierarchy_block {
                    return Err(MotionError::parse(ASF, line, "'begin' of the hierarchy", shown(first)));
                } else {
                    hierarchy.push((line, first.to_string(), toks.map(str::to_string).collect()));
                }
            }
        }
    }
    if !seen_any {
        return Err(MotionError::parse(ASF, 1, "an ASF skeleton", "an empty file"));
    }
    if draft.is_some() {
        return Err(MotionError::parse(ASF, last_line, "'end' of the bone block", "end of file"));
    }
    if !have_root || !have_bonedata {
        let what = if !have_root { ":root" } else { ":bonedata" };
        return Err(MotionError::parse(ASF, last_line, format!("a '{what}' section"), "end of file"));
    }
    if asf.root_order.is_empty() {
        asf.root_order = vec![Dof::Tx, Dof::Ty, Dof::Tz, Dof::Rx, Dof::Ry, Dof::Rz];
    }
    // Parents from the hierarchy; every bone must hang from the root.
    let mut attached = vec![false; asf.bones.len()];
    for (line, parent, children) in &hierarchy {
        let p = if parent.eq_ignore_ascii_case("root") {
            None
        } else {
            Some(
                asf.bones
                    .iter()
                    .position(|b| &b.name == parent)
                    .ok_or_else(|| MotionError::parse(ASF, *line, "a bone named in :bonedata", shown(parent)))?,
            )
        };
        for c in children {
            let ci = asf
                .bones
                .iter()
                .position(|b| &b.name == c)
                .ok_or_else(|| MotionError::parse(ASF, *line, "a bone named in :bonedata", shown(c)))?;
            if attached[ci] || Some(ci) == p {
                return Err(MotionError::parse(ASF, *line, "each bone with one parent", format!("{c} attached again")));
            }
            attached[ci] = true;
            asf.bones[ci].parent = p;
        }
    }
    // Order bones so that parents come first; unreachable bones (cycles, unattached) are errors.
    let n = asf.bones.len();
    let mut order: Vec<usize> = Vec::with_capacity(n);
    let mut placed = vec![false; n];
    let mut frontier: Vec<usize> = (0..n).filter(|&i| attached[i] && asf.bones[i].parent.is_none()).collect();
    while let Some(b) = frontier.pop() {
        placed[b] = true;
        order.push(b);
        frontier.extend((0..n).rev().filter(|&c| attached[c] && !placed[c] && asf.bones[c].parent == Some(b)));
    }
    if let Some(bad) = (0..n).find(|&i| !placed[i]) {
        return Err(MotionError::parse(
            ASF,
            last_line,
            "every bone connected to the root in :hierarchy",
            format!("bone '{}' not connected", shown(&asf.bones[bad].name)),
        ));
    }
    let mut new_index = vec![0usize; n];
    for (k, &old) in order.iter().enumerate() {
        new_index[old] = k;
    }
    let mut bones: Vec<AsfBone> = order.iter().map(|&old| asf.bones[old].clone()).collect();
    for b in &mut bones {
        b.parent = b.parent.map(|p| new_index[p]);
    }
    asf.bones = bones;
    Ok(asf)
}

impl Asf {
    /// Metres per ASF length unit (`0.0254 / length`).
    pub fn metres_per_unit(&self) -> f32 {
        0.0254 / self.length_unit
    }

    pub fn bone_index(&self, name: &str) -> Option<usize> {
        self.bones.iter().position(|b| b.name == name)
    }

    /// Values per AMC frame: the root's DOFs plus every bone's.
    pub fn stride(&self) -> usize {
        self.root_order.len() + self.bones.iter().map(|b| b.dof.len()).sum::<usize>()
    }

    fn angle(&self, v: f32) -> f32 {
        if self.angle_degrees {
            v.to_radians()
        } else {
            v
        }
    }

    /// Root position and the start and end points of every bone for one AMC frame (ASF units).
    /// `values` is one frame of [`Amc::data`]; `degrees` its angle unit.
    pub fn bone_points(&self, values: &[f32], degrees: bool) -> (Vec3, Vec<(Vec3, Vec3)>) {
        let ang = |v: f32| if degrees { v.to_radians() } else { v };
        let mut k = 0;
        let mut root_t = self.root_position;
        let mut root_r = [0.0f32; 3];
        let mut root_rot_order: Vec<usize> = Vec::with_capacity(3);
        for d in &self.root_order {
            let v = values[k];
            k += 1;
            if d.is_rotation() {
                root_r[d.axis()] = ang(v);
                root_rot_order.push(d.axis());
            } else {
                root_t[d.axis()] = v;
            }
        }
        let m_root = apply_in_order(root_r, &root_rot_order);
        let c_root = euler(self.root_orientation.map(|a| self.angle(a)), self.root_axis_order);
        let g_root = c_root.mul(m_root).mul(c_root.inv());
        let mut globals: Vec<Quat> = Vec::with_capacity(self.bones.len());
        let mut points: Vec<(Vec3, Vec3)> = Vec::with_capacity(self.bones.len());
        for b in &self.bones {
            let mut r = [0.0f32; 3];
            let mut order: Vec<usize> = Vec::with_capacity(3);
            for d in &b.dof {
                r[d.axis()] = ang(values[k]);
                order.push(d.axis());
                k += 1;
            }
            let c = euler(b.axis.map(|a| self.angle(a)), b.axis_order);
            let m = apply_in_order(r, &order);
            let (g_parent, start) = match b.parent {
                None => (g_root, root_t),
                Some(p) => (globals[p], points[p].1),
            };
            let g = g_parent.mul(c).mul(m).mul(c.inv());
            let end = add(start, scale(g.rotate(b.direction), b.length));
            globals.push(g);
            points.push((start, end));
        }
        (root_t, points)
    }
}

/// Rotation applying the angles (radians, indexed by axis) about the axes in `order`, first first.
fn apply_in_order(angles: Vec3, order: &[usize]) -> Quat {
    let mut q = Quat::IDENTITY;
    for &a in order {
        let mut axis = [0.0; 3];
        axis[a] = 1.0;
        q = Quat::from_axis_angle(axis, angles[a]).mul(q);
    }
    q
}

/// Parses an AMC motion for `asf`. Every malformation is a [`MotionError::Parse`] with its line.
pub fn parse_amc(text: &str, asf: &Asf) -> Result<Amc> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let stride = asf.stride();
    // Offset of each bone's values in a frame (root first).
    let mut offsets = Vec::with_capacity(asf.bones.len());
    let mut o = asf.root_order.len();
    for b in &asf.bones {
        offsets.push(o);
        o += b.dof.len();
    }
    let mut amc = Amc { frames: 0, first_frame_number: 1, degrees: true, data: Vec::new(), stride };
    // Bones present in the current frame (root at index bones.len()).
    let mut seen = vec![false; asf.bones.len() + 1];
    let mut frame_line = 0usize;
    let mut in_frame = false;
    let mut saw_anything = false;
    let check_complete = |seen: &[bool], frame_number: usize, line: usize, found: &str| -> Result<()> {
        if let Some(i) = (0..seen.len()).find(|&i| {
            !seen[i] && (if i == asf.bones.len() { !asf.root_order.is_empty() } else { !asf.bones[i].dof.is_empty() })
        }) {
            let name = if i == asf.bones.len() { "root" } else { asf.bones[i].name.as_str() };
            return Err(MotionError::parse(
                AMC,
                line,
                format!("a line for bone '{}' in frame {frame_number}", shown(name)),
                found,
            ));
        }
        Ok(())
    };
    let mut last_line = 1usize;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let mut toks = raw.split_whitespace();
        let Some(first) = toks.next() else { continue };
        last_line = line;
        if first.starts_with('#') {
            continue;
        }
        saw_anything = true;
        if let Some(key) = first.strip_prefix(':') {
            if in_frame {
                return Err(MotionError::parse(AMC, line, "bone line or frame number", shown(first)));
            }
            match key.to_ascii_uppercase().as_str() {
                "DEGREES" => amc.degrees = true,
                "RADIANS" => amc.degrees = false,
                _ => {} // :FULLY-SPECIFIED and others
            }
            continue;
        }
        if first.bytes().all(|c| c.is_ascii_digit()) {
            if toks.next().is_some() {
                return Err(MotionError::parse(AMC, line, "a frame number alone on its line", shown(raw.trim())));
            }
            let n: usize = first.parse().map_err(|_| MotionError::parse(AMC, line, "a frame number", shown(first)))?;
            if in_frame {
                check_complete(&seen, amc.first_frame_number + amc.frames - 1, frame_line, "the next frame")?;
                let expected = amc.first_frame_number + amc.frames;
                if n != expected {
                    return Err(MotionError::parse(AMC, line, format!("frame number {expected}"), shown(first)));
                }
            } else {
                amc.first_frame_number = n;
            }
            if amc.frames >= MAX_FRAMES {
                return Err(MotionError::parse(AMC, line, format!("at most {MAX_FRAMES} frames"), "more frames"));
            }
            in_frame = true;
            amc.frames += 1;
            amc.data.resize(amc.frames * stride, 0.0);
            seen.iter_mut().for_each(|s| *s = false);
            frame_line = line;
            continue;
        }
        if !in_frame {
            return Err(MotionError::parse(AMC, line, "a frame number (not an AMC file?)", shown(first)));
        }
        let (slot, start, count) = if first.eq_ignore_ascii_case("root") {
            (asf.bones.len(), 0, asf.root_order.len())
        } else {
            match asf.bone_index(first) {
                Some(b) => (b, offsets[b], asf.bones[b].dof.len()),
                None => return Err(MotionError::parse(AMC, line, "a bone of the ASF skeleton", shown(first))),
            }
        };
        if seen[slot] {
            return Err(MotionError::parse(
                AMC,
                line,
                format!("bone '{}' once per frame", shown(first)),
                "a second line",
            ));
        }
        seen[slot] = true;
        let base = (amc.frames - 1) * stride + start;
        let mut got = 0usize;
        for tok in toks {
            if got < count {
                amc.data[base + got] = number(AMC, Some(tok), line, "DOF value")?;
            }
            got += 1;
        }
        if got != count {
            return Err(MotionError::parse(
                AMC,
                line,
                format!("{count} values for '{}'", shown(first)),
                format!("{got} values"),
            ));
        }
    }
    if !saw_anything {
        return Err(MotionError::parse(AMC, 1, "AMC motion", "an empty file"));
    }
    if in_frame {
        check_complete(&seen, amc.first_frame_number + amc.frames - 1, last_line, "end of file")?;
    }
    Ok(amc)
}

impl Amc {
    /// The values of one frame. Panics if `frame >= self.frames`.
    pub fn frame(&self, frame: usize) -> &[f32] {
        assert!(frame < self.frames, "frame {frame} out of range ({} frames)", self.frames);
        &self.data[frame * self.stride..(frame + 1) * self.stride]
    }
}

/// Names of the CMU bones the joint map uses.
const CMU_BONES: [&str; 22] = [
    "lfemur",
    "ltibia",
    "lfoot",
    "ltoes",
    "rfemur",
    "rtibia",
    "rfoot",
    "rtoes",
    "lowerback",
    "upperback",
    "thorax",
    "lowerneck",
    "upperneck",
    "lclavicle",
    "lhumerus",
    "lradius",
    "lwrist",
    "rclavicle",
    "rhumerus",
    "rradius",
    "rwrist",
    "root",
];

/// Where each of our joints sits on the CMU skeleton (DESIGN "From our sources to 22 joints").
#[derive(Clone, Copy)]
enum At {
    Root,
    Start(usize),
    End(usize),
    Mid(usize),
}

fn cmu_map(asf: &Asf) -> Result<[At; NUM_JOINTS]> {
    let missing: Vec<&str> = CMU_BONES[..21].iter().copied().filter(|n| asf.bone_index(n).is_none()).collect();
    if !missing.is_empty() {
        return Err(MotionError::Mapping(format!(
            "ASF skeleton lacks the CMU bones {} (only the CMU bone naming is supported)",
            missing.join(", ")
        )));
    }
    let b = |n: &str| asf.bone_index(n).expect("checked above");
    Ok([
        At::Root,                 // 0 pelvis
        At::Start(b("lfemur")),   // 1 left_hip
        At::Start(b("rfemur")),   // 2 right_hip
        At::End(b("lowerback")),  // 3 spine1
        At::Start(b("ltibia")),   // 4 left_knee
        At::Start(b("rtibia")),   // 5 right_knee
        At::End(b("upperback")),  // 6 spine2
        At::Start(b("lfoot")),    // 7 left_ankle
        At::Start(b("rfoot")),    // 8 right_ankle
        At::End(b("thorax")),     // 9 spine3
        At::Start(b("ltoes")),    // 10 left_foot
        At::Start(b("rtoes")),    // 11 right_foot
        At::End(b("lowerneck")),  // 12 neck
        At::Mid(b("lclavicle")),  // 13 left_collar
        At::Mid(b("rclavicle")),  // 14 right_collar
        At::End(b("upperneck")),  // 15 head
        At::Start(b("lhumerus")), // 16 left_shoulder
        At::Start(b("rhumerus")), // 17 right_shoulder
        At::Start(b("lradius")),  // 18 left_elbow
        At::Start(b("rradius")),  // 19 right_elbow
        At::Start(b("lwrist")),   // 20 left_wrist
        At::Start(b("rwrist")),   // 21 right_wrist
    ])
}

/// Our 22 joints (metres, Y up) of one AMC frame.
pub fn cmu_pose(asf: &Asf, amc: &Amc, frame: usize) -> Result<Pose> {
    let map = cmu_map(asf)?;
    Ok(pose_from_map(asf, amc, frame, &map))
}

fn pose_from_map(asf: &Asf, amc: &Amc, frame: usize, map: &[At; NUM_JOINTS]) -> Pose {
    let (root, pts) = asf.bone_points(amc.frame(frame), amc.degrees);
    let s = asf.metres_per_unit();
    std::array::from_fn(|j| {
        let p = match map[j] {
            At::Root => root,
            At::Start(b) => pts[b].0,
            At::End(b) => pts[b].1,
            At::Mid(b) => lerp(pts[b].0, pts[b].1, 0.5),
        };
        scale(p, s)
    })
}

/// Imports a CMU ASF skeleton and AMC motion (120 fps) as a 22-joint motion at 20 fps: every
/// 6th frame from the first, so `n` source frames give `⌈n / 6⌉`.
pub fn import_asf_amc(asf_text: &str, amc_text: &str) -> Result<JointMotion> {
    let asf = parse_asf(asf_text)?;
    let amc = parse_amc(amc_text, &asf)?;
    if amc.frames == 0 {
        return Err(MotionError::TooShort { frames: 0, min: 1 });
    }
    let map = cmu_map(&asf)?;
    let step = CMU_FPS / FPS as usize;
    let mut poses = Vec::with_capacity(amc.frames.div_ceil(step));
    for f in (0..amc.frames).step_by(step) {
        let pose = pose_from_map(&asf, &amc, f, &map);
        if pose.iter().flatten().any(|v| !v.is_finite()) {
            return Err(MotionError::invalid(
                AMC,
                format!("joint positions overflow at frame {}", amc.first_frame_number + f),
            ));
        }
        poses.push(pose);
    }
    Ok(JointMotion::new(FPS, poses))
}
