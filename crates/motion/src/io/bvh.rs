//! BVH (Biovision hierarchy) reading: a strict parser for any well-formed file (any channel
//! count and order per joint, End Sites, several roots, LF or CRLF, tabs, trailing spaces),
//! forward kinematics to global positions, and import onto the 22-joint skeleton at 20 fps.
//!
//! Conventions of the format as read here:
//! - a joint's local translation is its OFFSET, where each position channel present replaces the
//!   matching OFFSET component;
//! - its local rotation is the product of its rotation channels in the order they are listed
//!   (`Zrotation Xrotation Yrotation` gives `R = Rz·Rx·Ry`), angles in degrees;
//! - `global(child) = global(parent) ⊗ local(child)` and
//!   `position(child) = position(parent) + global_rotation(parent) ⊗ translation(child)`.
//!
//! Limits (each exceeded limit is a typed error, never an allocation): hierarchy depth ≤ 64,
//! joints ≤ 512, channels ≤ 6 per joint, frames ≤ 1 000 000. The motion data grows only as
//! lines arrive, and the number of data lines must equal the declared `Frames:`.

use crate::error::{MotionError, Result};
use crate::quat::{add, lerp, Quat, Vec3};
use crate::resample::{resample_times, resampled_len, MAX_UPSAMPLE};
use crate::retarget::{map_skeleton_frames, MappingReport, RigMap, SourceSkeleton};
use crate::{JointMotion, FPS};

const FORMAT: &str = "BVH";

/// Deepest accepted hierarchy (the root is at depth 1).
pub const MAX_DEPTH: usize = 64;
/// Most joints accepted in one file (End Sites not counted).
pub const MAX_JOINTS: usize = 512;
/// Most channels one joint may carry.
pub const MAX_CHANNELS_PER_JOINT: usize = 6;
/// Largest accepted frame count.
pub const MAX_FRAMES: usize = 1_000_000;

/// One motion channel of a joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    /// Reads a channel name, ignoring ASCII case.
    pub fn parse(s: &str) -> Option<Channel> {
        const ALL: [Channel; 6] = [
            Channel::Xposition,
            Channel::Yposition,
            Channel::Zposition,
            Channel::Xrotation,
            Channel::Yrotation,
            Channel::Zrotation,
        ];
        ALL.into_iter().find(|c| c.name().eq_ignore_ascii_case(s))
    }

    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    pub fn is_rotation(self) -> bool {
        matches!(self, Channel::Xrotation | Channel::Yrotation | Channel::Zrotation)
    }

    /// 0, 1 or 2 for X, Y, Z.
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }
}

/// One joint of the hierarchy. Joints are stored in file order (depth-first), so a parent
/// always comes before its children.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhJoint {
    pub name: String,
    pub parent: Option<usize>,
    /// Rest translation from the parent, in the file's unit.
    pub offset: Vec3,
    pub channels: Vec<Channel>,
    /// Offset of the joint's End Site, when it has one (the first, if several).
    pub end_site: Option<Vec3>,
}

/// A parsed BVH file.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    pub joints: Vec<BvhJoint>,
    /// Seconds per frame (`Frame Time:`), finite and positive.
    pub frame_time: f32,
    pub frames: usize,
    /// Channel values, `frames × num_channels`, row-major, in hierarchy order.
    pub data: Vec<f32>,
}

use crate::error::shown;

/// Whitespace tokens with their 1-based line numbers, line by line (CR counts as whitespace).
struct Lexer<'a> {
    lines: std::iter::Enumerate<std::str::Split<'a, char>>,
    cur: Vec<&'a str>,
    pos: usize,
    line: usize,
}

impl<'a> Lexer<'a> {
    fn new(text: &'a str) -> Self {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        Lexer { lines: text.split('\n').enumerate(), cur: Vec::new(), pos: 0, line: 0 }
    }

