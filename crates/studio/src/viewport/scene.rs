//! What the viewport draws, as plain numbers: the orbit camera's matrices, the capsules of the
//! target figure, the translucent source figure, condition markers (sketched trajectory,
//! pinned keyframes) and the bone segments whose projection darkens the floor (soft shadow).
//! No GPU here, so all of it is tested natively.

use motion::{Pose, NUM_JOINTS};

/// The bones drawn as capsules: joint chains of the 22-joint skeleton (pelvis → legs, spine →
/// head, upper spine → arms).
pub const CHAINS: [&[usize]; 5] =
    [&[0, 2, 5, 8, 11], &[0, 1, 4, 7, 10], &[0, 3, 6, 9, 12, 15], &[9, 14, 17, 19, 21], &[9, 13, 16, 18, 20]];

/// Vertical field of view (radians), the same as the Canvas-2D fallback's projection in `web/app.js`.
pub const FOV_Y: f32 = 0.9;
/// Most capsules in one frame (figures, ghosts, markers); the instance buffer has this size.
pub const MAX_CAPSULES: usize = 1024;
/// Bone segments that cast the floor shadow (the target figure's, then the source's).
pub const MAX_SHADOW_SEGMENTS: usize = 48;
/// Keyframe ghosts drawn at most (the rest get their floor marker only).
pub const MAX_GHOSTS: usize = 6;

pub type Mat4 = [[f32; 4]; 4]; // column-major: m[column][row]

pub const TARGET_COLOR: [f32; 4] = [0.80, 0.16, 0.14, 1.0];
pub const TARGET_LEFT_COLOR: [f32; 4] = [0.62, 0.10, 0.10, 1.0];
pub const SOURCE_COLOR: [f32; 4] = [0.10, 0.36, 0.80, 0.35];
pub const GHOST_COLOR: [f32; 4] = [0.15, 0.62, 0.30, 0.30];
pub const PATH_COLOR: [f32; 4] = [0.95, 0.45, 0.0, 1.0];
pub const KEYFRAME_MARK_COLOR: [f32; 4] = [0.10, 0.55, 0.25, 1.0];
pub const TRAIL_COLOR: [f32; 4] = [0.55, 0.20, 0.20, 0.45];

/// One capsule instance: the segment `a`–`b` swept by a sphere of `radius` (a sphere when
/// `a == b`). 48 bytes, the instance vertex layout of `shaders/viewport.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Capsule {
    pub a: [f32; 3],
    pub radius: f32,
    pub b: [f32; 3],
    pub _pad: f32,
    pub color: [f32; 4],
}

impl Capsule {
    pub fn new(a: [f32; 3], b: [f32; 3], radius: f32, color: [f32; 4]) -> Capsule {
        Capsule { a, radius, b, _pad: 0.0, color }
    }
    pub fn translucent(&self) -> bool {
        self.color[3] < 0.999
    }
}

/// The per-frame uniforms of `shaders/viewport.wgsl` (`Globals`, 16-byte aligned fields).
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Globals {
    pub view_proj: Mat4,
    /// xyz: camera position.
    pub eye: [f32; 4],
    /// xyz: direction towards the light (unit).
    pub light: [f32; 4],
    /// x, z: floor centre; y: floor half size (m); w: number of shadow segments.
    pub floor: [f32; 4],
    /// x: 1 when the target is an sRGB format (the shader then linearises its colours).
    pub misc: [f32; 4],
    /// Per segment two vec4: (a.xyz, radius), (b.xyz, strength).
    pub shadow: [[f32; 4]; 2 * MAX_SHADOW_SEGMENTS],
}

/// The orbit camera: it looks at `target` from `dist` metres, `yaw` around +Y (0 looks along
/// −Z), `pitch` above the floor.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Camera {
    pub yaw: f32,
    pub pitch: f32,
    pub dist: f32,
    pub target: [f32; 3],
}

