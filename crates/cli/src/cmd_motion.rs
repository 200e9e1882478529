//! Verbs on single motions: `features`, `recover`, `convert`, `render`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use motion::features::{self, ExtractMode, FEATURE_DIM};
use motion::io::{amc, bvh, bvh_export, gltf, json, npy};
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
    /// Frame rate of a .glb output: 20 (the motion's own), or 30 or 60 (resampled).
    #[arg(long, value_parser = ["20", "30", "60"])]
    pub fps: Option<String>,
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

/// Any supported motion file as 22-joint global positions.
pub fn load_motion(path: &Path, asf: Option<&Path>) -> Result<JointMotion> {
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

/// `--fps` of a .glb output (20, 30 or 60); refused for the other formats, whose frame rate is
/// the motion's.
pub fn glb_fps(fps: Option<&str>, path: &Path) -> Result<Option<u32>> {
    let Some(f) = fps else { return Ok(None) };
    if extension(path) != "glb" {
        bail!("--fps {f}: only a .glb output is resampled; {} is written at the motion's 20 fps", path.display());
    }
    Ok(Some(f.parse().with_context(|| format!("--fps {f}"))?))
}

/// Writes a motion as .bvh, .glb, .json or .npy (joint positions), chosen by the extension; a
/// .glb at `glb_fps` (see [`glb_fps`]; `None`: the motion's own rate).
pub fn save_motion(m: &JointMotion, path: &Path, glb_fps: Option<u32>) -> Result<()> {
    let bytes = match extension(path).as_str() {
        "bvh" => bvh_export::export_bvh(m).into_bytes(),
        "glb" => {
            gltf::export_glb(m, &gltf::GlbOptions { fps: glb_fps }).with_context(|| format!("{}", path.display()))?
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
    let fps = glb_fps(a.fps.as_deref(), &a.output)?;
    let m = load_motion(&a.input, a.asf.as_deref())?;
    save_motion(&m, &a.output, fps)?;
    let rate = fps.map_or(String::new(), |f| format!(", written at {f} fps"));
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