    /// Next token and its line, or `None` at the end of the text.
    fn next(&mut self) -> Option<(usize, &'a str)> {
        loop {
            if self.pos < self.cur.len() {
                self.pos += 1;
                return Some((self.line, self.cur[self.pos - 1]));
            }
            let (i, l) = self.lines.next()?;
            self.line = i + 1;
            self.cur.clear();
            self.cur.extend(l.split_whitespace());
            self.pos = 0;
        }
    }

    /// Line number to report for an error at the current position (the last line read, or 1).
    fn here(&self) -> usize {
        self.line.max(1)
    }

    /// The next token, or a "truncated file" error saying what was expected.
    fn expect_any(&mut self, expected: &str) -> Result<(usize, &'a str)> {
        match self.next() {
            Some(t) => Ok(t),
            None => Err(MotionError::parse(FORMAT, self.here(), expected, "end of file")),
        }
    }

    /// The next token, which must be `keyword` (ASCII case ignored).
    fn expect_keyword(&mut self, keyword: &str) -> Result<usize> {
        let (line, tok) = self.expect_any(&format!("'{keyword}'"))?;
        if tok.eq_ignore_ascii_case(keyword) {
            Ok(line)
        } else {
            Err(MotionError::parse(FORMAT, line, format!("'{keyword}'"), shown(tok)))
        }
    }

    /// The remaining tokens of the current line, joined by single spaces (joint names may
    /// contain spaces, e.g. `Bip01 L Thigh`). A trailing `{` is left for the caller.
    fn rest_of_line(&mut self) -> String {
        let mut end = self.cur.len();
        if end > self.pos && self.cur[end - 1] == "{" {
            end -= 1;
        }
        let name = self.cur[self.pos..end].join(" ");
        self.pos = end;
        name
    }

    fn line_has_more(&self) -> bool {
        self.pos < self.cur.len()
    }

    fn number(&mut self, what: &str) -> Result<f32> {
        let (line, tok) = self.expect_any(what)?;
        parse_number(tok, line, what)
    }

    fn vec3(&mut self, what: &str) -> Result<Vec3> {
        Ok([self.number(what)?, self.number(what)?, self.number(what)?])
    }
}

/// A finite number, or a typed error naming the token.
fn parse_number(tok: &str, line: usize, what: &str) -> Result<f32> {
    match tok.parse::<f32>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(MotionError::parse(FORMAT, line, format!("finite number ({what})"), shown(tok))),
        Err(_) => Err(MotionError::parse(FORMAT, line, format!("number ({what})"), shown(tok))),
    }
}

struct HierarchyParser<'a, 'b> {
    lex: &'b mut Lexer<'a>,
    joints: Vec<BvhJoint>,
}