impl Default for Camera {
    fn default() -> Self {
        Camera { yaw: 0.6, pitch: 0.35, dist: 5.0, target: [0.0, 0.9, 0.0] }
    }
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn normalize(a: [f32; 3]) -> [f32; 3] {
    let l = dot(a, a).sqrt().max(1e-12);
    [a[0] / l, a[1] / l, a[2] / l]
}

pub fn mat_mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut m = [[0.0; 4]; 4];
    for (c, col) in m.iter_mut().enumerate() {
        for (r, v) in col.iter_mut().enumerate() {
            *v = (0..4).map(|k| a[k][r] * b[c][k]).sum();
        }
    }
    m
}

/// `m · (p, 1)` → clip coordinates.
pub fn transform(m: &Mat4, p: [f32; 3]) -> [f32; 4] {
    std::array::from_fn(|r| m[0][r] * p[0] + m[1][r] * p[1] + m[2][r] * p[2] + m[3][r])
}

impl Camera {
    /// Clamps pitch, distance and the angles to what the controls allow (and to finite values).
    pub fn clamped(mut self) -> Camera {
        let d = Camera::default();
        if !self.yaw.is_finite() {
            self.yaw = d.yaw;
        }
        self.pitch = if self.pitch.is_finite() { self.pitch.clamp(0.02, 1.5) } else { d.pitch };
        self.dist = if self.dist.is_finite() { self.dist.clamp(0.5, 60.0) } else { d.dist };
        if !self.target.iter().all(|v| v.is_finite()) {
            self.target = d.target;
        }
        self
    }

    pub fn eye(&self) -> [f32; 3] {
        let (cp, sp, cy, sy) = (self.pitch.cos(), self.pitch.sin(), self.yaw.cos(), self.yaw.sin());
        let t = self.target;
        [t[0] + self.dist * cp * sy, t[1] + self.dist * sp, t[2] + self.dist * cp * cy]
    }

    /// Right-handed look-at view matrix (camera looks along −Z in view space).
    pub fn view(&self) -> Mat4 {
        let eye = self.eye();
        let f = normalize(sub(self.target, eye));
        let s = normalize(cross(f, [0.0, 1.0, 0.0]));
        let u = cross(s, f);
        [
            [s[0], u[0], -f[0], 0.0],
            [s[1], u[1], -f[1], 0.0],
            [s[2], u[2], -f[2], 0.0],
            [-dot(s, eye), -dot(u, eye), dot(f, eye), 1.0],
        ]
    }

    /// Perspective projection to wgpu's clip space (depth 0..1).
    pub fn proj(aspect: f32) -> Mat4 {
        let (near, far) = (0.05f32, 200.0f32);
        let f = 1.0 / (FOV_Y / 2.0).tan();
        let a = aspect.max(1e-3);
        [
            [f / a, 0.0, 0.0, 0.0],
            [0.0, f, 0.0, 0.0],
            [0.0, 0.0, far / (near - far), -1.0],
            [0.0, 0.0, near * far / (near - far), 0.0],
        ]
    }

    pub fn view_proj(&self, aspect: f32) -> Mat4 {
        mat_mul(&Camera::proj(aspect), &self.view())
    }

    /// Pixel coordinates (origin top left) of a world point, or `None` behind the camera.
    pub fn to_pixels(&self, p: [f32; 3], width: u32, height: u32) -> Option<[f32; 2]> {
        let c = transform(&self.view_proj(width as f32 / height as f32), p);
        if c[3] <= 1e-6 {
            return None;
        }
        Some([(c[0] / c[3] * 0.5 + 0.5) * width as f32, (0.5 - c[1] / c[3] * 0.5) * height as f32])
    }
}

/// The motions and conditions on screen. Poses are in metres, Y up (the motion core's frame).
#[derive(Clone, Debug, Default)]
pub struct Scene {
    pub target: Vec<Pose>,
    /// Shown translucent (the source of an edit, or an imported clip).
    pub source: Vec<Pose>,
    /// Sketched pelvis path on the floor, (x, z) per point.
    pub path: Vec<[f32; 2]>,
    /// Frames of the target pinned as keyframe conditions.
    pub keyframes: Vec<usize>,
}

