//! glTF 2.0 binary (.glb) export of a 22-joint motion: the skeleton as a skin, the motion as an
//! animation, and a mannequin mesh skinned to it, so Blender, Unity, Unreal or three.js play it
//! as it is.
//!
//! The written asset:
//! - nodes 0..21 are our joints (`pelvis` ... `right_wrist`, [`JOINT_NAMES`] order and names),
//!   each a child of its parent; their rest translations are the rig's offsets (metres, in the
//!   parent's frame) and their rest rotations the identity, so the rest pose is the BVH export's
//!   (legs and arms straight down, feet and head pointing +Z), standing on the ground at the
//!   origin; node 22 (`mannequin`) holds the mesh and the skin and is a root of the scene beside
//!   the pelvis;
//! - the skin `motionlab-22`: the 22 joint nodes in joint order, the pelvis as its skeleton, and
//!   inverse bind matrices of that rest pose;
//! - the mesh: a capsule per bone (a sphere for the head, short capsules for the hands), each
//!   rigidly skinned to the joint whose rotation moves that bone (the bone's parent joint), one
//!   grey material;
//! - one animation, `motion`: a rotation channel on every joint and a translation channel on the
//!   pelvis, LINEAR, keyed on every frame at `k / fps` seconds.
//!
//! The rotations are those of [`crate::rigid::fit_rigid`], the rotations the BVH export writes
//! ([`crate::io::bvh_export`]): the rig's offsets, the fitted local rotations and the pelvis
//! track. So the GLB and the BVH of one motion hold the same rigid motion, and forward kinematics
//! of the file's nodes gives the fitted joint positions (within float rounding). At 20 fps (the
//! motion's own rate) the keys are the fitted frames; resampled to 30 or 60 fps
//! ([`GlbOptions::fps`]) each key slerps the two nearest fitted frames' local rotations and lerps
//! their pelvis positions ([`crate::resample::resample_times`]), as the importers resample.
//!
//! Limits: at least one frame ([`MotionError::TooShort`] for an empty motion), at most
//! [`MAX_GLB_FRAMES`] written frames, after resampling ([`MotionError::TooLong`]); finite
//! positions and a finite positive frame rate ([`MotionError::Invalid`]).

use gltf_json as json;
use json::accessor::{ComponentType, GenericComponentType, Type};
use json::buffer::Target;
use json::validation::{Checked::Valid, USize64};
use json::{Index, Root};

use crate::error::{MotionError, Result};
use crate::quat::{add, cross, lerp, normalize, scale, sub, Quat, Vec3};
use crate::resample::{resample_times, resampled_len};
use crate::rigid::fit_rigid;
use crate::skeleton::{JOINT_NAMES, NUM_JOINTS, PARENTS};
use crate::{JointMotion, Pose};

const FORMAT: &str = "glTF";

/// The animation frame rates a GLB can be written at: the motion's own 20 fps, or resampled.
pub const GLB_FPS: [u32; 3] = [20, 30, 60];

/// The most animation frames one GLB holds (after resampling): ten minutes at 60 fps, 36 000
/// keys of 22 rotations and a translation, about 13 MB of animation data.
pub const MAX_GLB_FRAMES: usize = 36_000;

/// How a GLB is written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GlbOptions {
    /// Frame rate of the animation: `None` keeps the motion's own rate, `Some(fps)` with `fps`
    /// one of [`GLB_FPS`] resamples the fitted motion onto it.
    pub fps: Option<u32>,
}

/// The rigid motion a GLB holds: the rig and, per written frame, the local rotations and the
/// pelvis position.
#[derive(Clone, Debug, PartialEq)]
pub struct GlbAnimation {
    /// Frame rate of the keys.
    pub fps: f32,
    /// Rest offsets of the rig (metres, parent frame; index 0 unused): the joint nodes'
    /// translations.
    pub offsets: [Vec3; NUM_JOINTS],
    /// Per frame, the local rotations of the joints (`[0]` the pelvis's global rotation, the
    /// others relative to the parent): the rotation channels.
    pub local_rotations: Vec<[Quat; NUM_JOINTS]>,
    /// Per frame, the pelvis position (metres): the translation channel.
    pub root_positions: Vec<Vec3>,
}