impl HierarchyParser<'_, '_> {
    /// Parses one joint block after its `ROOT`/`JOINT` keyword (read at `line`).
    fn joint(&mut self, parent: Option<usize>, depth: usize, line: usize) -> Result<()> {
        if depth > MAX_DEPTH {
            return Err(MotionError::parse(
                FORMAT,
                line,
                format!("hierarchy depth at most {MAX_DEPTH}"),
                format!("depth {depth}"),
            ));
        }
        if self.joints.len() >= MAX_JOINTS {
            return Err(MotionError::parse(
                FORMAT,
                line,
                format!("at most {MAX_JOINTS} joints"),
                format!("joint number {}", self.joints.len() + 1),
            ));
        }
        let name = self.lex.rest_of_line();
        if name.is_empty() {
            return Err(MotionError::parse(FORMAT, line, "joint name", "end of line"));
        }
        self.lex.expect_keyword("{")?;
        let index = self.joints.len();
        self.joints.push(BvhJoint { name, parent, offset: [0.0; 3], channels: Vec::new(), end_site: None });
        let mut have_offset = false;
        let mut have_channels = false;
        loop {
            let (tl, tok) = self.lex.expect_any("OFFSET, CHANNELS, JOINT, End Site or '}'")?;
            if tok.eq_ignore_ascii_case("OFFSET") {
                if have_offset {
                    return Err(MotionError::parse(FORMAT, tl, "one OFFSET per joint", "a second OFFSET"));
                }
                self.joints[index].offset = self.lex.vec3("OFFSET component")?;
                have_offset = true;
            } else if tok.eq_ignore_ascii_case("CHANNELS") {
                if have_channels {
                    return Err(MotionError::parse(FORMAT, tl, "one CHANNELS per joint", "a second CHANNELS"));
                }
                let (cl, ctok) = self.lex.expect_any("channel count")?;
                let n: usize = match ctok.parse::<usize>() {
                    Ok(n) if n <= MAX_CHANNELS_PER_JOINT => n,
                    _ => {
                        return Err(MotionError::parse(
                            FORMAT,
                            cl,
                            format!("channel count 0 to {MAX_CHANNELS_PER_JOINT}"),
                            shown(ctok),
                        ))
                    }
                };
                let mut channels = Vec::with_capacity(n);
                for _ in 0..n {
                    let (nl, ntok) = self.lex.expect_any("channel name")?;
                    match Channel::parse(ntok) {
                        Some(c) => channels.push(c),
                        None => {
                            return Err(MotionError::parse(
                                FORMAT,
                                nl,
                                "channel name (Xposition ... Zrotation)",
                                shown(ntok),
                            ))
                        }
                    }
                }
                self.joints[index].channels = channels;
                have_channels = true;
            } else if tok.eq_ignore_ascii_case("JOINT") {
                if !have_offset {
                    return Err(MotionError::parse(FORMAT, tl, "OFFSET before child joints", "JOINT"));
                }
                self.joint(Some(index), depth + 1, tl)?;
            } else if tok.eq_ignore_ascii_case("End") {
                if !have_offset {
                    return Err(MotionError::parse(FORMAT, tl, "OFFSET before End Site", "End"));
                }
                self.lex.expect_keyword("Site")?;
                self.lex.expect_keyword("{")?;
                self.lex.expect_keyword("OFFSET")?;
                let site = self.lex.vec3("End Site OFFSET component")?;
                self.lex.expect_keyword("}")?;
                let j = &mut self.joints[index];
                if j.end_site.is_none() {
                    j.end_site = Some(site);
                }
            } else if tok == "}" {
                if !have_offset {
                    return Err(MotionError::parse(FORMAT, tl, "OFFSET in the joint", "'}'"));
                }
                return Ok(());
            } else {
                return Err(MotionError::parse(FORMAT, tl, "OFFSET, CHANNELS, JOINT, End Site or '}'", shown(tok)));
            }
        }
    }
}