/// Everything one frame draws.
#[derive(Clone, Debug, Default)]
pub struct FrameContent {
    pub opaque: Vec<Capsule>,
    pub translucent: Vec<Capsule>,
    /// (a, radius), (b, strength) per segment.
    pub shadow: Vec<[[f32; 4]; 2]>,
}

fn radius_of(j0: usize, j1: usize) -> f32 {
    match (j0, j1) {
        (0, 1) | (0, 2) => 0.06,             // pelvis to hips
        (0, 3) | (3, 6) | (6, 9) => 0.085,   // spine
        (9, 12) | (9, 13) | (9, 14) => 0.06, // upper chest to neck and collars
        (12, 15) => 0.045,                   // neck
        (1, 4) | (2, 5) => 0.06,             // thighs
        (4, 7) | (5, 8) => 0.05,             // shins
        (16, 18) | (17, 19) => 0.045,        // upper arms
        _ => 0.038,                          // forearms, feet, collars to shoulders
    }
}

/// Joints on the figure's left side (their bones get the darker shade).
const LEFT: [usize; 8] = [1, 4, 7, 10, 13, 16, 18, 20];

/// Capsules of one pose: bones, a head sphere, hand and foot end spheres.
pub fn figure(p: &Pose, color: [f32; 4], left_color: [f32; 4], out: &mut Vec<Capsule>) {
    for ch in CHAINS {
        for w in ch.windows(2) {
            let c = if LEFT.contains(&w[1]) { left_color } else { color };
            out.push(Capsule::new(p[w[0]], p[w[1]], radius_of(w[0], w[1]), c));
        }
    }
    let (neck, head) = (p[12], p[15]);
    let up = normalize(sub(head, neck));
    let centre = [head[0] + 0.05 * up[0], head[1] + 0.05 * up[1], head[2] + 0.05 * up[2]];
    out.push(Capsule::new(centre, centre, 0.105, color));
    for j in [20, 21] {
        out.push(Capsule::new(p[j], p[j], 0.05, if j == 20 { left_color } else { color }));
    }
}

fn shadow_of(p: &Pose, strength: f32, out: &mut Vec<[[f32; 4]; 2]>) {
    for ch in CHAINS {
        for w in ch.windows(2) {
            if out.len() >= MAX_SHADOW_SEGMENTS {
                return;
            }
            let (a, b) = (p[w[0]], p[w[1]]);
            out.push([[a[0], a[1], a[2], radius_of(w[0], w[1])], [b[0], b[1], b[2], strength]]);
        }
    }
}

impl Scene {
    /// Everything drawn at `frame` of the target (clamped; the source is shown at the same
    /// frame, clamped to its own length).
    pub fn frame(&self, frame: usize) -> FrameContent {
        let mut c = FrameContent::default();
        // Sketched trajectory: a thin orange line on the floor with a dot per tenth of it.
        let lift = 0.012;
        for w in self.path.windows(2) {
            c.opaque.push(Capsule::new([w[0][0], lift, w[0][1]], [w[1][0], lift, w[1][1]], 0.018, PATH_COLOR));
        }
        let step = (self.path.len() / 10).max(1);
        for (i, q) in self.path.iter().enumerate() {
            if i % step == 0 || i + 1 == self.path.len() {
                c.opaque.push(Capsule::new([q[0], lift, q[1]], [q[0], lift, q[1]], 0.04, PATH_COLOR));
            }
        }
        if !self.target.is_empty() {
            let n = self.target.len();
            let f = frame.min(n - 1);
            figure(&self.target[f], TARGET_COLOR, TARGET_LEFT_COLOR, &mut c.opaque);
            shadow_of(&self.target[f], 0.55, &mut c.shadow);
            // The target's pelvis trail on the floor (every 4th frame).
            let trail: Vec<[f32; 3]> = self
                .target
                .iter()
                .step_by(4)
                .chain(std::iter::once(&self.target[n - 1]))
                .map(|p| [p[0][0], 0.006, p[0][2]])
                .collect();
            for w in trail.windows(2) {
                c.translucent.push(Capsule::new(w[0], w[1], 0.01, TRAIL_COLOR));
            }
            // Keyframe conditions: a floor marker under each pinned pelvis, a ghost of the pose.
            for (k, &kf) in self.keyframes.iter().filter(|&&k| k < n).enumerate() {
                let p = self.target[kf][0];
                c.opaque.push(Capsule::new(
                    [p[0] - 0.09, 0.014, p[2]],
                    [p[0] + 0.09, 0.014, p[2]],
                    0.03,
                    KEYFRAME_MARK_COLOR,
                ));
                c.opaque.push(Capsule::new(
                    [p[0], 0.014, p[2] - 0.09],
                    [p[0], 0.014, p[2] + 0.09],
                    0.03,
                    KEYFRAME_MARK_COLOR,
                ));
                if k < MAX_GHOSTS && kf != f {
                    figure(&self.target[kf], GHOST_COLOR, GHOST_COLOR, &mut c.translucent);
                }
            }
        }
        if !self.source.is_empty() {
            let s = &self.source[frame.min(self.source.len() - 1)];
            figure(s, SOURCE_COLOR, SOURCE_COLOR, &mut c.translucent);
            shadow_of(s, 0.2, &mut c.shadow);
        }
        c.opaque.truncate(MAX_CAPSULES);
        c.translucent.truncate(MAX_CAPSULES - c.opaque.len());
        c
    }