impl GlbAnimation {
    /// The fitted motion `m` at the rate `options` asks for (see the module documentation), with
    /// the checks and limits of [`export_glb`].
    pub fn of(m: &JointMotion, options: &GlbOptions) -> Result<GlbAnimation> {
        let fps = check(m, options)?;
        let fit = fit_rigid(m);
        let roots: Vec<Vec3> = fit.motion.poses.iter().map(|p| p[0]).collect();
        let (mut locals, roots) = if fps == m.fps {
            (fit.local_rotations, roots)
        } else {
            let table = resample_times(m.len(), m.fps, fps);
            let locals = table
                .iter()
                .map(|&(i0, i1, w)| {
                    let (a, b) = (&fit.local_rotations[i0], &fit.local_rotations[i1]);
                    std::array::from_fn(|j| a[j].slerp(b[j], w).normalized())
                })
                .collect();
            let roots = table.iter().map(|&(i0, i1, w)| lerp(roots[i0], roots[i1], w)).collect();
            (locals, roots)
        };
        // Keep each joint's quaternions in one hemisphere from key to key, so that players
        // interpolating the keys without a shortest-arc test do not spin the long way round.
        for k in 1..locals.len() {
            let (done, rest) = locals.split_at_mut(k);
            for (q, p) in rest[0].iter_mut().zip(&done[k - 1]) {
                if q.dot(*p) < 0.0 {
                    *q = Quat::new(-q.w, -q.x, -q.y, -q.z);
                }
            }
        }
        Ok(GlbAnimation { fps, offsets: fit.offsets, local_rotations: locals, root_positions: roots })
    }

    /// Number of keys.
    pub fn len(&self) -> usize {
        self.local_rotations.len()
    }

    /// Whether there are no keys.
    pub fn is_empty(&self) -> bool {
        self.local_rotations.is_empty()
    }

    /// The joint positions of every key: forward kinematics of the rig, `P_j = P_parent +
    /// G_parent ⊗ offset_j` with `G_j = G_parent ⊗ local_j`, from the pelvis position.
    pub fn poses(&self) -> Vec<Pose> {
        self.local_rotations.iter().zip(&self.root_positions).map(|(l, r)| rig_pose(&self.offsets, l, *r)).collect()
    }
}

/// Forward kinematics of the rig (BVH sense, joints parent first as their indices are).
fn rig_pose(offsets: &[Vec3; NUM_JOINTS], local: &[Quat; NUM_JOINTS], root: Vec3) -> Pose {
    let mut g = [Quat::IDENTITY; NUM_JOINTS];
    let mut p: Pose = [[0.0; 3]; NUM_JOINTS];
    g[0] = local[0];
    p[0] = root;
    for j in 1..NUM_JOINTS {
        let par = PARENTS[j];
        g[j] = g[par].mul(local[j]);
        p[j] = add(p[par], g[par].rotate(offsets[j]));
    }
    p
}