/// Parses a BVH file. Every malformation is a [`MotionError::Parse`] with its line.
pub fn parse_bvh(text: &str) -> Result<Bvh> {
    let mut lex = Lexer::new(text);
    match lex.next() {
        None => return Err(MotionError::parse(FORMAT, 1, "'HIERARCHY'", "an empty file")),
        Some((_, t)) if t.eq_ignore_ascii_case("HIERARCHY") => {}
        Some((l, t)) => return Err(MotionError::parse(FORMAT, l, "'HIERARCHY' (not a BVH file?)", shown(t))),
    }
    let mut hp = HierarchyParser { lex: &mut lex, joints: Vec::new() };
    loop {
        let (l, t) = hp.lex.expect_any("ROOT or MOTION")?;
        if t.eq_ignore_ascii_case("ROOT") {
            hp.joint(None, 1, l)?;
        } else if t.eq_ignore_ascii_case("MOTION") {
            if hp.joints.is_empty() {
                return Err(MotionError::parse(FORMAT, l, "ROOT before MOTION", "MOTION"));
            }
            break;
        } else {
            return Err(MotionError::parse(FORMAT, l, "ROOT or MOTION", shown(t)));
        }
    }
    let joints = hp.joints;
    let num_channels: usize = joints.iter().map(|j| j.channels.len()).sum();

    // "Frames:" N (also "Frames :" N).
    let (l, t) = lex.expect_any("'Frames:'")?;
    if t.eq_ignore_ascii_case("Frames") {
        lex.expect_keyword(":")?;
    } else if !t.eq_ignore_ascii_case("Frames:") {
        return Err(MotionError::parse(FORMAT, l, "'Frames:'", shown(t)));
    }
    let (fl, ft) = lex.expect_any("frame count")?;
    let declared: usize = match ft.parse::<u64>() {
        Ok(n) if n <= MAX_FRAMES as u64 => n as usize,
        Ok(_) => {
            return Err(MotionError::parse(FORMAT, fl, format!("a frame count of at most {MAX_FRAMES}"), shown(ft)))
        }
        Err(_) => return Err(MotionError::parse(FORMAT, fl, "frame count (a whole number)", shown(ft))),
    };
    // "Frame Time:" t (also "Frame Time :" t).
    lex.expect_keyword("Frame")?;
    let (l, t) = lex.expect_any("'Time:'")?;
    if t.eq_ignore_ascii_case("Time") {
        lex.expect_keyword(":")?;
    } else if !t.eq_ignore_ascii_case("Time:") {
        return Err(MotionError::parse(FORMAT, l, "'Time:'", shown(t)));
    }
    let (tl, tt) = lex.expect_any("frame time")?;
    let frame_time = parse_number(tt, tl, "frame time")?;
    if frame_time <= 0.0 {
        return Err(MotionError::parse(FORMAT, tl, "a positive frame time in seconds", shown(tt)));
    }
    if lex.line_has_more() {
        let (l, t) = lex.next().expect("token present");
        return Err(MotionError::parse(FORMAT, l, "end of line after the frame time", shown(t)));
    }

    // Motion lines: one frame per non-blank line, exactly `num_channels` values each.
    let mut data: Vec<f32> = Vec::new();
    let mut frames = 0usize;
    let mut last_line = tl;
    for (i, raw) in lex.lines.by_ref() {
        let line = i + 1;
        let mut toks = raw.split_whitespace().peekable();
        if toks.peek().is_none() {
            continue;
        }
        last_line = line;
        if frames == declared {
            return Err(MotionError::parse(
                FORMAT,
                line,
                format!("end of file after {declared} frames (Frames: {declared})"),
                "another line of motion data",
            ));
        }
        let start = data.len();
        let mut count = 0usize;
        for tok in toks {
            count += 1;
            if count > num_channels {
                continue; // counted for the message below, not stored
            }
            data.push(parse_number(tok, line, "channel value")?);
        }
        if count != num_channels {
            data.truncate(start);
            return Err(MotionError::parse(
                FORMAT,
                line,
                format!("{num_channels} values per frame (channels declared in HIERARCHY)"),
                format!("{count} values"),
            ));
        }
        frames += 1;
    }
    if frames != declared {
        return Err(MotionError::parse(
            FORMAT,
            last_line,
            format!("{declared} frames of motion data (Frames: {declared})"),
            format!("{frames} frames (file truncated?)"),
        ));
    }
    Ok(Bvh { joints, frame_time, frames, data })
}

impl Bvh {
    /// Total channels per frame.
    pub fn num_channels(&self) -> usize {
        self.joints.iter().map(|j| j.channels.len()).sum()
    }

    /// Frames per second (`1 / frame_time`).
    pub fn fps(&self) -> f32 {
        1.0 / self.frame_time
    }

    /// Index of the joint called `name` (exact match).
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The channel values of one frame. Panics if `frame >= self.frames`.
    pub fn frame(&self, frame: usize) -> &[f32] {
        assert!(frame < self.frames, "frame {frame} out of range ({} frames)", self.frames);
        let n = self.num_channels();
        &self.data[frame * n..(frame + 1) * n]
    }

