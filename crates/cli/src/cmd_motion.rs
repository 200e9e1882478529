//! Verbs on single motions: `features`, `recover`, `convert`, `render`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use motion::features::{self, ExtractMode, FEATURE_DIM};
use motion::io::{amc, bvh, bvh_export, bvh_rig, gltf, json, npy};
use motion::{JointMotion, Pose, FPS, NUM_JOINTS};

#[derive(Args)]
pub struct FeaturesArgs {
    /// Joint positions, T x 22 x 3 float32 .npy (metres, Y up, 20 fps).
    pub joints: PathBuf,
    /// Output features, (T-1) x 263 float32 .npy.
    #[arg(short, long)]
    pub output: PathBuf,
    /// `hml3d` reproduces HumanML3D exactly (its quirks included); `fixed` is for experiments only.
    #[arg(long, default_value = "hml3d")]
    pub mode: String,
}

#[derive(Args)]
pub struct RecoverArgs {
    /// 263-d features, T x 263 float32 .npy (denormalised).
    pub features: PathBuf,
    /// Output joint positions, T x 22 x 3 float32 .npy.
    #[arg(short, long)]
    pub output: PathBuf,
}

#[derive(Args)]
pub struct ConvertArgs {
    /// Input motion: .bvh, .amc (with --asf), .json, or .npy (joint positions T x 22 x 3, or features T x 263).
    pub input: PathBuf,
    /// Output: .bvh, .glb (glTF 2.0: skin, animation and a mannequin mesh), .json or .npy (joint
    /// positions T x 22 x 3).
    #[arg(short, long)]
    pub output: PathBuf,
    /// The ASF skeleton of an .amc input.
    #[arg(long)]
    pub asf: Option<PathBuf>,
    /// Frame rate of the output: for a .glb 20 (the motion's own), 30 or 60; for a .bvh with
    /// --rig any rate from 1 to 240 (default: the rig file's own).
    #[arg(long)]
    pub fps: Option<String>,
    /// Write a .bvh on this BVH file's own skeleton (its joint names, hierarchy, offsets,
    /// channels, unit and up axis); the joints it maps to ours follow the motion, the others keep
    /// their rotations from its reference frame.
    #[arg(long)]
    pub rig: Option<PathBuf>,
}