/// The checks of [`export_glb`]; returns the output frame rate.
fn check(m: &JointMotion, options: &GlbOptions) -> Result<f32> {
    if m.is_empty() {
        return Err(MotionError::TooShort { frames: 0, min: 1 });
    }
    if !(m.fps.is_finite() && m.fps > 0.0) {
        return Err(MotionError::invalid(FORMAT, format!("the motion's frame rate must be positive, found {}", m.fps)));
    }
    let fps = match options.fps {
        None => m.fps,
        Some(f) if GLB_FPS.contains(&f) => f as f32,
        Some(f) => {
            return Err(MotionError::invalid(
                FORMAT,
                format!("frame rate {f} fps: a GLB is written at 20, 30 or 60 fps"),
            ))
        }
    };
    let frames = resampled_len(m.len(), m.fps, fps).ok_or_else(|| {
        MotionError::invalid(FORMAT, format!("cannot resample {} fps to {fps} fps (more than 16× up)", m.fps))
    })?;
    if frames > MAX_GLB_FRAMES {
        return Err(MotionError::TooLong { frames, max: MAX_GLB_FRAMES });
    }
    for (k, p) in m.poses.iter().enumerate() {
        if let Some(j) = p.iter().position(|v| v.iter().any(|x| !x.is_finite())) {
            return Err(MotionError::invalid(
                FORMAT,
                format!("frame {k}, joint {}: the position is not a finite number", JOINT_NAMES[j]),
            ));
        }
    }
    Ok(fps)
}

/// Writes `m` as a binary glTF 2.0 file (see the module documentation for what it holds).
pub fn export_glb(m: &JointMotion, options: &GlbOptions) -> Result<Vec<u8>> {
    let anim = GlbAnimation::of(m, options)?;
    let (root, bin) = Builder::new().build(&anim);
    let json = root.to_vec().map_err(|e| MotionError::invalid(FORMAT, format!("cannot write the JSON chunk: {e}")))?;
    glb(json, bin)
}

/// The GLB container: a 12-byte header, the JSON chunk (padded with spaces) and the BIN chunk
/// (padded with zeros), each chunk's length a multiple of 4.
fn glb(mut json: Vec<u8>, mut bin: Vec<u8>) -> Result<Vec<u8>> {
    const MAGIC: u32 = 0x4654_6C67; // "glTF"
    const JSON_CHUNK: u32 = 0x4E4F_534A; // "JSON"
    const BIN_CHUNK: u32 = 0x004E_4942; // "BIN\0"
    json.resize(json.len().next_multiple_of(4), b' ');
    bin.resize(bin.len().next_multiple_of(4), 0);
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let total32 = u32::try_from(total)
        .map_err(|_| MotionError::invalid(FORMAT, format!("{total} bytes: a GLB holds at most 4 GiB")))?;
    let mut out = Vec::with_capacity(total);
    for v in [MAGIC, 2, total32, json.len() as u32, JSON_CHUNK] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&json);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(&BIN_CHUNK.to_le_bytes());
    out.extend_from_slice(&bin);
    Ok(out)
}

/// The mannequin: per bone `(skinned to, from joint, to joint, radius in metres)`.
const BONES: [(usize, usize, usize, f32); 21] = [
    (0, 0, 1, 0.07),
    (0, 0, 2, 0.07),
    (0, 0, 3, 0.09),
    (1, 1, 4, 0.065),
    (2, 2, 5, 0.065),
    (3, 3, 6, 0.095),
    (4, 4, 7, 0.05),
    (5, 5, 8, 0.05),
    (6, 6, 9, 0.1),
    (7, 7, 10, 0.04),
    (8, 8, 11, 0.04),
    (9, 9, 12, 0.045),
    (9, 9, 13, 0.05),
    (9, 9, 14, 0.05),
    (12, 12, 15, 0.04),
    (13, 13, 16, 0.05),
    (14, 14, 17, 0.05),
    (16, 16, 18, 0.045),
    (17, 17, 19, 0.045),
    (18, 18, 20, 0.038),
    (19, 19, 21, 0.038),
];

/// Segments around a capsule and rings per hemisphere.
const SEGMENTS: usize = 16;
const RINGS: usize = 5;

/// Vertices and triangles of the mannequin in the rest pose, each vertex skinned to one joint.
#[derive(Default)]
struct MeshData {
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    joints: Vec<[u8; 4]>,
    indices: Vec<u32>,
}