    /// Local rotation and translation of every joint at `frame` (translations in the file's unit).
    /// Panics if `frame >= self.frames`.
    pub fn local_transforms(&self, frame: usize) -> (Vec<Quat>, Vec<Vec3>) {
        let values = self.frame(frame);
        let mut rots = Vec::with_capacity(self.joints.len());
        let mut trans = Vec::with_capacity(self.joints.len());
        let mut k = 0;
        for j in &self.joints {
            let mut q = Quat::IDENTITY;
            let mut t = j.offset;
            for c in &j.channels {
                let v = values[k];
                k += 1;
                if c.is_rotation() {
                    let mut axis = [0.0; 3];
                    axis[c.axis()] = 1.0;
                    q = q.mul(Quat::from_axis_angle(axis, v.to_radians()));
                } else {
                    t[c.axis()] = v;
                }
            }
            rots.push(q);
            trans.push(t);
        }
        (rots, trans)
    }

    /// Local rotation of every joint at `frame`: the product of its rotation channels in order.
    pub fn local_rotations(&self, frame: usize) -> Vec<Quat> {
        self.local_transforms(frame).0
    }

    /// Global position of every joint at `frame`, in the file's unit and axes.
    pub fn global_positions(&self, frame: usize) -> Vec<Vec3> {
        let (r, t) = self.local_transforms(frame);
        self.forward_kinematics(&r, &t)
    }

    /// Global positions from given local rotations and translations (one per joint).
    pub fn forward_kinematics(&self, local_rot: &[Quat], local_trans: &[Vec3]) -> Vec<Vec3> {
        let n = self.joints.len();
        let mut grot: Vec<Quat> = Vec::with_capacity(n);
        let mut gpos: Vec<Vec3> = Vec::with_capacity(n);
        for (i, j) in self.joints.iter().enumerate() {
            match j.parent {
                None => {
                    grot.push(local_rot[i]);
                    gpos.push(local_trans[i]);
                }
                Some(p) => {
                    gpos.push(add(gpos[p], grot[p].rotate(local_trans[i])));
                    grot.push(grot[p].mul(local_rot[i]));
                }
            }
        }
        gpos
    }

    /// Global positions at fractional source frame `(i0, i1, w)`: local rotations slerped and
    /// local translations (hence the root trajectory) lerped between the two frames, then FK.
    pub fn interpolated_positions(&self, i0: usize, i1: usize, w: f32) -> Vec<Vec3> {
        let (r0, t0) = self.local_transforms(i0);
        if i0 == i1 || w <= 0.0 {
            return self.forward_kinematics(&r0, &t0);
        }
        let (r1, t1) = self.local_transforms(i1);
        let r: Vec<Quat> = r0.iter().zip(&r1).map(|(a, b)| a.slerp(*b, w)).collect();
        let t: Vec<Vec3> = t0.iter().zip(&t1).map(|(a, b)| lerp(*a, *b, w)).collect();
        self.forward_kinematics(&r, &t)
    }
}

/// Source frame rate used for resampling: `1 / frame_time`, snapped to the nearest whole
/// number when within 0.01 fps of it (files write `0.0333333` for 30 fps).
pub fn snapped_fps(frame_time: f32) -> f32 {
    let fps = 1.0 / frame_time as f64;
    let r = fps.round();
    if r >= 1.0 && (fps - r).abs() < 0.01 {
        r as f32
    } else {
        fps as f32
    }
}

impl Bvh {
    /// The hierarchy as a source skeleton for [`crate::retarget::map_skeleton`].
    pub fn source_skeleton(&self) -> SourceSkeleton {
        SourceSkeleton {
            names: self.joints.iter().map(|j| j.name.clone()).collect(),
            parents: self.joints.iter().map(|j| j.parent).collect(),
        }
    }