    /// The uniforms for a frame drawn by `camera` into a `width × height` target.
    pub fn globals(camera: &Camera, content: &FrameContent, width: u32, height: u32, srgb_target: bool) -> Globals {
        let mut shadow = [[0.0; 4]; 2 * MAX_SHADOW_SEGMENTS];
        for (i, s) in content.shadow.iter().take(MAX_SHADOW_SEGMENTS).enumerate() {
            shadow[2 * i] = s[0];
            shadow[2 * i + 1] = s[1];
        }
        let t = camera.target;
        Globals {
            view_proj: camera.view_proj(width as f32 / height.max(1) as f32),
            eye: {
                let e = camera.eye();
                [e[0], e[1], e[2], 1.0]
            },
            light: {
                let l = normalize([0.35, 1.0, 0.45]);
                [l[0], l[1], l[2], 0.0]
            },
            floor: [t[0], 12.0, t[2], content.shadow.len().min(MAX_SHADOW_SEGMENTS) as f32],
            misc: [if srgb_target { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0],
            shadow,
        }
    }
}

/// Poses from a flat `frames × 22 × 3` array (values that are not finite become 0; a trailing
/// partial frame is dropped).
pub fn poses_from_flat(v: &[f32]) -> Vec<Pose> {
    let per = NUM_JOINTS * 3;
    v.chunks_exact(per)
        .map(|f| {
            std::array::from_fn(|j| std::array::from_fn(|k| if f[3 * j + k].is_finite() { f[3 * j + k] } else { 0.0 }))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standing() -> Pose {
        let mut p = [[0.0f32; 3]; NUM_JOINTS];
        let ys = [
            0.95, 0.9, 0.9, 1.05, 0.5, 0.5, 1.2, 0.1, 0.1, 1.35, 0.03, 0.03, 1.5, 1.42, 1.42, 1.62, 1.4, 1.4, 1.15,
            1.15, 0.9, 0.9,
        ];
        for (j, y) in ys.iter().enumerate() {
            let x = if LEFT.contains(&j) {
                0.15
            } else if [2, 5, 8, 11, 14, 17, 19, 21].contains(&j) {
                -0.15
            } else {
                0.0
            };
            p[j] = [x, *y, 0.0];
        }
        p
    }

    #[test]
    fn camera_looks_at_its_target_and_matches_the_2d_projection() {
        let cam = Camera { yaw: 0.6, pitch: 0.35, dist: 5.0, target: [1.0, 0.9, -2.0] };
        let px = cam.to_pixels(cam.target, 900, 560).unwrap();
        assert!((px[0] - 450.0).abs() < 1e-3 && (px[1] - 280.0).abs() < 1e-3, "{px:?}");
        // A point one metre above the target appears above the centre, by fpx / dist pixels
        // at most (the 2D fallback's fpx = h / (2 tan(FOV/2))).
        let up = cam.to_pixels([1.0, 1.9, -2.0], 900, 560).unwrap();
        let fpx = 560.0 / (2.0 * (FOV_Y / 2.0).tan());
        assert!(up[1] < 280.0 && 280.0 - up[1] <= fpx / 5.0 * 1.01 && 280.0 - up[1] > fpx / 5.0 * 0.85, "{up:?}");
        // Points behind the eye are not projected.
        let e = cam.eye();
        let behind = [2.0 * e[0] - cam.target[0], 2.0 * e[1] - cam.target[1], 2.0 * e[2] - cam.target[2]];
        assert!(cam.to_pixels(behind, 900, 560).is_none());
        // Depth: the target lies inside 0..1.
        let c = transform(&cam.view_proj(900.0 / 560.0), cam.target);
        let z = c[2] / c[3];
        assert!(z > 0.0 && z < 1.0, "{z}");
    }

    #[test]
    fn camera_clamps_bad_controls() {
        let c = Camera { yaw: f32::NAN, pitch: 9.0, dist: -3.0, target: [f32::INFINITY, 0.0, 0.0] }.clamped();
        assert_eq!(c.yaw, Camera::default().yaw);
        assert_eq!(c.pitch, 1.5);
        assert_eq!(c.dist, 0.5);
        assert_eq!(c.target, Camera::default().target);
    }

    #[test]
    fn frame_has_figure_ghosts_markers_and_shadow() {
        let poses: Vec<Pose> = (0..30)
            .map(|f| {
                let mut p = standing();
                for q in p.iter_mut() {
                    q[2] += f as f32 * 0.05;
                }
                p
            })
            .collect();
        let scene = Scene {
            target: poses.clone(),
            source: poses[..10].to_vec(),
            path: vec![[0.0, 0.0], [0.5, 0.5], [1.0, 0.5]],
            keyframes: vec![0, 29, 400],
        };
        let c = scene.frame(12);
        // 21 bones + head + 2 hands on the target; 2 path segments + 3 dots; 2 crosses × 2 bars.
        assert_eq!(c.opaque.len(), 24 + 5 + 4);
        assert!(c.opaque.iter().all(|k| !k.translucent()));
        // The target figure is at frame 12: its pelvis bone starts at the frame's pelvis.
        assert!(c.opaque.iter().any(|k| k.a == poses[12][0] && k.color == TARGET_COLOR));
        // Translucent: the trail, two ghosts (frames 0 and 29; 400 is out of range) and the source
        // at its last frame (9, clamped).
        let ghosts = c.translucent.iter().filter(|k| k.color == GHOST_COLOR).count();
        assert_eq!(ghosts, 2 * 24);
        assert!(c.translucent.iter().any(|k| k.color == SOURCE_COLOR && k.a == poses[9][0]));
        assert!(c.translucent.iter().all(|k| k.translucent()));
        // Shadow: the target's 21 bones, then the source's.
        assert_eq!(c.shadow.len(), 42);
        let g = Scene::globals(&Camera::default(), &c, 900, 560, true);
        assert_eq!(g.floor[3], 42.0);
        assert_eq!(g.misc[0], 1.0);
        assert_eq!(std::mem::size_of::<Globals>(), 64 + 4 * 16 + 2 * MAX_SHADOW_SEGMENTS * 16);
    }

    #[test]
    fn empty_scene_draws_only_the_path() {
        let c = Scene::default().frame(5);
        assert!(c.opaque.is_empty() && c.translucent.is_empty() && c.shadow.is_empty());
        let c = Scene { path: vec![[0.0, 0.0]], ..Default::default() }.frame(0);
        assert_eq!(c.opaque.len(), 1);
    }

    #[test]
    fn flat_poses_drop_partial_frames_and_non_finite_values() {
        let mut v = vec![1.0f32; 66 * 2 + 5];
        v[4] = f32::NAN;
        let p = poses_from_flat(&v);
        assert_eq!(p.len(), 2);
        assert_eq!(p[0][1][1], 0.0);
        assert_eq!(p[1][21], [1.0, 1.0, 1.0]);
    }
}