impl MeshData {
    /// A capsule around the segment `a`-`b` (a sphere where they coincide), counter-clockwise
    /// seen from outside.
    fn capsule(&mut self, joint: usize, a: Vec3, b: Vec3, r: f32) {
        let d = sub(b, a);
        let sphere = crate::quat::norm(d) <= 1e-6;
        let axis = if sphere { [0.0, 1.0, 0.0] } else { normalize(d) };
        let helper = if axis[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
        let u = normalize(cross(helper, axis));
        let v = cross(axis, u);
        // Rings from the south pole up: the lower hemisphere around `a` up to its equator, then
        // the upper one around `b` from its equator (one equator for a sphere).
        let half = std::f32::consts::FRAC_PI_2;
        let mut rings: Vec<(f32, Vec3)> = (1..=RINGS).map(|k| (-half + half * k as f32 / RINGS as f32, a)).collect();
        let first_upper = if sphere { 1 } else { 0 };
        rings.extend((first_upper..RINGS).map(|k| (half * k as f32 / RINGS as f32, b)));
        let base = self.positions.len() as u32;
        let mut vertex = |centre: Vec3, n: Vec3| {
            let n = normalize(n);
            self.positions.push(add(centre, scale(n, r)));
            self.normals.push(n);
            self.joints.push([joint as u8, 0, 0, 0]);
        };
        vertex(a, scale(axis, -1.0));
        for &(phi, centre) in &rings {
            for s in 0..SEGMENTS {
                let th = std::f32::consts::TAU * s as f32 / SEGMENTS as f32;
                let around = add(scale(u, th.cos()), scale(v, th.sin()));
                vertex(centre, add(scale(axis, phi.sin()), scale(around, phi.cos())));
            }
        }
        vertex(b, axis);
        let ring_at = |ring: usize, s: usize| base + 1 + (ring * SEGMENTS + s % SEGMENTS) as u32;
        let last = rings.len() - 1;
        let north = ring_at(last, 0) + SEGMENTS as u32;
        for s in 0..SEGMENTS {
            self.indices.extend([base, ring_at(0, s + 1), ring_at(0, s)]);
            for ring in 0..last {
                let (a0, a1) = (ring_at(ring, s), ring_at(ring, s + 1));
                let (b0, b1) = (ring_at(ring + 1, s), ring_at(ring + 1, s + 1));
                self.indices.extend([a0, a1, b1, a0, b1, b0]);
            }
            self.indices.extend([north, ring_at(last, s), ring_at(last, s + 1)]);
        }
    }
}

/// Rest (bind) pose joint positions: identity rotations, the feet on the ground.
fn rest_pose(offsets: &[Vec3; NUM_JOINTS]) -> Pose {
    let p = rig_pose(offsets, &[Quat::IDENTITY; NUM_JOINTS], [0.0; 3]);
    let low = p.iter().map(|v| v[1]).fold(f32::INFINITY, f32::min);
    rig_pose(offsets, &[Quat::IDENTITY; NUM_JOINTS], [0.0, -low, 0.0])
}

/// The mannequin of a rig in its rest pose.
fn mannequin(rest: &Pose) -> MeshData {
    let mut mesh = MeshData::default();
    for (joint, from, to, r) in BONES {
        mesh.capsule(joint, rest[from], rest[to], r);
    }
    // The head: a sphere a little above and in front of the head joint; the hands: short
    // capsules along the forearms (the wrists' rest direction, straight down).
    mesh.capsule(15, add(rest[15], [0.0, 0.03, 0.02]), add(rest[15], [0.0, 0.03, 0.02]), 0.1);
    for w in [20, 21] {
        mesh.capsule(w, rest[w], add(rest[w], [0.0, -0.08, 0.0]), 0.035);
    }
    mesh
}

/// Collects the BIN chunk and the JSON objects that point into it.
struct Builder {
    root: Root,
    bin: Vec<u8>,
}

fn bytes_f32(values: impl IntoIterator<Item = f32>) -> Vec<u8> {
    values.into_iter().flat_map(f32::to_le_bytes).collect()
}

fn min_max(rows: &[[f32; 3]]) -> (json::Value, json::Value) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for r in rows {
        for a in 0..3 {
            lo[a] = lo[a].min(r[a]);
            hi[a] = hi[a].max(r[a]);
        }
    }
    (json::Value::from(lo.to_vec()), json::Value::from(hi.to_vec()))
}