    /// The hierarchy with every End Site as a pseudo-joint after the joints (named
    /// `End Site of NAME`, child of its joint), and the flags telling which entries are End Sites,
    /// for [`crate::retarget::map_skeleton_frames`]. Positions in this layout come from
    /// [`Bvh::forward_kinematics_with_end_sites`].
    pub fn source_skeleton_with_end_sites(&self) -> (SourceSkeleton, Vec<bool>) {
        let mut skel = self.source_skeleton();
        let mut flags = vec![false; self.joints.len()];
        for (i, j) in self.joints.iter().enumerate() {
            if j.end_site.is_some() {
                skel.names.push(format!("End Site of {}", j.name));
                skel.parents.push(Some(i));
                flags.push(true);
            }
        }
        (skel, flags)
    }

    /// [`Bvh::forward_kinematics`] followed by the global position of every End Site (in joint
    /// order), the layout of [`Bvh::source_skeleton_with_end_sites`].
    pub fn forward_kinematics_with_end_sites(&self, local_rot: &[Quat], local_trans: &[Vec3]) -> Vec<Vec3> {
        let n = self.joints.len();
        let mut grot: Vec<Quat> = Vec::with_capacity(n);
        let mut gpos: Vec<Vec3> = Vec::with_capacity(n + n / 4);
        for (i, j) in self.joints.iter().enumerate() {
            match j.parent {
                None => {
                    grot.push(local_rot[i]);
                    gpos.push(local_trans[i]);
                }
                Some(p) => {
                    gpos.push(add(gpos[p], grot[p].rotate(local_trans[i])));
                    grot.push(grot[p].mul(local_rot[i]));
                }
            }
        }
        for (i, j) in self.joints.iter().enumerate() {
            if let Some(site) = j.end_site {
                gpos.push(add(gpos[i], grot[i].rotate(site)));
            }
        }
        gpos
    }

    /// Global positions of joints and End Sites at `frame` (see
    /// [`Bvh::forward_kinematics_with_end_sites`]). Panics if `frame >= self.frames`.
    pub fn positions_with_end_sites(&self, frame: usize) -> Vec<Vec3> {
        let (r, t) = self.local_transforms(frame);
        self.forward_kinematics_with_end_sites(&r, &t)
    }

    /// [`Bvh::interpolated_positions`] with the End Sites appended.
    pub fn interpolated_positions_with_end_sites(&self, i0: usize, i1: usize, w: f32) -> Vec<Vec3> {
        let (r0, t0) = self.local_transforms(i0);
        if i0 == i1 || w <= 0.0 {
            return self.forward_kinematics_with_end_sites(&r0, &t0);
        }
        let (r1, t1) = self.local_transforms(i1);
        let r: Vec<Quat> = r0.iter().zip(&r1).map(|(a, b)| a.slerp(*b, w)).collect();
        let t: Vec<Vec3> = t0.iter().zip(&t1).map(|(a, b)| lerp(*a, *b, w)).collect();
        self.forward_kinematics_with_end_sites(&r, &t)
    }

    /// Whether every rotation channel of `frame` is zero (within 0.001°): the rig's rest pose,
    /// its OFFSETs alone. Panics if `frame >= self.frames`.
    pub fn is_rest_frame(&self, frame: usize) -> bool {
        let values = self.frame(frame);
        let mut k = 0;
        for j in &self.joints {
            for c in &j.channels {
                if c.is_rotation() && values[k].abs() > 1e-3 {
                    return false;
                }
                k += 1;
            }
        }
        true
    }
}

/// What to do with a BVH file's frame 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FirstFrame {
    /// Skip it only when it is clearly a reference frame: the rig's rest pose (every rotation
    /// channel zero, the root's included) that does not continue into frame 1 (see
    /// [`first_frame_check`]). Every other frame 0 is kept, T-pose or not.
    #[default]
    Auto,
    /// Always keep it.
    Keep,
    /// Always skip it (a file known to start with a reference pose).
    Skip,
}

