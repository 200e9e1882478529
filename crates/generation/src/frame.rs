//! Where a motion's canonical frame lies in the frame it was drawn in (paths drawn over an
//! imported motion, and the result placed back there).

use motion::features;
use motion::Pose;

/// Where a motion's canonical frame (features: first pelvis above the origin, facing +Z, root
/// track scaled to the reference skeleton) lies on the floor of the motion's own frame: a yaw,
/// a root-track scale and the first pelvis position. Maps drawn path points into the canonical
/// frame and generated poses back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackFrame {
    /// First pelvis (x, z) in the motion's frame.
    origin: (f32, f32),
    /// Yaw as a unit complex number `cos + i·sin` acting on `x + i·z` (motion → canonical).
    rot: (f32, f32),
    /// Root-track scale (motion → canonical).
    scale: f32,
}

impl TrackFrame {
    /// The frame of `poses` given their canonical positions (`features::process`).
    pub fn between(poses: &[Pose], canonical: &[Pose]) -> TrackFrame {
        let dir = |p: &Pose| features::facing_direction(p).map(|d| (d[0], d[2]));
        let rot = match (poses.first().and_then(dir), canonical.first().and_then(dir)) {
            // rot = f_canonical / f_motion (both unit).
            (Some((a, b)), Some((c, d))) => (c * a + d * b, d * a - c * b),
            _ => (1.0, 0.0),
        };
        let origin = poses.first().map(|p| (p[0][0], p[0][2])).unwrap_or((0.0, 0.0));
        let mut t = TrackFrame { origin, rot, scale: 1.0 };
        // Least-squares root-track scale of the rotated track onto the canonical one.
        let (mut uu, mut ug) = (0f64, 0f64);
        for (p, g) in poses.iter().zip(canonical) {
            let (ux, uz) = t.to_canonical(p[0][0], p[0][2]);
            uu += (ux * ux + uz * uz) as f64;
            ug += (ux * g[0][0] + uz * g[0][2]) as f64;
        }
        if uu > 1e-2 && ug > 0.0 {
            t.scale = ((ug / uu) as f32).clamp(0.5, 2.0);
        }
        t
    }

    /// The frame that only moves the canonical origin to `(x, z)`: a pelvis path drawn for a new
    /// motion starting there is generated from the origin and placed back where it was drawn.
    pub fn translation(x: f32, z: f32) -> TrackFrame {
        TrackFrame { origin: (x, z), rot: (1.0, 0.0), scale: 1.0 }
    }

    /// The same frame with the canonical origin at `(x, z)` of the motion's frame: a path edit
    /// whose path starts there moves the whole motion to start there.
    pub fn starting_at(&self, x: f32, z: f32) -> TrackFrame {
        TrackFrame { origin: (x, z), ..*self }
    }

    /// A floor point of the motion's frame in the canonical frame.
    pub fn to_canonical(&self, x: f32, z: f32) -> (f32, f32) {
        let (dx, dz) = (x - self.origin.0, z - self.origin.1);
        let (c, s) = self.rot;
        (self.scale * (c * dx - s * dz), self.scale * (s * dx + c * dz))
    }

    /// A floor point of a joint other than the pelvis in the canonical frame, such that
    /// [`Self::place`] puts it back where it was drawn when the pelvis of that frame is at
    /// `root` (canonical x, z): the root track is scaled, the body is not. Exact for a scale of
    /// one; otherwise off by the pelvis's move times `1 − 1/scale`, so a generation resolves it
    /// against each estimate's pelvis.
    pub fn joint_to_canonical(&self, x: f32, z: f32, root: (f32, f32)) -> (f32, f32) {
        let (cx, cz) = self.to_canonical(x, z);
        let k = 1.0 - 1.0 / self.scale;
        (cx / self.scale + root.0 * k, cz / self.scale + root.1 * k)
    }

    /// A canonical floor point in the motion's frame.
    pub fn from_canonical(&self, x: f32, z: f32) -> (f32, f32) {
        let (x, z) = (x / self.scale, z / self.scale);
        let (c, s) = self.rot;
        (self.origin.0 + c * x + s * z, self.origin.1 - s * x + c * z)
    }

    /// Moves a canonical pose into the motion's frame: the pelvis by [`Self::from_canonical`],
    /// the other joints rigidly with it (rotated, not scaled); heights are kept.
    pub fn place(&self, p: &mut Pose) {
        let root = p[0];
        let (rx, rz) = self.from_canonical(root[0], root[2]);
        let (c, s) = self.rot;
        for v in p.iter_mut() {
            let (dx, dz) = (v[0] - root[0], v[2] - root[2]);
            v[0] = rx + c * dx + s * dz;
            v[2] = rz - s * dx + c * dz;
        }
    }
}