impl Builder {
    fn new() -> Self {
        let root = Root {
            asset: json::Asset { generator: Some("MotionLab Studio (motion::io::gltf)".into()), ..Default::default() },
            ..Default::default()
        };
        Builder { root, bin: Vec::new() }
    }

    /// A buffer view over `data` (appended to the BIN chunk at a 4-byte boundary).
    fn view(&mut self, data: &[u8], target: Option<Target>, name: &str) -> Index<json::buffer::View> {
        self.bin.resize(self.bin.len().next_multiple_of(4), 0);
        let offset = self.bin.len();
        self.bin.extend_from_slice(data);
        self.root.push(json::buffer::View {
            buffer: Index::new(0),
            byte_length: USize64::from(data.len()),
            byte_offset: Some(USize64::from(offset)),
            byte_stride: None,
            name: Some(name.into()),
            target: target.map(Valid),
            extensions: None,
            extras: Default::default(),
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn accessor(
        &mut self,
        view: Index<json::buffer::View>,
        byte_offset: usize,
        count: usize,
        component: ComponentType,
        type_: Type,
        bounds: Option<(json::Value, json::Value)>,
        name: &str,
    ) -> Index<json::Accessor> {
        let (min, max) = bounds.map_or((None, None), |(a, b)| (Some(a), Some(b)));
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: (byte_offset > 0).then(|| USize64::from(byte_offset)),
            count: USize64::from(count),
            component_type: Valid(GenericComponentType(component)),
            extensions: None,
            extras: Default::default(),
            type_: Valid(type_),
            min,
            max,
            name: Some(name.into()),
            normalized: false,
            sparse: None,
        })
    }

    fn build(mut self, anim: &GlbAnimation) -> (Root, Vec<u8>) {
        let rest = rest_pose(&anim.offsets);
        let mesh = mannequin(&rest);
        let n_vert = mesh.positions.len();

        // Mesh attributes and indices.
        let v = self.view(&bytes_f32(mesh.positions.iter().flatten().copied()), Some(Target::ArrayBuffer), "positions");
        let positions =
            self.accessor(v, 0, n_vert, ComponentType::F32, Type::Vec3, Some(min_max(&mesh.positions)), "POSITION");
        let v = self.view(&bytes_f32(mesh.normals.iter().flatten().copied()), Some(Target::ArrayBuffer), "normals");
        let normals = self.accessor(v, 0, n_vert, ComponentType::F32, Type::Vec3, None, "NORMAL");
        let joint_bytes: Vec<u8> = mesh.joints.iter().flatten().copied().collect();
        let v = self.view(&joint_bytes, Some(Target::ArrayBuffer), "joints");
        let joints = self.accessor(v, 0, n_vert, ComponentType::U8, Type::Vec4, None, "JOINTS_0");
        let weight_bytes = bytes_f32((0..n_vert).flat_map(|_| [1.0, 0.0, 0.0, 0.0]));
        let v = self.view(&weight_bytes, Some(Target::ArrayBuffer), "weights");
        let weights = self.accessor(v, 0, n_vert, ComponentType::F32, Type::Vec4, None, "WEIGHTS_0");
        let (index_bytes, index_type): (Vec<u8>, _) = if n_vert <= u16::MAX as usize {
            (mesh.indices.iter().flat_map(|&i| (i as u16).to_le_bytes()).collect(), ComponentType::U16)
        } else {
            (mesh.indices.iter().flat_map(|&i| i.to_le_bytes()).collect(), ComponentType::U32)
        };
        let v = self.view(&index_bytes, Some(Target::ElementArrayBuffer), "indices");
        let indices = self.accessor(v, 0, mesh.indices.len(), index_type, Type::Scalar, None, "indices");

        // Inverse bind matrices (column-major): the rest pose has identity rotations, so each is
        // the translation by minus the joint's rest position.
        let ibm = bytes_f32(
            rest.iter()
                .flat_map(|p| [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -p[0], -p[1], -p[2], 1.0]),
        );
        let v = self.view(&ibm, None, "inverse bind matrices");
        let ibm = self.accessor(v, 0, NUM_JOINTS, ComponentType::F32, Type::Mat4, None, "inverse bind matrices");

        // Animation: key times, the pelvis track, one rotation track per joint.
        let n = anim.len();
        let times: Vec<f32> = (0..n).map(|k| k as f32 / anim.fps).collect();
        let v = self.view(&bytes_f32(times.iter().copied()), None, "key times");
        let bounds = (json::Value::from(vec![times[0]]), json::Value::from(vec![times[n - 1]]));
        let input = self.accessor(v, 0, n, ComponentType::F32, Type::Scalar, Some(bounds), "key times");
        let v = self.view(&bytes_f32(anim.root_positions.iter().flatten().copied()), None, "pelvis translation");
        let translation = self.accessor(v, 0, n, ComponentType::F32, Type::Vec3, None, "pelvis translation");
        let rot_bytes = bytes_f32((0..NUM_JOINTS).flat_map(|j| {
            anim.local_rotations.iter().flat_map(move |l| {
                let q = l[j].normalized();
                [q.x, q.y, q.z, q.w]
            })
        }));
        let v = self.view(&rot_bytes, None, "rotations");
        let rotations: Vec<_> = (0..NUM_JOINTS)
            .map(|j| self.accessor(v, j * n * 16, n, ComponentType::F32, Type::Vec4, None, JOINT_NAMES[j]))
            .collect();

        let bin_len = self.bin.len().next_multiple_of(4);
        let mut root = self.root;
        root.push(json::Buffer {
            byte_length: USize64::from(bin_len),
            name: None,
            uri: None,
            extensions: None,
            extras: Default::default(),
        });

        // Joint nodes, then the mesh node.
        for (j, name) in JOINT_NAMES.iter().enumerate() {
            let children: Vec<Index<json::Node>> =
                (1..NUM_JOINTS).filter(|&c| PARENTS[c] == j).map(|c| Index::new(c as u32)).collect();
            let translation = if j == 0 { rest[0] } else { anim.offsets[j] };
            root.push(json::Node {
                children: (!children.is_empty()).then_some(children),
                name: Some((*name).into()),
                translation: Some(translation),
                ..Default::default()
            });
        }
        let material = root.push(json::Material {
            name: Some("mannequin".into()),
            pbr_metallic_roughness: json::material::PbrMetallicRoughness {
                base_color_factor: json::material::PbrBaseColorFactor([0.62, 0.66, 0.72, 1.0]),
                metallic_factor: json::material::StrengthFactor(0.0),
                roughness_factor: json::material::StrengthFactor(0.7),
                ..Default::default()
            },
            ..Default::default()
        });
        let mut attributes = std::collections::BTreeMap::new();
        attributes.insert(Valid(json::mesh::Semantic::Positions), positions);
        attributes.insert(Valid(json::mesh::Semantic::Normals), normals);
        attributes.insert(Valid(json::mesh::Semantic::Joints(0)), joints);
        attributes.insert(Valid(json::mesh::Semantic::Weights(0)), weights);
        let mesh_index = root.push(json::Mesh {
            extensions: None,
            extras: Default::default(),
            name: Some("mannequin".into()),
            primitives: vec![json::mesh::Primitive {
                attributes,
                extensions: None,
                extras: Default::default(),
                indices: Some(indices),
                material: Some(material),
                mode: Valid(json::mesh::Mode::Triangles),
                targets: None,
            }],
            weights: None,
        });
        let skin = root.push(json::Skin {
            extensions: None,
            extras: Default::default(),
            inverse_bind_matrices: Some(ibm),
            joints: (0..NUM_JOINTS as u32).map(Index::new).collect(),
            name: Some("motionlab-22".into()),
            skeleton: Some(Index::new(0)),
        });
        let mesh_node = root.push(json::Node {
            mesh: Some(mesh_index),
            skin: Some(skin),
            name: Some("mannequin".into()),
            ..Default::default()
        });
        let scene = root.push(json::Scene {
            extensions: None,
            extras: Default::default(),
            name: Some("motion".into()),
            nodes: vec![Index::new(0), mesh_node],
        });
        root.scene = Some(scene);

        let mut samplers = Vec::with_capacity(NUM_JOINTS + 1);
        let mut channels = Vec::with_capacity(NUM_JOINTS + 1);
        let mut channel = |node: usize, output: Index<json::Accessor>, path: json::animation::Property| {
            let sampler = Index::push(
                &mut samplers,
                json::animation::Sampler {
                    extensions: None,
                    extras: Default::default(),
                    input,
                    interpolation: Valid(json::animation::Interpolation::Linear),
                    output,
                },
            );
            channels.push(json::animation::Channel {
                sampler,
                target: json::animation::Target {
                    extensions: None,
                    extras: Default::default(),
                    node: Index::new(node as u32),
                    path: Valid(path),
                },
                extensions: None,
                extras: Default::default(),
            });
        };
        channel(0, translation, json::animation::Property::Translation);
        for (j, &r) in rotations.iter().enumerate() {
            channel(j, r, json::animation::Property::Rotation);
        }
        root.push(json::Animation {
            extensions: None,
            extras: Default::default(),
            channels,
            name: Some("motion".into()),
            samplers,
        });
        (root, self.bin)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quat::dot;

    #[test]
    fn capsule_triangles_face_outwards() {
        let mut m = MeshData::default();
        m.capsule(3, [0.1, 0.2, 0.3], [0.4, -0.5, 0.6], 0.05);
        m.capsule(15, [0.0, 1.6, 0.0], [0.0, 1.6, 0.0], 0.1);
        assert_eq!(m.indices.len() % 3, 0);
        for t in m.indices.chunks_exact(3) {
            let [a, b, c] = [t[0], t[1], t[2]].map(|i| m.positions[i as usize]);
            let face = cross(sub(b, a), sub(c, a));
            let n = add(add(m.normals[t[0] as usize], m.normals[t[1] as usize]), m.normals[t[2] as usize]);
            assert!(dot(face, n) > 0.0, "triangle {t:?} faces inwards");
        }
        for n in &m.normals {
            assert!((crate::quat::norm(*n) - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn the_container_has_its_header_and_padded_chunks() {
        let g = glb(b"{}".to_vec(), vec![1, 2, 3, 4, 5]).unwrap();
        assert_eq!(&g[0..4], b"glTF");
        assert_eq!(u32::from_le_bytes(g[4..8].try_into().unwrap()), 2);
        assert_eq!(u32::from_le_bytes(g[8..12].try_into().unwrap()) as usize, g.len());
        assert_eq!(u32::from_le_bytes(g[12..16].try_into().unwrap()), 4);
        assert_eq!(&g[16..20], b"JSON");
        assert_eq!(&g[20..24], b"{}  ");
        assert_eq!(u32::from_le_bytes(g[24..28].try_into().unwrap()), 8);
        assert_eq!(&g[28..32], b"BIN\0");
        assert_eq!(&g[32..], &[1, 2, 3, 4, 5, 0, 0, 0]);
    }
}