/// What [`first_frame_check`] found about frame 0.
#[derive(Clone, Debug, PartialEq)]
pub struct FirstFrameCheck {
    /// Every rotation channel of frame 0 is zero.
    pub rest_pose: bool,
    /// How far frame 0 lies from the path of frames 1 and 2 extrapolated back
    /// (`|P0 − (2·P1 − P2)|`, largest over the joints, positions relative to the root), source
    /// units: small for a frame of the motion, large for a pose that does not belong to it.
    pub jump: f32,
    /// The same measure for the later frames (`|Pk − (2·Pk+1 − Pk+2)|`, k = 1 … 29), largest.
    pub later_max_step: f32,
    /// Size of the figure in frame 1 (largest joint distance from the root), source units.
    pub size: f32,
    /// Frame 0 does not continue into frame 1: `jump > 4 × later_max_step` and `jump > 5 %` of
    /// the figure's size.
    pub discontinuous: bool,
}

impl FirstFrameCheck {
    /// A reference frame to skip automatically.
    pub fn is_reference(&self) -> bool {
        self.rest_pose && self.discontinuous
    }
}

/// Checks frame 0 for a reference (rest) pose that does not belong to the motion. `None` for
/// files of fewer than 3 frames (too short to tell continuity).
pub fn first_frame_check(bvh: &Bvh) -> Option<FirstFrameCheck> {
    if bvh.frames < 3 {
        return None;
    }
    use crate::quat::{norm, sub};
    let last = bvh.frames.min(32);
    let rel: Vec<Vec<Vec3>> = (0..last)
        .map(|f| {
            let g = bvh.global_positions(f);
            let r = g[0];
            g.iter().map(|p| sub(*p, r)).collect()
        })
        .collect();
    // Departure of frame k from the path of frames k+1, k+2 extrapolated back.
    let departure = |k: usize| {
        (0..rel[k].len())
            .map(|j| {
                let pred = sub(crate::quat::scale(rel[k + 1][j], 2.0), rel[k + 2][j]);
                norm(sub(rel[k][j], pred))
            })
            .fold(0.0f32, f32::max)
    };
    let jump = departure(0);
    let later_max_step = (1..last.saturating_sub(2)).map(departure).fold(0.0f32, f32::max);
    let size = rel[1].iter().map(|p| norm(*p)).fold(0.0f32, f32::max);
    let discontinuous = jump > 4.0 * later_max_step && jump > 0.05 * size;
    Some(FirstFrameCheck { rest_pose: bvh.is_rest_frame(0), jump, later_max_step, size, discontinuous })
}

/// Imports a BVH file as a 22-joint motion at 20 fps (metres, Y up).
pub fn import_bvh(text: &str) -> Result<JointMotion> {
    Ok(import_bvh_with_report(text)?.0)
}

/// [`import_bvh`], also returning what the rig mapping decided.
pub fn import_bvh_with_report(text: &str) -> Result<(JointMotion, MappingReport)> {
    let bvh = parse_bvh(text)?;
    let (m, map) = bvh_to_motion(&bvh)?;
    Ok((m, map.report()))
}

/// A parsed BVH as a 22-joint motion at 20 fps, frame 0 handled by [`FirstFrame::Auto`]: see
/// [`bvh_to_motion_with`].
pub fn bvh_to_motion(bvh: &Bvh) -> Result<(JointMotion, RigMap)> {
    bvh_to_motion_with(bvh, FirstFrame::Auto)
}