#[derive(Args)]
pub struct RenderArgs {
    /// Motion to draw: .bvh, .amc (with --asf), .json, or .npy (joints or features).
    pub input: PathBuf,
    /// Output PNG.
    #[arg(short, long)]
    pub output: PathBuf,
    #[arg(long)]
    pub asf: Option<PathBuf>,
    /// Number of poses in the filmstrip.
    #[arg(long, default_value_t = 8)]
    pub poses: usize,
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

fn extension(path: &Path) -> String {
    path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase()
}

/// Joint positions from a `T x 22 x 3` array.
fn poses_from_array(a: &npy::NpyArray, path: &Path) -> Result<Vec<Pose>> {
    if a.shape.len() != 3 || a.shape[1] != NUM_JOINTS || a.shape[2] != 3 {
        bail!("{}: expected joint positions of shape (T, 22, 3), found {:?}", path.display(), a.shape);
    }
    Ok(a.data
        .chunks_exact(NUM_JOINTS * 3)
        .map(|f| std::array::from_fn(|j| [f[3 * j], f[3 * j + 1], f[3 * j + 2]]))
        .collect())
}

fn rows_from_array(a: &npy::NpyArray, path: &Path) -> Result<Vec<features::FeatureRow>> {
    if a.shape.len() != 2 || a.shape[1] != FEATURE_DIM {
        bail!("{}: expected features of shape (T, 263), found {:?}", path.display(), a.shape);
    }
    Ok(a.data.chunks_exact(FEATURE_DIM).map(|r| std::array::from_fn(|i| r[i])).collect())
}

fn flatten(poses: &[Pose]) -> Vec<f32> {
    poses.iter().flat_map(|p| p.iter().flat_map(|v| v.iter().copied())).collect()
}

/// Any supported motion file as 22-joint global positions, fitted onto one rigid skeleton
/// (`motion::rigid::fit_rigid`: what is edited, shown and written is one rigid motion; a rigid
/// file comes back as it is, `motionlab inspect` says how far a non-rigid one moved).
pub fn load_motion(path: &Path, asf: Option<&Path>) -> Result<JointMotion> {
    let m = load_positions(path, asf)?;
    Ok(motion::rigid::fit_rigid(&m).motion)
}

/// [`load_motion`] before the rigid fit: the positions the file's reader gives.
fn load_positions(path: &Path, asf: Option<&Path>) -> Result<JointMotion> {
    let shown = path.display();
    match extension(path).as_str() {
        "bvh" => Ok(bvh::import_bvh(&read_text(path)?).with_context(|| format!("{shown}"))?),
        "amc" => {
            let asf = asf.context("an .amc input needs its skeleton: pass --asf SKELETON.asf")?;
            Ok(amc::import_asf_amc(&read_text(asf)?, &read_text(path)?).with_context(|| format!("{shown}"))?)
        }
        "json" => Ok(json::import_json(&read_text(path)?).with_context(|| format!("{shown}"))?),
        "npy" => {
            let a = npy::read_npy_file(path)?;
            if a.shape.len() == 2 && a.shape[1] == FEATURE_DIM {
                Ok(JointMotion::new(FPS, features::recover_joints(&rows_from_array(&a, path)?)))
            } else {
                Ok(JointMotion::new(FPS, poses_from_array(&a, path)?))
            }
        }
        other => bail!("{shown}: unsupported input format '.{other}' (expected .bvh, .amc, .json or .npy)"),
    }
}

/// The output extensions [`save_motion`] writes.
pub const OUTPUT_FORMATS: &str = ".bvh, .glb, .json or .npy";

/// How [`save_motion`] writes: the frame rate and, for a .bvh, the user's rig.
#[derive(Default)]
pub struct SaveOptions {
    /// A .glb's frame rate (20, 30 or 60; `None`: the motion's own).
    pub glb_fps: Option<u32>,
    /// A .bvh written on this rig (parsed from `--rig`), at `rig_fps` (`None`: the rig's own).
    pub rig: Option<bvh::Bvh>,
    pub rig_fps: Option<f32>,
}

/// Checks `--fps` and `--rig` against the output's format and reads the rig: `--fps` is 20, 30
/// or 60 for a .glb and 1-240 for a .bvh on a rig; `--rig` needs a .bvh output.
pub fn save_options(fps: Option<&str>, rig: Option<&Path>, path: &Path) -> Result<SaveOptions> {
    let ext = extension(path);
    let mut o = SaveOptions::default();
    if let Some(r) = rig {
        if ext != "bvh" {
            bail!("--rig {}: a motion is written on a rig as .bvh, not .{ext} ({})", r.display(), path.display());
        }
        let text = std::fs::read_to_string(r).with_context(|| format!("--rig {}: cannot read", r.display()))?;
        o.rig = Some(bvh::parse_bvh(&text).with_context(|| format!("--rig {}", r.display()))?);
    }
    let Some(f) = fps else { return Ok(o) };
    match (ext.as_str(), o.rig.is_some()) {
        ("glb", _) => {
            if !matches!(f, "20" | "30" | "60") {
                bail!("--fps {f}: a .glb is written at 20, 30 or 60 fps");
            }
            o.glb_fps = Some(f.parse()?);
        }
        ("bvh", true) => {
            let v: f32 = f.parse().with_context(|| format!("--fps {f}: not a number"))?;
            let (lo, hi) = bvh_rig::RIG_FPS_RANGE;
            if !(lo..=hi).contains(&v) {
                bail!("--fps {f}: a .bvh on a rig is written at {lo} to {hi} fps");
            }
            o.rig_fps = Some(v);
        }
        _ => bail!(
            "--fps {f}: only a .glb or a .bvh written with --rig is resampled; {} is written at the motion's 20 fps",
            path.display()
        ),
    }
    Ok(o)
}

/// Writes a motion as .bvh (our 22-joint rig, or the user's with [`SaveOptions::rig`]), .glb,
/// .json or .npy (joint positions), chosen by the extension. A rig export's report goes to stderr.
pub fn save_motion(m: &JointMotion, path: &Path, o: &SaveOptions) -> Result<()> {
    let bytes = match extension(path).as_str() {
        "bvh" => match &o.rig {
            None => bvh_export::export_bvh(m).into_bytes(),
            Some(rig) => {
                let out = bvh_rig::export_on_rig(m, rig, &bvh_rig::RigOptions { fps: o.rig_fps })
                    .with_context(|| format!("{}: writing on the rig", path.display()))?;
                let r = &out.report;
                eprintln!(
                    "on the rig: {} joints driven, {} kept at the rig's frame {}; root path x{:.3}; {} frames at {} fps",
                    r.driven.len(),
                    r.kept,
                    r.reference_frame,
                    r.root_scale,
                    r.frames,
                    r.fps
                );
                for w in &r.warnings {
                    eprintln!("warning: {w}");
                }
                out.text.into_bytes()
            }
        },
        "glb" => {
            gltf::export_glb(m, &gltf::GlbOptions { fps: o.glb_fps }).with_context(|| format!("{}", path.display()))?
        }
        "json" => json::export_json(m).into_bytes(),
        "npy" => npy::write_npy(&[m.len(), NUM_JOINTS, 3], &flatten(&m.poses)),
        other => bail!("{}: unsupported output format '.{other}' (expected {OUTPUT_FORMATS})", path.display()),
    };
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

pub fn features(a: FeaturesArgs) -> Result<()> {
    let mode = match a.mode.as_str() {
        "hml3d" => ExtractMode::Hml3d,
        "fixed" => ExtractMode::Fixed,
        m => bail!("unknown --mode '{m}' (expected hml3d or fixed)"),
    };
    let arr = npy::read_npy_file(&a.joints)?;
    let poses = poses_from_array(&arr, &a.joints)?;
    let rows = features::extract_features(&poses, mode)?;
    let flat: Vec<f32> = rows.iter().flat_map(|r| r.iter().copied()).collect();
    npy::write_npy_file(&a.output, &[rows.len(), FEATURE_DIM], &flat)?;
    eprintln!("{} joint frames -> {} feature rows -> {}", poses.len(), rows.len(), a.output.display());
    Ok(())
}

pub fn recover(a: RecoverArgs) -> Result<()> {
    let arr = npy::read_npy_file(&a.features)?;
    let rows = rows_from_array(&arr, &a.features)?;
    let poses = features::recover_joints(&rows);
    npy::write_npy_file(&a.output, &[poses.len(), NUM_JOINTS, 3], &flatten(&poses))?;
    eprintln!("{} feature rows -> {} joint frames -> {}", rows.len(), poses.len(), a.output.display());
    Ok(())
}

pub fn convert(a: ConvertArgs) -> Result<()> {
    let o = save_options(a.fps.as_deref(), a.rig.as_deref(), &a.output)?;
    let m = load_motion(&a.input, a.asf.as_deref())?;
    save_motion(&m, &a.output, &o)?;
    let rate = o.glb_fps.map_or(String::new(), |f| format!(", written at {f} fps"));
    eprintln!("{} frames at {} fps ({:.2} s){rate} -> {}", m.len(), m.fps, m.duration_s(), a.output.display());
    Ok(())
}

pub fn render(a: RenderArgs) -> Result<()> {
    let m = load_motion(&a.input, a.asf.as_deref())?;
    let title = a.input.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    crate::render::filmstrip(&m, a.poses, &title, &a.output)?;
    eprintln!("{} poses of {} frames -> {}", a.poses.min(m.len()), m.len(), a.output.display());
    Ok(())
}