/// A parsed BVH as a 22-joint motion at 20 fps: frame 0 is kept or skipped as `first` says; the
/// skeleton (End Sites included, a foot's End Site being its toe where the rig has none) is
/// mapped with the geometry of the first kept frame whose pose is an upright humanoid (frames at
/// a quarter, half and three quarters of the clip are the next candidates: the all-zero pose of
/// a rig with bone-local rest axes is not one); local rotations are slerped and local
/// translations lerped to the 20 fps sample times, then forward kinematics gives global
/// positions, which the mapping turns into our 22 joints. Root translation on several joints
/// (Bandai-Namco's `joint_Root` and `Hips`) composes through the hierarchy. The report says what
/// was done with frame 0 and which frame decided the geometry.
pub fn bvh_to_motion_with(bvh: &Bvh, first: FirstFrame) -> Result<(JointMotion, RigMap)> {
    if bvh.frames == 0 {
        return Err(MotionError::TooShort { frames: 0, min: 1 });
    }
    let check = first_frame_check(bvh);
    let skip = match first {
        FirstFrame::Keep => false,
        FirstFrame::Skip => bvh.frames > 1,
        FirstFrame::Auto => check.as_ref().is_some_and(|c| c.is_reference()),
    };
    let start = usize::from(skip);
    let (skel, end_sites) = bvh.source_skeleton_with_end_sites();
    let n = bvh.frames;
    let mut cand: Vec<usize> =
        vec![start, start + (n - start) / 4, start + (n - start) / 2, start + 3 * (n - start) / 4];
    cand.dedup();
    cand.retain(|&f| f < n);
    let frames: Vec<Vec<Vec3>> = cand.iter().map(|&f| bvh.positions_with_end_sites(f)).collect();
    let refs: Vec<(usize, &[Vec3])> = cand.iter().zip(&frames).map(|(&f, p)| (f, p.as_slice())).collect();
    let mut map = map_skeleton_frames(&skel, &end_sites, &refs)?;
    let tpose_like = map.report().skip_first_frame && map.report().geometry_frame == 0;
    let note = match (first, &check) {
        (FirstFrame::Skip, _) if skip => "skipped (asked for)".to_string(),
        (FirstFrame::Skip, _) => "kept: the file has a single frame".to_string(),
        (FirstFrame::Keep, _) => "kept (asked for)".to_string(),
        (FirstFrame::Auto, None) => "kept (fewer than 3 frames: continuity cannot be told)".to_string(),
        (FirstFrame::Auto, Some(c)) if skip => format!(
            "skipped: a reference frame (every rotation channel zero, the rig's rest pose) that does not continue into frame 1 ({:.3} units off the path of frames 1-2, later frames at most {:.3})",
            c.jump, c.later_max_step
        ),
        (FirstFrame::Auto, Some(c)) if c.rest_pose => format!(
            "kept: every rotation channel is zero (the rig's rest pose) but it continues into frame 1 ({:.3} units off the path of frames 1-2, later frames up to {:.3})",
            c.jump, c.later_max_step
        ),
        (FirstFrame::Auto, Some(_)) if tpose_like => {
            "kept: looks like a T-pose (arms horizontal) but is a motion frame, not the rig's rest pose (skip it explicitly if it is a reference)".to_string()
        }
        (FirstFrame::Auto, Some(_)) => "kept (a motion frame)".to_string(),
    };
    map.set_first_frame(skip, note);
    let src_fps = snapped_fps(bvh.frame_time);
    if resampled_len(bvh.frames - start, src_fps, FPS).is_none() {
        return Err(MotionError::invalid(
            FORMAT,
            format!(
                "frame time {} s ({src_fps} fps): resampling to {FPS} fps would up-sample more than {MAX_UPSAMPLE}×",
                bvh.frame_time
            ),
        ));
    }
    let plan = resample_times(bvh.frames - start, src_fps, FPS);
    let mut poses = Vec::with_capacity(plan.len());
    for (k, &(i0, i1, w)) in plan.iter().enumerate() {
        let global = bvh.interpolated_positions_with_end_sites(start + i0, start + i1, w);
        let pose = map.try_apply(&global)?;
        if pose.iter().flatten().any(|v| !v.is_finite()) {
            return Err(MotionError::invalid(
                FORMAT,
                format!("joint positions overflow at output frame {k} (source frame {})", start + i0),
            ));
        }
        poses.push(pose);
    }
    Ok((JointMotion::new(FPS, poses), map))
}
